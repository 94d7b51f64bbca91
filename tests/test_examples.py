"""Each case under cases/ is a regression test: it runs and a number from it is checked."""

import math
from pathlib import Path

import pytest
from click.testing import CliRunner

from fsi_cli import case as case_mod
from fsi_cli import pipeline, sweep
from fsi_cli.cli import main
from fsi_cli.resources import cases_dir

ALL_CASES = sorted(p.relative_to(cases_dir()).as_posix() for p in cases_dir().rglob("*.toml"))


@pytest.mark.parametrize("name", ALL_CASES)
def test_every_case_file_validates(name):
    case_mod.load(cases_dir() / name)


def test_tall_building_at_the_papers_resolution(tmp_path):
    # paper, section 8: 2 iterations, max displacement 0.12 m; measured on a uniform mesh (docs/validation.md): 0.103 m
    c = case_mod.load(cases_dir() / "tall_building.toml")
    s = pipeline.run(c, tmp_path / "run").summary
    assert s["converged"] and s["iterations"] <= 3
    assert 0.09 <= s["max_displacement"] <= 0.13
    assert 15_000 <= s["mesh"]["fluid_triangles"] <= 19_000
    assert s["mesh"]["structure_triangles"] == 192 and s["mesh"]["structure_vertices"] == 125


def test_tall_building_table_1_ratio_is_constant(tmp_path):
    # paper, Table 1: ||v||/eps nearly constant for eps = 1e-3, 5e-4, 1e-4
    c = case_mod.with_overrides(case_mod.load(cases_dir() / "tall_building.toml"),
                                **{"output.pictures": False, "output.vtk_every_iteration": False})
    result = sweep.sweep_eps(c, [1e-3, 5e-4, 1e-4], tmp_path / "sweep", jobs=2)
    ratios = [r["v_over_epsilon"] for r in result.rows]
    assert all(r["converged"] for r in result.rows)
    assert (max(ratios) - min(ratios)) / min(ratios) < 0.10
    assert 1.0 < ratios[0] < 20.0


def test_default_case_runs_with_no_argument(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(main, ["run", "--quiet"])
    assert res.exit_code == 0, res.output
    assert "converged in" in res.stdout and "fsi-results/tall_building" in res.stdout
    assert (tmp_path / "fsi-results" / "tall_building" / "summary.json").is_file()


def test_soft_building_aitken_needs_at_most_half_the_plain_iterations(tmp_path):
    # docs/coupling.md: the plain iteration needs 12 iterations at tol 0.01 on this stress case
    c = case_mod.with_overrides(case_mod.load(cases_dir() / "hard" / "soft_building.toml"),
                                **{"output.pictures": False, "output.vtk_every_iteration": False})
    aitken = pipeline.run(c, tmp_path / "aitken").summary
    plain = pipeline.run(case_mod.with_overrides(c, **{"coupling.method": "none"}), tmp_path / "plain").summary
    # both reach the fixed point; 28 m of sway is beyond the linear law, and the runs say so
    assert plain["status"] == aitken["status"] == "converged_invalid"
    assert aitken["iterations"] <= 6
    assert aitken["iterations"] <= plain["iterations"] / 2
    assert aitken["max_displacement"] == pytest.approx(plain["max_displacement"], rel=1e-3)


def _run(tmp_path, name, **changes):
    c = case_mod.load(cases_dir() / f"{name}.toml")
    c = case_mod.with_overrides(c, **{"output.pictures": False, **changes})
    return pipeline.run(c, tmp_path / "run")


def test_column_under_its_own_weight_matches_the_analytic_formula(tmp_path):
    # analytic (docs/validation.md, section 2): u_y(Y) = -(1+nu)(1-2nu)/((1-nu)E) rho g Y^2/2 with rollers on the sides
    result = _run(tmp_path, "validation/column_own_weight")
    s = result.summary
    nu, E, rho, g, Y = 0.3, 1e7, 1000.0, 9.81, 10.0
    exact = -(1 + nu) * (1 - 2 * nu) / ((1 - nu) * E) * rho * g * Y**2 / 2
    top = s["probes"]["top"]["value"][1]
    assert top == pytest.approx(exact, rel=0.01)
    middle = -(1 + nu) * (1 - 2 * nu) / ((1 - nu) * E) * rho * g * (Y * 5 - 5**2 / 2)
    assert s["probes"]["middle"]["value"][1] == pytest.approx(middle, rel=0.01)
    # structure only: no fluid solve was run, and the summary says why
    assert s["scene"]["steps"] == {"fluid": "skipped", "structure": "solved", "coupling": "skipped"}
    assert not list((tmp_path / "run" / "logs").glob("fluid_*.log"))
    assert any(x["step"] == "fluid" and "no fluid forcing" in x["reason"] for x in s["scene"]["skipped"])
    assert s["iterations"] == 1 and s["converged"]


def test_plane_poiseuille_flow_matches_the_analytic_profile(tmp_path):
    # analytic (docs/validation.md, section 4): u = 4 U y (H - y) / H^2, dp/dx = -8 mu U / H^2 (U = H = mu = 1)
    s = _run(tmp_path, "validation/poiseuille").summary
    for name, y in (("quarter", 0.25), ("centre", 0.5), ("three_quarters", 0.75)):
        ux, uy = s["probes"][name]["value"]
        assert ux == pytest.approx(4 * y * (1 - y), abs=0.01) and abs(uy) < 0.01
    dpdx = (s["probes"]["p_downstream"]["value"] - s["probes"]["p_upstream"]["value"]) / 3.0
    assert dpdx == pytest.approx(-8.0, rel=0.01)
    assert s["scene"]["steps"] == {"fluid": "solved", "structure": "skipped", "coupling": "skipped"}
    assert not (tmp_path / "run" / "scripts" / "structure.edp").exists()
    assert s["forces"] == {} and s["max_displacement"] is None


def test_a_rigid_building_is_one_fluid_solve_with_its_drag(tmp_path):
    result = _run(tmp_path, "tall_building", **{"structure.rigid": True, "geometry.fluid.mesh_size": 15.0,
                                                 "geometry.structure.mesh_size": 15.0})
    s = result.summary
    assert s["scene"]["steps"] == {"fluid": "solved", "structure": "skipped", "coupling": "skipped"}
    assert not list((tmp_path / "run" / "logs").glob("structure_*.log"))
    assert s["forces"]["structure"]["drag"] > 0  # the wind pushes downstream
    assert s["max_displacement"] == 0.0


def test_tall_building_scripts_hold_only_the_effects_it_calls_for(tmp_path):
    from fsi_cli import templates

    c = case_mod.load(cases_dir() / "tall_building.toml")
    scripts = templates.render(c)
    fluid, structure = scripts["fluid"], scripts["structure"]
    # gravity and inflow on; the fluid weight absorbed into the pressure: no body force in the fluid step
    assert "fFx" not in fluid and "pow((y / 180.0), 0.19)" in fluid
    assert "f_S - f_F" in structure and "+ int2d(Ts)(fx * wx + fy * wy)" in structure
    # no convection, no power law, no other indicator, no full transport: none of their terms
    for absent in ("newtonStep", "ugrad", "picardStep", "pow(ox", "qf9pT", "jD", "cof(F)"):
        assert absent not in fluid and absent not in structure, absent
    off = case_mod.with_overrides(c, **{"effects.gravity": False, "effects.fluid_weight": "off"})
    s_off = templates.render(off)["structure"]
    assert "fx * wx" not in s_off and "9.81" not in s_off


def test_schaefer_turek_2d1_with_the_cylinder_as_a_hole(tmp_path):
    # accepted bounds of Schaefer & Turek (1996), case 2D-1, Re = 20 (docs/validation.md, 5)
    s = _run(tmp_path, "validation/schaefer_turek_2d1").summary
    f = s["forces"]["cylinder"]
    c_d, c_l = 2 * f["drag"] / (1.0 * 0.2**2 * 0.1), 2 * f["lift"] / (1.0 * 0.2**2 * 0.1)
    dp = s["probes"]["front"]["value"] - s["probes"]["back"]["value"]
    assert 5.57 <= c_d <= 5.59
    assert 0.0104 <= c_l <= 0.0110
    assert 0.1172 <= dp <= 0.1176
    assert s["reynolds"]["value"] == pytest.approx(20.0, rel=1e-6)
    assert 1 <= s["newton_iterations"] <= 10
    assert "convection (Navier-Stokes)" in s["scene"]["effects"]


def test_schaefer_turek_drag_with_the_cylinder_as_a_penalized_region(tmp_path):
    # Schaefer & Turek (1996), 2D-1 (docs/validation.md, 5): the drag within 2% of the accepted value, from (1/eps) int chi v;
    # a coarser band than the case file's (0.0025 against 0.0015) keeps the test short
    s = _run(tmp_path, "validation/schaefer_turek_2d1_penalized",
             **{"geometry.fluid.refinement": {"margin": 0.03, "mesh_size": 0.0025}}).summary
    c_d = 2 * s["forces"]["structure"]["drag"] / (1.0 * 0.2**2 * 0.1)
    assert c_d == pytest.approx(5.57953523384, rel=0.02)
    assert s["scene"]["steps"] == {"fluid": "solved", "structure": "skipped", "coupling": "skipped"}
    m = s["mesh"]
    # the band holds the small triangles: denser than the rest of the box by far
    band_area = math.pi * 0.08**2
    assert m["fluid_triangles_in_band"] / band_area > 20 * m["fluid_triangles_outside_band"] / (2.2 * 0.41 - band_area)
    assert abs(s["chi_area_ratio"] - 1) < 0.02


def test_polygons_as_a_hole_and_as_a_structure(tmp_path):
    # a square cylinder in the Schaefer-Turek channel (a polygon hole), Re = 20
    square = [[0.15, 0.15], [0.25, 0.15], [0.25, 0.25], [0.15, 0.25]]
    s = _run(tmp_path / "hole", "validation/schaefer_turek_2d1", **{
        "geometry.holes": [{"name": "square", "shape": "polygon", "points": square, "mesh_size": 0.004}],
        "probes": {}}).summary
    c_d = 2 * s["forces"]["square"]["drag"] / (0.2**2 * 0.1)
    assert s["converged"] and 6.0 < c_d < 8.0  # a square, blockage 0.24: more drag than the circle's 5.58
    assert s["reynolds"]["length_is"] == "height of hole 'square'"
    # a tapered building (a polygon structure clamped on its base edge) sags less than the straight one
    tapered = {"shape": "polygon", "points": [[180, 0], [210, 0], [200, 180], [190, 180]], "mesh_size": 7.5,
               "clamped": ["edge0"]}
    t = _run(tmp_path / "tapered", "tall_building", **{"geometry.structure": tapered, "geometry.fluid.mesh_size": 15.0}).summary
    straight = _run(tmp_path / "straight", "tall_building", **{"geometry.fluid.mesh_size": 15.0}).summary
    assert t["converged"] and 0.5 * straight["max_displacement"] < t["max_displacement"] < straight["max_displacement"]


def test_a_hole_with_a_given_velocity_rotating_cylinder(tmp_path):
    spin = {"name": "cylinder", "center": [0.2, 0.2], "radius": 0.05, "mesh_size": 0.003, "condition": "velocity",
            "velocity": {"x": "-(y - 0.2)*4", "y": "(x - 0.2)*4"}}  # counter-clockwise, surface speed 0.2
    s = _run(tmp_path, "validation/schaefer_turek_2d1", **{"geometry.holes": [spin]}).summary
    c_l = 2 * s["forces"]["cylinder"]["lift"] / (0.2**2 * 0.1)
    assert s["converged"] and c_l < -1.0  # the Magnus effect: a lift hundreds of times the still cylinder's 0.0106
    scripts = (tmp_path / "run" / "scripts" / "fluid.edp").read_text()
    assert "  + on(5, vx = " in scripts and "// given velocity" in scripts  # hole 0 is label 5


def test_the_python_api_example_runs_and_prints_its_table(tmp_path):
    """examples/epsilon_in_python.py: the API as a notebook uses it (load_case with overrides,
    run, history as arrays, fields as meshio meshes)."""
    import os
    import subprocess
    import sys

    root = Path(__file__).resolve().parent.parent
    proc = subprocess.run([sys.executable, str(root / "examples" / "epsilon_in_python.py"), str(tmp_path / "out")],
                          capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(root)}, timeout=300)
    assert proc.returncode == 0, proc.stderr
    rows = [line.split() for line in proc.stdout.splitlines()[1:]]
    assert [r[0] for r in rows] == ["1e-03", "1e-04"] and all(r[1] == "True" for r in rows)
    # the coarse tall building: about 0.103 m, the same for both epsilons (||v|| is what moves with eps)
    assert all(0.09 < float(r[3]) < 0.115 for r in rows)
