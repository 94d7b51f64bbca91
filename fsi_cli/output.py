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
from .files import atomic_write_text, replacing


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


def write_vtu(path: Path, mesh: TriMesh, point_data: dict, cell_data: dict | None = None, *,
              scalars: str | None = None, vectors: str | None = None, meta: dict | None = None) -> None:
    """A .vtu of the mesh and its fields. `scalars` and `vectors` become the active point fields
    (ParaView colours by them on opening instead of a solid colour); the units of every field
    and `meta` (epsilon, iteration, case name) go in as field data, text as its UTF-8 bytes
    (bytes(mesh.field_data["units"]).decode() with meshio)."""
    import meshio  # imported here: it costs start-up time and only output needs it

    path = Path(path)
    point_data = {k: (_vector3d(v) if np.ndim(v) == 2 and np.shape(v)[1] == 2 else np.asarray(v)) for k, v in point_data.items()}
    cells = [("triangle", mesh.triangles)]
    cdata = {k: [np.asarray(v)] for k, v in (cell_data or {}).items()}
    out = meshio.Mesh(_points3d(mesh), cells, point_data=point_data, cell_data=cdata)
    with replacing(path) as tmp:
        meshio.write(tmp, out, file_format="vtu")
        _annotate_vtu(tmp, scalars, vectors, {"units": "; ".join(f"{k}: {UNITS[k]}" for k in
                                                                 [*point_data, *(cell_data or {})] if k in UNITS),
                                              **(meta or {})})


def _annotate_vtu(path: Path, scalars: str | None, vectors: str | None, field_data: dict) -> None:
    """What meshio's VTU writer leaves out: active fields and field data (VTK's XML, inserted
    into the header meshio wrote; the arrays after it stay as written)."""
    text = Path(path).read_text(encoding="ascii")
    attrs = "".join(f' {kind}="{escape(name, quote=True)}"' for kind, name in (("Scalars", scalars), ("Vectors", vectors))
                    if name)
    text = text.replace("<PointData>", f"<PointData{attrs}>", 1)
    arrays = []
    for name, value in field_data.items():
        label = escape(str(name), quote=True)
        if isinstance(value, bool) or value is None:
            continue
        if isinstance(value, int):
            arrays.append(f'<DataArray type="Int64" Name="{label}" NumberOfTuples="1" format="ascii">{value}</DataArray>')
        elif isinstance(value, float):
            arrays.append(f'<DataArray type="Float64" Name="{label}" NumberOfTuples="1" format="ascii">{value!r}</DataArray>')
        else:  # text as its UTF-8 bytes: VTK's String arrays would be nicer, but meshio cannot read them
            data = str(value).encode("utf-8")
            codes = " ".join(str(b) for b in data)
            arrays.append(f'<DataArray type="UInt8" Name="{label}" NumberOfTuples="{len(data)}" format="ascii">{codes}</DataArray>')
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


def new_figure(figsize: tuple[float, float]):
    """(figure, axes) of a new matplotlib figure, off screen."""
    return _pyplot().subplots(figsize=figsize)


def save_figure(fig, path: Path, close: bool = True) -> None:
    """A matplotlib figure as a PNG, written atomically, the figure closed (unless asked not to)."""
    plt = _pyplot()
    with replacing(path) as tmp:
        # zlib's fastest level: a third of the encoding time for files a fifth larger
        fig.savefig(tmp, dpi=120, format="png", pil_kwargs={"compress_level": 1})
    if close:
        plt.close(fig)


def write_pvd(path: Path, entries: list[tuple[float, str]]) -> None:
    """A ParaView collection: (time, file relative to the .pvd) pairs."""
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">', "  <Collection>"]
    for t, name in entries:
        lines.append(f'    <DataSet timestep="{t:g}" group="" part="0" file="{escape(name, quote=True)}"/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    atomic_write_text(path, "\n".join(lines))
