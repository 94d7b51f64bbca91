"""The picture of a 3D flow: the speed on the mid-plane z = origin_z + size_z / 2, with the
holes' cuts left blank. VTK's probe filter (through pyvista, no rendering, so no screen)
interpolates the flow on a grid of points of the plane, with a mask of the points outside the
mesh; matplotlib (Agg, off screen) draws it. Slicing the tetrahedra instead drew the slivers of
the cut as dark lines."""

from __future__ import annotations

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
