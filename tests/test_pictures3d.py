"""The 3D structure's picture (pictures3d.deformed_structure): rendered off screen with no display
and no warning, the deformed shape where the displacement puts it, the magnification chosen by the
2D rule from the 3D displacement's length."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent

pv = pytest.importorskip("pyvista")


def beam(nx=21):
    """A cantilever box 1 x 0.1 x 0.2 m as tetrahedra, bent down (-y) by 2 mm at its free end x = 1."""
    box = pv.ImageData(dimensions=(nx, 4, 5), spacing=(1 / (nx - 1), 0.1 / 3, 0.05)).cast_to_unstructured_grid()
    box = box.triangulate()
    points = np.asarray(box.points)
    tets = box.cells_dict[pv.CellType.TETRA]
    x = points[:, 0]
    u = np.zeros_like(points)
    u[:, 1] = -0.002 * x**2 * (3 - x) / 2
    return points, tets, u


def image(path):
    import matplotlib.image

    return matplotlib.image.imread(str(path))[..., :3]


def test_the_picture_colours_the_structure_by_its_displacement(tmp_path):
    from fsi_cli import pictures3d

    points, tets, u = beam()
    out = pictures3d.deformed_structure(points, tets, u, tmp_path / "bent.png")
    assert out == {"magnification": 100.0, "largest": pytest.approx(0.002)}
    img = image(tmp_path / "bent.png")
    assert img.shape == (750, 1000, 3)
    scene = img[:, 160:830]  # left of the colour bar, right of the axes' widget
    spread = scene.max(axis=2) - scene.min(axis=2)
    coloured = spread > 0.15
    grey = (spread < 0.05) & (scene.mean(axis=2) > 0.25) & (scene.mean(axis=2) < 0.8)
    assert coloured.sum() > 0.03 * coloured.size and grey.sum() > 200  # the solid, and the reference's lines
    columns = np.nonzero(coloured.any(axis=0))[0]
    width = columns.max() - columns.min()
    def mean_colour(lo, hi):
        part = scene[:, lo:hi][coloured[:, lo:hi]]
        return part.mean(axis=0)
    root = mean_colour(columns.min(), columns.min() + width // 20)
    tip = mean_colour(columns.max() - width // 20, columns.max() + 1)
    # viridis: dark purple at 0 (the clamped root, on the left), yellow at the largest (the tip)
    assert root[1] < 0.3 and root[2] > root[1], root
    assert tip[0] > 0.5 and tip[1] > 0.5 and tip[2] < 0.4, tip


def test_the_magnification_counts_every_component(tmp_path):
    from fsi_cli import pictures3d

    points, tets, _ = beam(nx=6)
    u = np.zeros_like(points)
    u[:, 2] = 0.02 * points[:, 0]  # out of the x-y plane only: a 2D length would see nothing
    out = pictures3d.deformed_structure(points, tets, u, tmp_path / "z.png")
    assert out == {"magnification": 10.0, "largest": pytest.approx(0.02)}


def test_no_display_no_warning(tmp_path):
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(ROOT)!r})
        sys.path.insert(0, {str(ROOT / 'tests')!r})
        from pathlib import Path
        from test_pictures3d import beam
        from fsi_cli import pictures3d
        points, tets, u = beam(nx=6)
        pictures3d.deformed_structure(points, tets, u, Path({str(tmp_path / 'p.png')!r}))
    """)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "VTK_DEFAULT_OPENGL_WINDOW", "WAYLAND_DISPLAY")}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "WARN" not in done.stderr and "ERR" not in done.stderr, done.stderr[-2000:]
    assert (tmp_path / "p.png").stat().st_size > 1000
