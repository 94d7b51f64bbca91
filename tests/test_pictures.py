"""Pictures: the magnification follows the displacement, colour bars never cover the structure,
every picture has axes, and the convergence picture shows what the stopping test compares."""

from pathlib import Path

import meshio
import numpy as np
import pytest

from conftest import COARSE, set_key
from fsi_cli import case as case_mod
from fsi_cli import pictures, pipeline
from fsi_cli.fields import TriMesh

CASES = Path(__file__).resolve().parent.parent / "cases"


def column(width=30.0, height=180.0, nx=4, ny=24) -> TriMesh:
    xs, ys = np.linspace(0, width, nx + 1), np.linspace(0, height, ny + 1)
    X, Y = np.meshgrid(xs, ys)
    pts = np.column_stack([X.ravel(), Y.ravel()])
    idx = lambda i, j: j * (nx + 1) + i  # noqa: E731
    tris = [t for j in range(ny) for i in range(nx)
            for t in ((idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)), (idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)))]
    return TriMesh(pts, np.array(tris), np.ones(len(tris), dtype=int), np.zeros((0, 2), dtype=int), np.zeros(0, dtype=int))


def bending(mesh: TriMesh, tip: float) -> np.ndarray:
    y = mesh.points[:, 1] / mesh.points[:, 1].max()
    return np.column_stack([tip * y**2, np.zeros(len(y))])


@pytest.mark.parametrize("tip, expected", [(4.6, 5.0), (0.1023, 200.0), (28.0, 1.0), (1e-4, 2e5)])
def test_the_magnification_draws_the_largest_displacement_at_a_tenth_to_a_fifth_of_the_size(tip, expected):
    mesh = column()
    m = pictures.magnification_for(mesh, bending(mesh, tip))
    assert m == pytest.approx(expected)
    assert 0.06 <= m * tip / 180.0 <= 0.3  # 1-2-5 steps: within a factor 2 of 15 %
    assert m / 10 ** np.floor(np.log10(m)) in (1.0, 2.0, 5.0)


def test_a_still_structure_is_drawn_at_magnification_one():
    mesh = column()
    assert pictures.magnification_for(mesh, np.zeros((mesh.n_vertices, 2))) == 1.0


def boxes_overlap(a, b) -> bool:
    return not (a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1])


def test_the_soft_building_picture_keeps_its_colour_bar_off_the_structure(tmp_path):
    data = case_mod.parse_toml((CASES / "hard" / "soft_building.toml").read_text())
    for key, value in COARSE.items():
        set_key(data, key, value)
    set_key(data, "output.pictures", False)
    result = pipeline.run(case_mod.validate(data), tmp_path / "run")
    assert result.status in ("converged", "converged_invalid")  # the linear law at 4 m of sway: invalid
    vtu = meshio.read(tmp_path / "run" / "vtk" / "structure_final.vtu")
    mesh = TriMesh(vtu.points[:, :2], vtu.cells_dict["triangle"], np.ones(len(vtu.cells_dict["triangle"]), dtype=int),
                   np.zeros((0, 2), dtype=int), np.zeros(0, dtype=int))
    disp = np.asarray(vtu.point_data["displacement"])[:, :2]
    assert np.hypot(disp[:, 0], disp[:, 1]).max() > 2.0  # metres: a large deflection, the hard part
    layout = pictures.deformed_structure(tmp_path / "deformed.png", mesh, disp)
    assert not boxes_overlap(layout["colorbar"], layout["structure"])
    assert not boxes_overlap(layout["colorbar"], layout["axes"])
    drawn = layout["magnification"] * np.hypot(disp[:, 0], disp[:, 1]).max()
    assert drawn < 0.35 * 180.0  # not a banana
    assert (tmp_path / "deformed.png").stat().st_size > 10_000


def test_the_velocity_picture_keeps_its_colour_bar_beside_the_flow(tmp_path):
    fluid = column(750.0, 540.0, 30, 20)
    velocity = np.column_stack([fluid.points[:, 1] / 5.4, np.zeros(fluid.n_vertices)])
    structure = column()
    structure = TriMesh(structure.points + [180.0, 0.0], structure.triangles, structure.triangle_labels,
                        structure.edges, structure.edge_labels)
    layout = pictures.velocity_around_structure(tmp_path / "v.png", fluid, velocity, structure, None)
    assert not boxes_overlap(layout["colorbar"], layout["axes"])
    assert (tmp_path / "v.png").stat().st_size > 10_000


def test_the_convergence_picture_shows_the_tested_measure_the_displacement_and_the_drag(tmp_path):
    history = [{"iteration": i, "convergence_measure": 10.0 ** -i, "relaxation": 0.5, "max_displacement": 0.1 + 0.01 / i,
                "drag": 150.0 + 1 / i} for i in range(1, 6)]
    layout = pictures.convergence(tmp_path / "c.png", history, 1e-3, "relative")
    assert layout["panels"] == ["convergence_measure", "max_displacement", "drag"]
    assert (tmp_path / "c.png").stat().st_size > 10_000
