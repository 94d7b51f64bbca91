"""The picture of a 3D flow: the speed on the mid-plane z = origin_z + size_z / 2, with the
holes' cuts left blank. VTK's slice filter (through pyvista, no rendering, so no screen) cuts
the tetrahedra; matplotlib (Agg, off screen) draws the triangles of the cut."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import IOFailure
from .files import replacing


def midplane_slice(mesh, flow: dict, z: float):
    """The triangles where the plane z cuts the mesh: (points (n, 3), triangles (m, 3), speed (n,))."""
    import pyvista as pv

    grid = pv.UnstructuredGrid({pv.CellType.TETRA: mesh.tetrahedra}, mesh.points)
    grid.point_data["speed"] = np.linalg.norm(flow["velocity"], axis=1)
    cut = grid.slice(normal="z", origin=(0.0, 0.0, z)).triangulate()
    if cut.n_cells == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0)
    triangles = np.asarray(cut.faces).reshape(-1, 4)[:, 1:]
    return np.asarray(cut.points), triangles, np.asarray(cut.point_data["speed"])


def midplane(mesh, flow: dict, box, path: Path, dpi: int = 120) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.tri import Triangulation

    z = box.origin[2] + box.size[2] / 2
    points, triangles, speed = midplane_slice(mesh, flow, z)
    (x0, x1), (y0, y1) = box.bounds[0], box.bounds[1]
    width = 8.0
    height = max(2.0, min(8.0, width * (y1 - y0) / (x1 - x0) + 1.0))
    fig, ax = plt.subplots(figsize=(width, height), layout="constrained")
    try:
        if len(triangles):
            shaded = ax.tripcolor(Triangulation(points[:, 0], points[:, 1], triangles), speed, shading="gouraud",
                                  cmap="viridis")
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
