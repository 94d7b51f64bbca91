"""The pictures of a 3D run.

The flow: the speed on the mid-plane z = origin_z + size_z / 2, with the holes' cuts left blank.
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


def midplane_grid(mesh, flow: dict, box, z: float, columns: int = 1000):
    """The speed on a grid of the plane z over the box's x and y: (x, y, speed), the speed a
    masked array, masked outside the fluid (in a hole)."""
    import pyvista as pv

    (x0, x1), (y0, y1) = box.bounds[0], box.bounds[1]
    nx = columns
    ny = max(2, round(columns * (y1 - y0) / (x1 - x0)))
    grid = pv.UnstructuredGrid({pv.CellType.TETRA: mesh.tetrahedra}, mesh.points)
    grid.point_data["speed"] = np.linalg.norm(flow["velocity"], axis=1)
    plane = pv.ImageData(dimensions=(nx, ny, 1), spacing=((x1 - x0) / (nx - 1), (y1 - y0) / (ny - 1), 1.0),
                         origin=(x0, y0, z))
    sampled = plane.sample(grid)
    speed = np.asarray(sampled.point_data["speed"]).reshape(ny, nx)
    inside = np.asarray(sampled.point_data["vtkValidPointMask"]).reshape(ny, nx).astype(bool)
    return np.linspace(x0, x1, nx), np.linspace(y0, y1, ny), np.ma.masked_array(speed, mask=~inside)


def midplane(mesh, flow: dict, box, path: Path, dpi: int = 120) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    z = box.origin[2] + box.size[2] / 2
    (x0, x1), (y0, y1) = box.bounds[0], box.bounds[1]
    xs, ys, speed = midplane_grid(mesh, flow, box, z)
    width = 8.0
    height = max(2.0, min(8.0, width * (y1 - y0) / (x1 - x0) + 1.0))
    fig, ax = plt.subplots(figsize=(width, height), layout="constrained")
    try:
        shaded = ax.imshow(speed, origin="lower", extent=(x0, x1, y0, y1), cmap="viridis", interpolation="bilinear")
        fig.colorbar(shaded, ax=ax, label="|v| (m/s)")
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f"speed on the mid-plane z = {z:g} m")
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
                       magnification: float | None = None, window: tuple[int, int] = (1000, 750)) -> dict:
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
            with replacing(path) as tmp:
                plotter.screenshot(str(tmp))
        except OSError as exc:
            raise IOFailure.from_os(exc, path) from None
    finally:
        plotter.close()
    return {"magnification": shown, "largest": largest}
