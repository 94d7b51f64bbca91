"""The pictures of a 3D run.

The flow: the speed on a plane normal to x, y or z (output.slice; the structure's mid-plane by
default), with the holes' cuts left blank and the deformed structure's section drawn over it.
VTK's probe filter (through pyvista, no rendering, so no screen) interpolates the flow on a grid
of points of the plane, with a mask of the points outside the mesh; matplotlib (Agg, off screen)
draws it. Slicing the tetrahedra instead drew the slivers of the cut as dark lines.

The structure: its deformed surface coloured by |u|, over the outline of its reference shape, in
a perspective view. That one is rendered by VTK through pyvista off screen, on an EGL surface
(Mesa's software renderer where there is no GPU): no X server and no window, which VTK's default
window type would first look for and warn about.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .errors import IOFailure
from .files import replacing


# the picture's (horizontal, vertical) axes for a plane normal to x, y, z: y stays up where it is in the plane
PLANE_AXES = {0: (2, 1), 1: (0, 2), 2: (0, 1)}
NAMES = "xyz"


def slice_grid(mesh, flow: dict, bounds, axis: int, at: float, columns: int = 800):
    """The speed on a grid of the plane {x_axis = at} over the box of `bounds` ((lo, hi) per
    coordinate): (horizontal, vertical, speed),
    the speed a masked array (rows along the vertical axis), masked outside the fluid (in a hole)."""
    import pyvista as pv

    h, v = PLANE_AXES[axis]
    (a0, a1), (b0, b1) = bounds[h], bounds[v]
    na = columns
    nb = max(2, round(columns * (b1 - b0) / (a1 - a0)))
    grid = pv.UnstructuredGrid({pv.CellType.TETRA: mesh.tetrahedra}, mesh.points)
    grid.point_data["speed"] = np.linalg.norm(flow["velocity"], axis=1)
    points = np.empty((nb, na, 3))
    points[..., h] = np.linspace(a0, a1, na)[None, :]
    points[..., v] = np.linspace(b0, b1, nb)[:, None]
    points[..., axis] = at
    sampled = pv.PolyData(points.reshape(-1, 3)).sample(grid)
    speed = np.asarray(sampled.point_data["speed"]).reshape(nb, na)
    inside = np.asarray(sampled.point_data["vtkValidPointMask"]).reshape(nb, na).astype(bool)
    return np.linspace(a0, a1, na), np.linspace(b0, b1, nb), np.ma.masked_array(speed, mask=~inside)


def section_segments(points: np.ndarray, tetrahedra: np.ndarray, displacement: np.ndarray | None, axis: int,
                     at: float) -> np.ndarray:
    """Where the plane cuts the deformed structure's surface: line segments (n, 2, 2) in the
    picture's (horizontal, vertical) axes; none when the plane misses it."""
    import pyvista as pv

    moved = np.asarray(points, dtype=float) + (0.0 if displacement is None else np.asarray(displacement, dtype=float))
    surface = pv.UnstructuredGrid({pv.CellType.TETRA: np.asarray(tetrahedra)}, moved).extract_surface(
        algorithm="dataset_surface")
    normal = [0.0, 0.0, 0.0]
    normal[axis] = 1.0
    origin = moved.mean(axis=0)
    origin[axis] = at
    cut = surface.slice(normal=normal, origin=origin)
    if cut.n_points == 0 or cut.n_lines == 0:
        return np.zeros((0, 2, 2))
    cells, segments, i = np.asarray(cut.lines), [], 0
    while i < len(cells):  # VTK's cell array: a count, then that many point ids
        n = int(cells[i])
        ids = cells[i + 1:i + 1 + n]
        segments += [(ids[j], ids[j + 1]) for j in range(n - 1)]
        i += n + 1
    h, v = PLANE_AXES[axis]
    xy = np.asarray(cut.points)[:, [h, v]]
    return xy[np.asarray(segments)]


def flow_slice(mesh, flow: dict, bounds, axis: int, at: float, path: Path, dpi: int = 120,
               structure: tuple | None = None, columns: int = 800) -> Path:
    """The speed on the plane {x_axis = at}, the holes' cuts blank; `structure` (points,
    tetrahedra, displacement) draws the deformed structure's section in white. The flow is that
    of all of D: inside the structure it is the penalized flow, not a fluid's (said in the title)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    h, v = PLANE_AXES[axis]
    (a0, a1), (b0, b1) = bounds[h], bounds[v]
    xs, ys, speed = slice_grid(mesh, flow, bounds, axis, at, columns)
    # the plot about 6.4 in wide beside its colour bar, the figure as tall as the plane's aspect and
    # the texts ask: the colour bar then spans the plot, not the figure
    width = 8.0
    height = max(2.5, min(9.0, 6.4 * (b1 - b0) / (a1 - a0) + 1.4))
    fig, ax = plt.subplots(figsize=(width, height), layout="constrained")
    try:
        shaded = ax.imshow(speed, origin="lower", extent=(a0, a1, b0, b1), cmap="viridis", interpolation="bilinear")
        fig.colorbar(shaded, ax=ax, label="|v| (m/s)", shrink=0.8)
        title = f"speed on the plane {NAMES[axis]} = {at:g} m"
        if structure is not None:
            segments = section_segments(*structure, axis, at)
            if len(segments):
                ax.add_collection(LineCollection(segments, colors="white", linewidths=1.2))
                title += "\nwhite: the deformed structure's section (inside it, the penalized flow)"
        ax.set_xlim(a0, a1)
        ax.set_ylim(b0, b1)
        ax.set_aspect("equal")
        ax.set_xlabel(f"{NAMES[h]} (m)")
        ax.set_ylabel(f"{NAMES[v]} (m)")
        ax.set_title(title, fontsize=10)
        try:
            with replacing(path) as tmp:
                fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip("."))
        except OSError as exc:
            raise IOFailure.from_os(exc, path) from None
    finally:
        plt.close(fig)
    return path


def _offscreen_pyvista():
    # chosen before VTK's first window: EGL needs no display; a user's own choice stands
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv

    pv.OFF_SCREEN = True
    return pv


def deformed_structure(points: np.ndarray, tetrahedra: np.ndarray, displacement: np.ndarray, path: Path,
                       magnification: float | None = None, window: tuple[int, int] = (1000, 750),
                       dpi: int = 120) -> dict:
    """The structure's surface moved by `magnification` times its displacement (the rule of the
    2D picture when None: the largest displacement drawn as a fixed fraction of the structure's
    size, said in the title), coloured by |u| in metres, over its reference outline. Returns the
    magnification drawn and the largest |u|."""
    pv = _offscreen_pyvista()
    from .pictures import magnification_of

    points = np.asarray(points, dtype=float)
    displacement = np.asarray(displacement, dtype=float)
    length = np.linalg.norm(displacement, axis=1) if len(displacement) else np.zeros(0)
    largest = float(length.max()) if len(length) else 0.0
    size = float(np.max(np.ptp(points, axis=0))) if len(points) else 0.0
    auto = magnification is None
    shown = magnification_of(size, largest) if auto else float(magnification)
    grid = pv.UnstructuredGrid({pv.CellType.TETRA: np.asarray(tetrahedra)}, points)
    surface = grid.extract_surface(algorithm="dataset_surface")
    moved = pv.UnstructuredGrid({pv.CellType.TETRA: np.asarray(tetrahedra)}, points + shown * displacement)
    moved.point_data["displacement (m)"] = length
    plotter = pv.Plotter(off_screen=True, window_size=list(window))
    try:
        plotter.set_background("white")
        plotter.add_mesh(surface, style="wireframe", color="grey", opacity=0.5, line_width=1)
        plotter.add_mesh(moved.extract_surface(algorithm="dataset_surface"), scalars="displacement (m)",
                         cmap="viridis", show_edges=False, scalar_bar_args={"title": "displacement (m)", "color": "black", "vertical": True,
                                                            "position_x": 0.86, "position_y": 0.15})
        factor = f"{shown:g}" + (" (chosen)" if auto and shown != 1 else "")
        plotter.add_text(f"deformed structure, displacement x {factor}\ngrey: its reference shape; "
                         f"largest displacement {largest:.4g} m", font_size=11, color="black", position="upper_left")
        plotter.show_axes()
        # y is up in fsi's scenes (gravity along -y): seen from the front (+z), above and to the right
        plotter.view_vector((0.6, 0.45, 1.0), viewup=(0.0, 1.0, 0.0))
        plotter.camera.zoom(0.8)
        try:
            if Path(path).suffix.lower() == ".png":
                with replacing(path) as tmp:
                    plotter.screenshot(str(tmp))
            else:  # VTK's screenshots are rasters: a PDF or SVG holds the rendered image
                _raster_in(plotter.screenshot(None, return_img=True), Path(path), dpi)
        except OSError as exc:
            raise IOFailure.from_os(exc, path) from None
    finally:
        plotter.close()
    return {"magnification": shown, "largest": largest}


def _raster_in(image: np.ndarray, path: Path, dpi: int) -> None:
    """The rendered image as a PDF or SVG page of its own size at `dpi` (output.dpi: the raster's)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    height, width = image.shape[:2]
    fig = plt.figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    try:
        fig.add_axes((0, 0, 1, 1)).imshow(image, interpolation="none")
        fig.axes[0].set_axis_off()
        fmt = path.suffix.lstrip(".").lower()
        metadata = {"Date": None} if fmt == "svg" else {"CreationDate": None}  # the same picture, the same file
        with replacing(path) as tmp:
            fig.savefig(tmp, format=fmt, dpi=dpi, metadata=metadata)
    finally:
        plt.close(fig)
