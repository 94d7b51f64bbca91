"""Pictures: the magnification follows the displacement (never below 1 unless asked), colour bars
never cover the structure, every text lies inside its figure, a cropped window is said, the
convergence picture shows what the stopping test compares (negative relaxation factors too), the
study's picture gives each knob its style and counts what a log axis cannot draw, and pictures
come as PNG, PDF or SVG at the case's dpi."""

from pathlib import Path

import meshio
import numpy as np
import pytest

from conftest import COARSE, set_key
from fsi_cli import case as case_mod
from fsi_cli import output, pictures, pipeline, study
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


def flap(length=0.35, thickness=0.02) -> TriMesh:
    m = column(length, thickness, 35, 2)
    return TriMesh(m.points + [0.249, 0.19], m.triangles, m.triangle_labels, m.edges, m.edge_labels)


def flap_bending(mesh: TriMesh, tip: float) -> np.ndarray:
    x = (mesh.points[:, 0] - mesh.points[:, 0].min()) / np.ptp(mesh.points[:, 0])
    return np.column_stack([np.zeros(len(x)), tip * x**2])


@pytest.mark.parametrize("tip", [0.058, 0.1, 0.2, 1.0, 60.0])
def test_a_chosen_magnification_never_shrinks_a_large_deflection(tip):
    # a 0.35 m flap bent by 0.2 m was drawn x 0.2: the picture showed a fifth of the real deflection
    assert pictures.magnification_for(flap(), flap_bending(flap(), tip)) == 1.0


def test_a_magnification_below_one_is_drawn_when_the_case_asks_for_it(tmp_path):
    mesh = flap()
    layout = pictures.deformed_structure(tmp_path / "d.png", mesh, flap_bending(mesh, 0.2), magnification=0.5)
    assert layout["magnification"] == 0.5


@pytest.fixture
def kept(monkeypatch):
    """The figures the pictures draw, left open after saving so a test can measure them."""
    figures = []
    monkeypatch.setattr(pictures, "_close", figures.append)
    return figures


def inside(fig) -> None:
    width, height = fig.bbox.width, fig.bbox.height
    texts = output.drawn_texts(fig)
    assert texts, "no text measured"
    for text, (x0, y0, x1, y1) in texts:
        assert x0 >= -0.5 and y0 >= -0.5 and x1 <= width + 0.5 and y1 <= height + 0.5, \
            f"{text!r} at {[x0, y0, x1, y1]} leaves the {width:.0f} x {height:.0f} figure"


# the quick start's history (two iterations, a max displacement that changes in its 7th digit)
# and an Aitken run's factors, negative as Aitken's may be
QUICK_START = [{"iteration": 1, "convergence_measure": 5.45, "relaxation": 1.0, "max_displacement": 0.1022917,
                "drag": 150.202}, {"iteration": 2, "convergence_measure": 1.38e-4, "relaxation": 1.0,
                                   "max_displacement": 0.1022912, "drag": 150.202}]
AITKEN = [{"iteration": i + 1, "convergence_measure": c, "relaxation": w, "max_displacement": d, "drag": 14.37 + 0.01 * i}
          for i, (c, w, d) in enumerate([(1.0, 0.5, 0.0078), (1.14, -0.49, 0.0016), (0.48, -1.29, 0.00167),
                                         (0.39, -5.81, 0.00166), (0.0, 0.98, 0.0017)])]


@pytest.mark.parametrize("history", [QUICK_START, AITKEN], ids=["quick_start", "aitken"])
def test_every_text_of_the_convergence_picture_lies_inside_it(tmp_path, kept, history):
    pictures.convergence(tmp_path / "c.png", history, 1e-2, "absolute")
    inside(kept[0])


def test_the_convergence_picture_shows_negative_relaxation_factors_and_says_what_a_log_axis_leaves_out(tmp_path, kept):
    pictures.convergence(tmp_path / "c.png", AITKEN, 1e-3, "relative")
    fig = kept[0]
    twin = next(ax for ax in fig.axes if ax.get_ylabel() == "relaxation factor")
    lo, hi = twin.get_ylim()
    assert lo < -5.81 and hi > 1.0
    legend = [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
    assert any("1 iteration with a change of 0 not shown" in t for t in legend), legend


def test_the_convergence_picture_labels_a_barely_moving_value_with_a_few_digits(tmp_path, kept):
    pictures.convergence(tmp_path / "c.png", QUICK_START, 1e-2, "absolute")
    fig = kept[0]
    output.drawn_texts(fig)  # places the ticks
    ax = next(ax for ax in fig.axes if ax.get_ylabel() == "max |u| (m)")
    labels = [t.get_text().replace("\u2212", "-") for t in ax.get_yticklabels() if t.get_text()]
    assert labels and all(len(label.lstrip("-").replace(".", "").lstrip("0")) <= 4 for label in labels), labels


@pytest.mark.parametrize("shape", ["building", "flap"])
def test_every_text_of_the_structure_and_velocity_pictures_lies_inside_them(tmp_path, kept, shape):
    if shape == "building":
        structure, disp = column(), bending(column(), 0.1023)
        fluid = column(750.0, 540.0, 30, 20)
    else:
        structure, disp = flap(), flap_bending(flap(), 0.0017)
        fluid = column(2.5, 0.41, 50, 8)
    velocity = np.column_stack([fluid.points[:, 1], np.zeros(fluid.n_vertices)])
    pictures.deformed_structure(tmp_path / "d.png", structure, disp)
    layout = pictures.velocity_around_structure(tmp_path / "v.png", fluid, velocity, structure, disp)
    for fig in kept:
        inside(fig)
    assert not boxes_overlap(layout["colorbar"], layout["axes"])
    # the velocity picture shows a window of the box: it says so, in the picture
    assert layout["cropped"]
    assert any(text.startswith("cropped to x") for text, _ in output.drawn_texts(kept[1]))


def test_the_whole_box_is_not_called_cropped(tmp_path, kept):
    fluid = column(2.5, 0.41, 50, 8)
    velocity = np.column_stack([fluid.points[:, 1], np.zeros(fluid.n_vertices)])
    layout = pictures.velocity_around_structure(tmp_path / "v.png", fluid, velocity, None, None)
    assert not layout["cropped"]
    assert not any("cropped" in text for text, _ in output.drawn_texts(kept[0]))


def test_a_text_wider_than_the_figure_still_shows_whole(tmp_path):
    fig, ax = output.new_figure((2.0, 2.0), layout="constrained")
    ax.set_title("a title far wider than a figure two inches across, as a long case title would be")
    outside = output.save_figure(fig, tmp_path / "wide.png", dpi=100)
    assert outside  # the check sees it...
    from PIL import Image

    assert Image.open(tmp_path / "wide.png").size[0] > 200  # ...and the saved picture grows around it


def test_fixed_margins_that_cut_a_label_are_replaced_by_a_layout(tmp_path):
    fig, ax = output.new_figure((4.0, 3.0))
    fig.subplots_adjust(left=0.0, bottom=0.0)  # the y label and the ticks fall off the left and bottom
    ax.set_ylabel("max |u| (m)")
    ax.plot([1, 2], [0.1022917, 0.1022912])
    assert output.texts_outside(fig)
    assert output.save_figure(fig, tmp_path / "m.png", close=False) == []
    inside(fig)


@pytest.mark.parametrize("fmt, magic", [("pdf", b"%PDF"), ("svg", b"<?xml")])
def test_pictures_for_a_paper_come_as_vector_files(tmp_path, fmt, magic):
    mesh = flap()
    pictures.deformed_structure(tmp_path / f"d.{fmt}", mesh, flap_bending(mesh, 0.0017))
    pictures.convergence(tmp_path / f"c.{fmt}", AITKEN, 1e-3, "relative")
    for name in ("d", "c"):
        data = (tmp_path / f"{name}.{fmt}").read_bytes()
        assert data.startswith(magic) and len(data) > 5_000
    if fmt == "svg":
        assert b"<svg" in (tmp_path / "c.svg").read_bytes()[:2000]


def test_the_dpi_sets_the_pixels_of_a_png(tmp_path):
    from PIL import Image

    sizes = {}
    for dpi in (100, 300):
        pictures.convergence(tmp_path / f"c{dpi}.png", QUICK_START, 1e-2, "absolute", dpi=dpi)
        sizes[dpi] = Image.open(tmp_path / f"c{dpi}.png").size
    assert sizes[300][0] == pytest.approx(3 * sizes[100][0], abs=3)


def study_rows(tolerance_errors):
    """Rows as study._study_rows writes them: a mesh knob and a tolerance knob, each with drag."""
    rows = []
    for level, (s, e) in enumerate([(2.0, 0.08), (4.0, 0.02), (9.0, 0.005)]):
        rows.append({"knob": "mesh", "level": level, "seconds": s, "drag_estimated_relative_error": e})
    for level, e in enumerate(tolerance_errors):
        rows.append({"knob": "coupling.tolerance", "level": level, "seconds": 1.5 + level,
                     "drag_estimated_relative_error": e})
    return rows


@pytest.fixture
def kept_saves(monkeypatch):
    figures = []
    save = output.save_figure

    def keep(fig, path, close=True, **kw):
        figures.append(fig)
        return save(fig, path, close=False, **kw)
    monkeypatch.setattr(output, "save_figure", keep)
    return figures


def test_the_study_picture_gives_each_knob_its_style_and_counts_the_zeros_it_cannot_draw(tmp_path, kept_saves):
    study.plot(tmp_path / "study.png", study_rows([0.03, 0.0, 0.0]), ["drag"], {})
    fig = kept_saves[0]
    ax = fig.axes[0]
    by_knob = {line.get_label().split(":")[0]: line for line in ax.lines}
    mesh, tol = by_knob["mesh"], by_knob["coupling.tolerance"]
    assert (mesh.get_color(), mesh.get_marker()) != (tol.get_color(), tol.get_marker())
    assert mesh.get_color() != tol.get_color() and mesh.get_marker() != tol.get_marker()
    legend = [t.get_text() for lg in [*fig.legends, *(a.get_legend() for a in fig.axes if a.get_legend())]
              for t in lg.get_texts()]
    assert any(t.startswith("coupling.tolerance: 2 points at 0") for t in legend), legend
    inside(fig)


def test_the_study_picture_axis_spans_the_decades_it_draws(tmp_path, kept_saves):
    # a tolerance level at round-off (1e-15 relative) once stretched the axis down to 1e-13 %
    study.plot(tmp_path / "study.png", study_rows([0.03, 0.01, 1e-15]), ["drag"], {})
    lo, hi = kept_saves[0].axes[0].get_ylim()
    assert lo == pytest.approx(0.1) and hi == pytest.approx(10.0)


def test_picture_keys_are_checked():
    from conftest import case_with
    from fsi_cli.errors import CaseError

    assert case_with(output__picture_format="pdf", output__dpi=300).output.dpi == 300
    for key, value in [("picture_format", "jpeg"), ("picture_format", 1), ("dpi", 300.0), ("dpi", True),
                       ("dpi", 10), ("dpi", 100_000), ("dpi", "300")]:
        with pytest.raises(CaseError, match=rf"output\.{key}"):
            case_with(**{f"output__{key}": value})


@pytest.mark.freefem
def test_a_run_writes_its_pictures_in_the_case_format_and_its_text_beside_the_vtk(tmp_path):
    from conftest import make_case

    path = make_case(tmp_path, output__picture_format="svg", output__dpi=80)
    result = pipeline.run(case_mod.load(path), tmp_path / "run")
    figures = tmp_path / "run" / "figures"
    assert sorted(p.name for p in figures.iterdir()) == ["convergence.svg", "deformed_structure.svg", "velocity.svg"]
    assert result.summary["files"]["velocity_svg"] == "figures/velocity.svg"
    assert "velocity_png" not in result.summary["files"]
    assert result.summary["files"]["fields_text"] == "vtk/fields.json"
