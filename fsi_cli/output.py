"""Results on disk: summary.json, history.csv, VTK files and .pvd series.

Every file is written under a temporary name and renamed into place.
"""

from __future__ import annotations

import csv
import io
import threading
from contextlib import contextmanager
from pathlib import Path
from html import escape

import numpy as np

from .escaping import csv_cell
from .fields import TriMesh
from .files import atomic_write_text, replacing, write_json


def write_csv(path: Path, rows: list[dict], columns: list[str] | None = None) -> None:
    columns = columns or (list(rows[0]) if rows else [])
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _csv_value(row.get(k)) for k in columns})
    atomic_write_text(path, buf.getvalue())


def _csv_value(value):
    # numbers as numbers (every digit), booleans as a spreadsheet and pandas read them, user text
    # (titles, names, formulas, notes) never as a formula a spreadsheet would run
    return csv_cell(value)


def _points3d(mesh: TriMesh) -> np.ndarray:
    return np.column_stack([mesh.points, np.zeros(mesh.n_vertices)])


def _vector3d(vec2: np.ndarray) -> np.ndarray:
    return np.column_stack([vec2, np.zeros(len(vec2))])


UNITS = {"velocity": "m/s", "velocity_magnitude": "m/s", "pressure": "Pa", "pressure_dynamic": "Pa",
         "chi": "1 (indicator of the structure)", "displacement": "m", "displacement_magnitude": "m"}
FIELDS_SIDECAR = "fields.json"  # beside the .vtu files: their text (units, case), which VTU field data cannot carry


def write_vtu(path: Path, mesh: TriMesh, point_data: dict, cell_data: dict | None = None, *,
              scalars: str | None = None, vectors: str | None = None, meta: dict | None = None) -> None:
    """A .vtu of the mesh and its fields. `scalars` and `vectors` become the active point fields
    (ParaView colours by them on opening instead of a solid colour); the numbers of `meta`
    (epsilon, iteration) go in as field data. Text goes in the sidecar (write_fields_sidecar):
    VTK's String arrays, the only text pyvista and ParaView show as text, make meshio refuse the
    whole file, and text as UInt8 codes reads as numbers in both."""
    import meshio  # imported here: it costs start-up time and only output needs it

    path = Path(path)
    point_data = {k: (_vector3d(v) if np.ndim(v) == 2 and np.shape(v)[1] == 2 else np.asarray(v)) for k, v in point_data.items()}
    cells = [("triangle", mesh.triangles)]
    cdata = {k: [np.asarray(v)] for k, v in (cell_data or {}).items()}
    out = meshio.Mesh(_points3d(mesh), cells, point_data=point_data, cell_data=cdata)
    with replacing(path) as tmp:
        meshio.write(tmp, out, file_format="vtu")
        _annotate_vtu(tmp, scalars, vectors, meta or {})


def write_fields_sidecar(folder: Path, case_name: str, meta: dict | None = None) -> None:
    """vtk/fields.json: the text the .vtu files of a run carry no other way (the case's name,
    each field's unit), with their numbers (epsilon) again, for a reader that opens one file."""
    write_json(Path(folder) / FIELDS_SIDECAR, {"case": case_name, "units": dict(UNITS), **(meta or {})})


def _annotate_vtu(path: Path, scalars: str | None, vectors: str | None, field_data: dict) -> None:
    """What meshio's VTU writer leaves out: active fields and numeric field data (VTK's XML,
    inserted into the header meshio wrote; the arrays after it stay as written)."""
    text = Path(path).read_text(encoding="ascii")
    attrs = "".join(f' {kind}="{escape(name, quote=True)}"' for kind, name in (("Scalars", scalars), ("Vectors", vectors))
                    if name)
    text = text.replace("<PointData>", f"<PointData{attrs}>", 1)
    arrays = []
    for name, value in field_data.items():
        label = escape(str(name), quote=True)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            continue  # text belongs in the sidecar: see write_vtu
        if isinstance(value, int):
            arrays.append(f'<DataArray type="Int64" Name="{label}" NumberOfTuples="1" format="ascii">{value}</DataArray>')
        else:
            arrays.append(f'<DataArray type="Float64" Name="{label}" NumberOfTuples="1" format="ascii">{value!r}</DataArray>')
    if arrays:
        text = text.replace("<UnstructuredGrid>", "<UnstructuredGrid>\n<FieldData>\n" + "\n".join(arrays) + "\n</FieldData>", 1)
    Path(path).write_text(text, encoding="ascii")


def fluid_vtu(path: Path, mesh: TriMesh, fluid: dict, meta: dict | None = None) -> None:
    velocity = np.column_stack([fluid["velocity_x"], fluid["velocity_y"]])
    write_vtu(
        path, mesh,
        point_data={
            "velocity": velocity,
            "velocity_magnitude": np.hypot(velocity[:, 0], velocity[:, 1]),
            "pressure": fluid["pressure"],
            "pressure_dynamic": fluid["pressure_dynamic"],
        },
        cell_data={"chi": fluid["chi"]},
        scalars="velocity_magnitude", vectors="velocity", meta=meta,
    )


def structure_vtu(path: Path, mesh: TriMesh, displacement: np.ndarray, meta: dict | None = None) -> None:
    write_vtu(
        path, mesh,
        point_data={"displacement": displacement, "displacement_magnitude": np.hypot(displacement[:, 0], displacement[:, 1])},
        scalars="displacement_magnitude", vectors="displacement", meta=meta,
    )


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@contextmanager
def in_background(warm_up):
    """Run `warm_up` (imports only the end of the work needs: a third of a second each) in a
    thread while the block works. A later import of the same module waits for it; a failure
    is left for that real use to report; leaving the block waits, so no import is left half done."""
    def work() -> None:
        try:
            warm_up()
        except Exception:  # noqa: BLE001  (see above)
            pass
    thread = threading.Thread(target=work, name="fsi-warm-up", daemon=True)
    thread.start()
    try:
        yield
    finally:
        thread.join()


def plotting_in_background():
    """matplotlib imported while the runs of a sweep or a study work, for the plot at the end."""
    return in_background(_pyplot)


def new_figure(figsize: tuple[float, float], layout: str | None = None):
    """(figure, axes) of a new matplotlib figure, off screen; layout="constrained" keeps its labels inside."""
    return _pyplot().subplots(figsize=figsize, layout=layout)


PICTURE_FORMATS = ("png", "pdf", "svg")
DEFAULT_DPI = 120


def picture_path(folder: Path, stem: str, picture_format: str = "png") -> Path:
    return Path(folder) / f"{stem}.{picture_format}"


def drawn_texts(fig, draw: bool = True) -> list[tuple[str, list[float]]]:
    """(text, [x0, y0, x1, y1] in figure pixels) of every text the figure draws: titles, axis
    labels, offsets, the tick labels in view, legends and notes, colour bars' too (each is an axes)."""
    if draw:  # the layout engine places everything on a draw
        fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    # matplotlib keeps some of these private; read with getattr, so another version measures less
    # rather than failing a run's pictures
    texts = list(fig.texts) + [t for t in [getattr(fig, "_suptitle", None)] if t is not None]
    legends = list(fig.legends)
    for ax in fig.axes:
        texts += [ax.title, *(getattr(ax, name) for name in ("_left_title", "_right_title") if hasattr(ax, name)),
                  *ax.texts]
        for axis in (ax.xaxis, ax.yaxis):
            texts += [axis.label, axis.offsetText]
            in_view = getattr(axis, "_update_ticks", None)  # the ticks in view: the others are not drawn
            for tick in (in_view() if in_view is not None else []):
                texts += [tick.label1, tick.label2]
        if ax.get_legend() is not None:
            legends.append(ax.get_legend())
    for legend in legends:
        texts += [*legend.get_texts(), legend.get_title()]
    out = []
    for t in texts:
        if t.get_visible() and t.get_text().strip() and (t.axes is None or t.axes.get_visible()):
            bb = t.get_window_extent(renderer)
            out.append((t.get_text(), [float(bb.x0), float(bb.y0), float(bb.x1), float(bb.y1)]))
    return out


def texts_outside(fig, draw: bool = True) -> list[str]:
    """The texts of the figure that reach beyond its edges: cut off in the saved picture."""
    width, height = fig.bbox.width, fig.bbox.height
    return [text for text, (x0, y0, x1, y1) in drawn_texts(fig, draw)
            if x0 < -0.5 or y0 < -0.5 or x1 > width + 0.5 or y1 > height + 0.5]


def save_figure(fig, path: Path, close: bool = True, dpi: int = DEFAULT_DPI) -> list[str]:
    """A matplotlib figure as a PNG, PDF or SVG (from the file name), written atomically, the
    figure closed (unless asked not to). A text the layout left outside the figure (a very long
    title) still shows: the saved picture grows around it. Returns those texts."""
    plt = _pyplot()
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    if fmt not in PICTURE_FORMATS:
        raise ValueError(f"{path.name}: pictures are {', '.join(PICTURE_FORMATS)}")
    # drawn once at the picture's own resolution: the texts measured are where the file has them,
    # and a PNG is that drawing's pixels (a second draw cost as much as the first)
    fig.set_dpi(dpi)
    outside = texts_outside(fig)
    if outside and fig.get_layout_engine() is None:
        # fixed margins (chosen for speed: the layout engine costs a draw or two) that did not
        # hold this figure's texts: lay it out after all
        fig.set_layout_engine("constrained")
        outside = texts_outside(fig)
    extra: dict = {"bbox_inches": "tight", "pad_inches": 0.05} if outside else {}
    if fmt == "svg":
        extra["metadata"] = {"Date": None}  # the same picture, the same file
    elif fmt == "pdf":
        extra["metadata"] = {"CreationDate": None}
    with replacing(path) as tmp:
        if fmt == "png" and not outside:
            from PIL import Image

            # zlib's fastest level: a third of the encoding time for files a fifth larger
            Image.frombuffer("RGBA", fig.canvas.get_width_height(), fig.canvas.buffer_rgba(), "raw", "RGBA", 0, 1) \
                .save(tmp, format="png", compress_level=1, dpi=(dpi, dpi))
        else:
            if fmt == "png":
                extra["pil_kwargs"] = {"compress_level": 1}
            fig.savefig(tmp, dpi=dpi, format=fmt, **extra)
    if close:
        plt.close(fig)
    return outside


def write_pvd(path: Path, entries: list[tuple[float, str]]) -> None:
    """A ParaView collection: (time, file relative to the .pvd) pairs."""
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">', "  <Collection>"]
    for t, name in entries:
        lines.append(f'    <DataSet timestep="{t:g}" group="" part="0" file="{escape(name, quote=True)}"/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    atomic_write_text(path, "\n".join(lines))
