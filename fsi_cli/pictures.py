"""Off-screen PNG pictures like the paper's Figures 4 and 5 (pyvista, no display)."""

from __future__ import annotations

import os
import threading
from functools import wraps
from pathlib import Path

import numpy as np

from .fields import TriMesh, replacing

# VTK tries X first and warns without a display; EGL (Mesa) renders off screen.
# An empty value makes VTK crash, so only a real choice is kept.
if not os.environ.get("VTK_DEFAULT_OPENGL_WINDOW"):
    os.environ["VTK_DEFAULT_OPENGL_WINDOW"] = "vtkEGLRenderWindow"


# VTK rendering is not thread-safe: sweeps run points in threads, so pictures take turns.
_RENDER_LOCK = threading.Lock()


def _one_at_a_time(func):
    @wraps(func)
    def wrapper(*args, **kwargs):
        with _RENDER_LOCK:
            import pyvista  # noqa: F401  (imported under the lock: a half-imported module has no Plotter)

            return func(*args, **kwargs)
    return wrapper


def preload() -> None:
    """Import pyvista and render a tiny scene once, under the render lock like the pictures, so that
    a run can pay for both in the background while FreeFem++ works: the first off-screen render
    of a process costs half a second (Mesa's EGL context and shaders), the next ones a tenth."""
    with _RENDER_LOCK:
        import pyvista as pv

        plotter = pv.Plotter(off_screen=True, window_size=(32, 32))
        plotter.add_mesh(pv.Triangle())
        plotter.render()
        plotter.close()


def _grid(mesh: TriMesh, points2d: np.ndarray | None = None):
    import pyvista as pv

    pts = mesh.points if points2d is None else points2d
    pts3 = np.column_stack([pts, np.zeros(len(pts))])
    faces = np.column_stack([np.full(mesh.n_triangles, 3), mesh.triangles]).ravel()
    return pv.PolyData(pts3, faces)


def _view(plotter, bounds, margin=0.05):
    x0, x1, y0, y1 = bounds
    dx, dy = x1 - x0, y1 - y0
    plotter.view_xy()
    plotter.camera.parallel_projection = True
    plotter.camera.focal_point = ((x0 + x1) / 2, (y0 + y1) / 2, 0)
    plotter.camera.position = ((x0 + x1) / 2, (y0 + y1) / 2, 10 * max(dx, dy))
    aspect = plotter.window_size[0] / plotter.window_size[1]
    plotter.camera.parallel_scale = (1 + margin) * max(dy, dx / aspect) / 2


def _save(plotter, path: Path) -> None:
    with replacing(path) as tmp:
        plotter.screenshot(str(tmp))
    plotter.close()


@_one_at_a_time
def deformed_structure(path: Path, mesh: TriMesh, displacement: np.ndarray, magnification: float) -> None:
    """Figure 4: the initial and the deformed structure mesh, displacement magnified."""
    import pyvista as pv

    initial = _grid(mesh)
    deformed = _grid(mesh, mesh.points + magnification * displacement)
    deformed["displacement (m)"] = np.hypot(displacement[:, 0], displacement[:, 1])
    p = pv.Plotter(off_screen=True, window_size=(700, 900))
    p.set_background("white")
    p.add_mesh(initial, style="wireframe", color="gray", line_width=1)
    p.add_mesh(deformed, scalars="displacement (m)", show_edges=True, edge_color="black", cmap="viridis",
               scalar_bar_args={"title": "displacement (m)", "color": "black", "vertical": True, "position_x": 0.82, "position_y": 0.1, "width": 0.08, "height": 0.7})
    p.add_text(f"initial (grey) and deformed structure, magnification {magnification:g}", font_size=10, color="black")
    allpts = np.vstack([mesh.points, mesh.points + magnification * displacement])
    _view(p, (allpts[:, 0].min(), allpts[:, 0].max(), allpts[:, 1].min(), allpts[:, 1].max()), margin=0.15)
    _save(p, path)


@_one_at_a_time
def velocity_around_structure(path: Path, fluid_mesh: TriMesh, velocity: np.ndarray,
                              structure_mesh: TriMesh | None, displacement: np.ndarray | None) -> None:
    """Figure 5: the fluid velocity magnitude around the final position of the structure."""
    import pyvista as pv

    grid = _grid(fluid_mesh)
    grid["speed (m/s)"] = np.hypot(velocity[:, 0], velocity[:, 1])
    fb = fluid_mesh.points
    final = None
    if structure_mesh is None:  # a fluid-only scene: all of D
        window = (fb[:, 0].min(), fb[:, 0].max(), fb[:, 1].min(), fb[:, 1].max())
    else:
        moved = structure_mesh.points + (0.0 if displacement is None else displacement)
        final = _grid(structure_mesh, moved)
        xs, ys = final.points[:, 0], final.points[:, 1]
        pad = max(xs.max() - xs.min(), ys.max() - ys.min())
        window = (max(fb[:, 0].min(), xs.min() - pad), min(fb[:, 0].max(), xs.max() + pad),
                  max(fb[:, 1].min(), ys.min() - 0.5 * pad), min(fb[:, 1].max(), ys.max() + 0.5 * pad))
    p = pv.Plotter(off_screen=True, window_size=(900, 800))
    p.set_background("white")
    p.add_mesh(grid, scalars="speed (m/s)", cmap="turbo",
               scalar_bar_args={"title": "speed (m/s)", "color": "black"})
    if final is not None:
        p.add_mesh(final.extract_feature_edges(boundary_edges=True, feature_edges=False, manifold_edges=False,
                                               non_manifold_edges=False),
                   color="white", line_width=2)
    p.add_text("fluid velocity" + ("" if final is None else " around the final structure"), font_size=10, color="black")
    _view(p, window, margin=0.02)
    _save(p, path)
