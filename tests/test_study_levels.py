"""`fsi study --refine`: what a level changes. Every mesh length of the scene halves together
(the box's sides, the holes' arcs, the structure's sides, the closing arc of a clamped flap) and
epsilon = "auto" follows the level's mesh size; a mesh read from a file cannot be refined."""

import json
import re

import pytest
from click.testing import CliRunner

from fsi_cli import case as case_mod
from fsi_cli import freefem, study, templates
from fsi_cli.case.schema import AUTO_EPSILON
from fsi_cli.cli import main
from fsi_cli.resources import cases_dir
from test_meshfiles import poiseuille_case, rectangle_gmsh

FSI1 = cases_dir() / "validation" / "fsi1.toml"
# two levels of benchmarks/fsi1.py's "test" size (0.004 at the cylinder and the flap, 0.04 in the
# channel) and the one twice as coarse: the mesh step alone takes a second
TEST_SIZE = {"geometry.fluid.mesh_size": 0.04, "geometry.holes.cylinder.mesh_size": 0.004,
             "geometry.structure.mesh_size": 0.004, "output.pictures": False}


def border_counts(script: str) -> dict[str, int]:
    """The number of segments of every border the mesh script's buildmesh call draws."""
    call = re.search(r"mesh Th = buildmesh\((.*?)\);", script, re.S).group(1)
    return {name: abs(int(n)) for name, n in re.findall(r"(\w+)\((-?\d+)\)", call)}


def mesh(case, folder) -> int:
    folder.mkdir()
    templates.write(templates.render(case), folder)
    freefem.run_script(freefem.locate(), folder / "mesh.edp", folder, folder / "mesh.log", timeout=120)
    return int(re.search(r"fluid mesh: (\d+) triangles", (folder / "mesh.log").read_text()).group(1))


def test_a_refine_level_halves_every_mesh_length_and_epsilon_follows(tmp_path):
    base = case_mod.with_overrides(case_mod.load(FSI1), **TEST_SIZE)
    knob = study.mesh_knob(2, coarse=True)
    assert knob.values == [2.0, 1.0] and knob.order == study.MESH_ORDER
    levels = [study.level_case(base, knob, v) for v in knob.values]
    counts = [border_counts(templates.render(c)["mesh"]) for c in levels]
    assert counts[0].keys() == counts[1].keys() and len(counts[0]) >= 8  # box, cylinder arcs, flap sides
    for name in counts[0]:
        # ceil() and round() of a length over a halved size: twice the segments, give or take one
        assert abs(counts[1][name] - 2 * counts[0][name]) <= 1, (name, counts[0][name], counts[1][name])
    for c, scale in zip(levels, knob.values):
        h = 0.004 * scale
        assert c.geometry.structure.mesh_size == pytest.approx(h) and c.geometry.holes[0].mesh_size == pytest.approx(h)
        assert c.geometry.fluid.mesh_size == pytest.approx(0.04 * scale)
        # "auto" is resolved again at each level: epsilon = 1e-3 h^2 / mu_F with the level's h
        assert c.penalization.auto and c.penalization.epsilon == pytest.approx(AUTO_EPSILON * h**2 / c.fluid.viscosity)
    coarse, fine = (mesh(c, tmp_path / f"level{i}") for i, c in enumerate(levels))
    assert 3.5 < fine / coarse < 4.6  # a halved mesh size in 2D: about four times the triangles


def test_refine_refuses_a_mesh_read_from_a_file(tmp_path):
    rectangle_gmsh(tmp_path / "channel.msh", 0, 0, 6, 1, 12, 2,
                   {"left": "inlet", "right": "outlet", "bottom": "walls", "top": "walls"})
    path = poiseuille_case(tmp_path, "channel.msh")
    out = tmp_path / "study"
    res = CliRunner().invoke(main, ["study", str(path), "--refine", "2", "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert "geometry.fluid.mesh_file" in res.stderr and "--refine" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and not out.exists()


def test_a_study_records_each_levels_epsilon_and_mesh(tmp_path):
    # FSI1 at twice and four times the "test" size: two levels in seconds
    out = tmp_path / "study"
    sizes = {"geometry.fluid.mesh_size": 0.08, "geometry.holes.cylinder.mesh_size": 0.008,
             "geometry.structure.mesh_size": 0.008, "output.pictures": "false", "output.vtk_every_iteration": "false"}
    res = CliRunner().invoke(main, ["study", str(FSI1), "--refine", "1", "--coarse", "--out", str(out), "--quiet",
                                    "--accept-invalid", *(a for k, v in sizes.items() for a in ("--set", f"{k}={v}"))])
    assert res.exit_code == 0, res.output
    rows = json.loads((out / "study.json").read_text())["rows"]
    assert [r["value"] for r in rows] == [2.0, 1.0]
    assert rows[0]["epsilon"] == pytest.approx(AUTO_EPSILON * 0.016**2) and rows[1]["epsilon"] == pytest.approx(
        AUTO_EPSILON * 0.008**2)  # mu_F = 1: a quarter per level, as "auto" defines it
    assert 3.0 < rows[1]["fluid_triangles"] / rows[0]["fluid_triangles"] < 5.0
    assert "epsilon" in (out / "study.csv").read_text().splitlines()[0].split(",")
    # two levels of the mesh: Richardson at second order times 3, i.e. the last change itself
    drag = [r["drag"] for r in rows]
    assert rows[1]["drag_estimate_method"] == "two_levels"
    assert rows[1]["drag_estimated_error"] == pytest.approx(abs(drag[1] - drag[0]))
