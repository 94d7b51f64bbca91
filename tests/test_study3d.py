"""`fsi study` of a 3D scene: every mesh length divided by the study's ratio, each level meshed
anew by gmsh, its h measured from its mesh (gmsh does not hit a ratio exactly), and the force
coefficients c_D and c_L estimated like the 2D study's quantities."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import tomli_w
from click.testing import CliRunner

from fsi_cli import case as case_mod
from fsi_cli import error_estimates, study
from fsi_cli.case import coefficients3d
from fsi_cli.cli import main
from fsi_cli.errors import CaseError
from test_3d import ST3D, box_with_hole, st3d

ROOT = Path(__file__).resolve().parent.parent


# ---------------------------------------------------------------------- unequal ratios
def test_unequal_ratios_recover_the_limit_and_the_order():
    hs = [0.1, 0.071, 0.052]  # ratios 1.41 and 1.37: what three gmsh meshes give for a ratio of 1.4
    values = [6.0 + 3.0 * h**1.7 for h in hs]
    limit, order = error_estimates.richardson_unequal(values, hs)
    assert limit == pytest.approx(6.0, rel=1e-10) and order == pytest.approx(1.7, rel=1e-8)
    est = error_estimates.estimate(values, hs, 2.0, measured=True)
    assert all(e.asymptotic and e.method == "richardson" for e in est)
    assert all(e.error >= abs(v - 6.0) for e, v in zip(est, values))  # each bar holds the true error
    assert est[-1].extrapolated == pytest.approx(6.0, rel=1e-10)
    # a scale factor assumed instead of the measured h is no constant ratio: nothing is extrapolated
    assert error_estimates.estimate(values, hs, 2.0)[-1].method == "last_changes"


def test_equal_ratios_give_what_the_constant_ratio_gives():
    hs = [0.4, 0.2, 0.1]
    values = [1.0 + 0.5 * h**2 for h in hs]
    assert error_estimates.richardson_unequal(values, hs) == pytest.approx(error_estimates.richardson(values, 2.0))
    assert error_estimates.estimate(values, hs, 2.0, measured=True) == error_estimates.estimate(values, hs, 2.0)


def test_unequal_ratios_refuse_what_does_not_converge():
    hs = [0.1, 0.07, 0.05]
    assert error_estimates.richardson_unequal([1.0, 1.1, 1.0], hs) is None  # oscillating
    assert error_estimates.richardson_unequal([1.0, 1.0, 1.1], hs) is None  # no change, then one
    assert error_estimates.richardson_unequal([1.0, 1.1, 1.3], hs) is None  # the changes grow
    est = error_estimates.estimate([1.0, 1.1, 1.0], hs, 2.0, measured=True)
    assert est[-1].method == "last_changes" and est[-1].error == pytest.approx(0.3)


# ---------------------------------------------------------------------- coefficients
def test_the_3d1z_coefficients_are_the_benchmarks():
    case = case_mod.load(ST3D)
    # U = 4 Um / 9 = 0.2 and A = D H = 0.1 x 0.41: c = 2 F / (rho U^2 D H)
    assert coefficients3d.inflow_speed(case) == pytest.approx(0.2, rel=1e-12)
    assert coefficients3d.frontal_area(case.geometry.holes[0]) == pytest.approx(0.041)
    c = coefficients3d.coefficients(case, {"cylinder": {"drag": 5.0e-3, "lift": 8.2e-6, "side": -4.1e-6}})
    assert c["cylinder"]["drag"] == pytest.approx(2 * 5.0e-3 / (0.04 * 0.041))
    assert c["cylinder"]["lift"] == pytest.approx(0.01) and c["cylinder"]["side"] == pytest.approx(-0.005)
    q = study.quantities({"forces": {"cylinder": {"drag": 5.0e-3, "lift": 8.2e-6}}}, case)
    assert q["drag_coefficient"] == pytest.approx(6.0976, rel=1e-4) and q["lift_coefficient"] == pytest.approx(0.01)
    assert "drag_coefficient" not in study.quantities({"forces": {"cylinder": {"drag": 1.0, "lift": 0.0}}})


def test_the_frontal_area_of_each_shape():
    sphere, box = (case_mod.validate(box_with_hole(s)).geometry.holes[0] for s in ("sphere", "box"))
    assert coefficients3d.frontal_area(sphere) == pytest.approx(math.pi * 0.08**2)
    assert coefficients3d.frontal_area(box) == pytest.approx(0.16 * 0.16)
    data = st3d()
    data["geometry"]["holes"][0].update(axis=[0.6, 0.0, 0.8], length=0.2, center=[0.5, 0.2, 0.205])
    tilted = case_mod.validate(data).geometry.holes[0]
    # a rectangle 2 r L sin(theta) and the end discs' shadows pi r^2 |cos(theta)|
    assert coefficients3d.frontal_area(tilted) == pytest.approx(2 * 0.05 * 0.2 * 0.8 + math.pi * 0.05**2 * 0.6)


# ---------------------------------------------------------------------- levels
def test_a_3d_level_divides_the_box_and_every_hole_by_the_ratio():
    data = box_with_hole("sphere")
    data["geometry"]["holes"].append({"name": "brick", "shape": "box", "origin": [0.7, 0.12, 0.12],
                                      "size": [0.16, 0.16, 0.16], "mesh_size": 0.05})
    case = case_mod.validate(data)
    knob = study.mesh_knob(3, coarse=True, ratio=1.5, three_d=True)
    assert not knob.nested and knob.measured and knob.values == pytest.approx([2.25, 1.5, 1.0])
    fine = study.level_case(case, knob, knob.values[1])
    assert fine.geometry.fluid.mesh_size == pytest.approx(0.15)
    assert [h.mesh_size for h in fine.geometry.holes] == pytest.approx([0.06, 0.075])
    assert [h.name for h in fine.geometry.holes] == ["ball", "brick"] and fine.geometry.holes[0].radius == 0.08
    # h from the mesh: the fluid's volume over the tetrahedra, cubed-rooted
    volume = 0.4 * 0.4 - 4 / 3 * math.pi * 0.08**3 - 0.16**3
    assert study.mesh_length(case, 1000) == pytest.approx((volume / 1000) ** (1 / 3))


def test_a_ratio_that_is_not_one_is_refused():
    for ratio in (1.0, 0.5, 4.5, math.nan):
        with pytest.raises(CaseError) as info:
            study.mesh_knob(3, ratio=ratio, three_d=True)
        assert info.value.key == "--ratio"
    with pytest.raises(CaseError, match="--remesh"):
        study.mesh_knob(3, ratio=1.5)  # 2D's nested levels split in four: a ratio of 2
    assert study.mesh_knob(3, ratio=1.5, nested=False).values == pytest.approx([1, 1 / 1.5, 1 / 2.25])
    assert study.mesh_knob(3).values == [1.0, 0.5, 0.25] and study.mesh_knob(3).nested


def _fsi(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fsi_cli", *args], capture_output=True, text=True, cwd=ROOT)


@pytest.mark.parametrize("args, named", [
    (["--refine", "2", "--ratio", "5"], "--ratio"),
    (["--vary", "penalization.epsilon=1e-3,1e-4"], "penalization"),
    (["--vary", "fluid.viscosity=1e-3,-1"], "fluid.viscosity"),
    (["--refine", "7", "--ratio", "2"], "geometry.fluid.mesh_size"),  # the finest level outgrows the machine
])
def test_a_3d_study_refusal_is_one_line_and_writes_nothing(tmp_path, args, named):
    out = _fsi("study", str(ST3D), *args, "--out", str(tmp_path / "s"))
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0], out.stderr
    assert not (tmp_path / "s").exists()


# ---------------------------------------------------------------------- through FreeFem++
@pytest.mark.freefem
def test_a_3d_study_runs_three_gmsh_levels_with_measured_h(tmp_path):
    data = box_with_hole("sphere")
    data["geometry"]["fluid"]["mesh_size"] = 0.14
    data["geometry"]["holes"][0]["mesh_size"] = 0.04
    data["output"] = {"pictures": False}
    path = tmp_path / "ball.toml"
    path.write_text(tomli_w.dumps(data))
    out = tmp_path / "study"
    res = CliRunner().invoke(main, ["study", str(path), "--refine", "2", "--ratio", "1.4", "--coarse", "--out", str(out),
                                    "--quiet"])
    assert res.exit_code == 0, res.output
    rows = json.loads((out / "study.json").read_text())["rows"]
    assert [r["level"] for r in rows] == [0, 1, 2] and all(r["status"] == "converged" for r in rows)
    tets = [r["tetrahedra"] for r in rows]
    assert tets[0] < tets[1] < tets[2] < 20000
    hs = [r["h"] for r in rows]
    assert hs[0] > hs[1] > hs[2]
    # the h the estimate used is each mesh's own: its ratios are not the asked 1.4 to the digit
    assert not all(math.isclose(a / b, 1.4, rel_tol=1e-6) for a, b in zip(hs, hs[1:]))
    for r in rows:
        assert r["drag_coefficient"] > 0 and isinstance(r["lift_coefficient"], float)
        assert r["drag_coefficient_estimated_error"] is not None and r["drag_coefficient_estimate_method"]
        assert r["drag_estimated_error"] is not None and r["dofs"] > 3 * r["tetrahedra"] / 6
        assert r["drag_coefficient"] == pytest.approx(
            2 * r["drag"] / ((4 / 9) ** 2 * math.pi * 0.08**2), rel=1e-9)  # U = 4/9: the profile's mean
    header = (out / "study.csv").read_text().splitlines()[0].split(",")
    assert {"tetrahedra", "h", "drag_coefficient", "drag_coefficient_estimated_error", "lift_coefficient"} <= set(header)
    assert "drag_coefficient" in res.stdout and "tetrahedra" in res.stdout and "measured ratios" in res.stdout
    folders = sorted(p.name for p in (out / "mesh").iterdir())
    assert folders == ["level0_1.96", "level1_1.4", "level2_1"]


def test_a_3d_level_refines_the_structure_with_the_box_and_refuses_a_structure_from_a_file(tmp_path):
    """The structure's mesh size is also the fluid's in its box: a level that kept it would refine
    everything but where the answer is made. A mesh from a file has no size to divide."""
    from test_3d_meshfile import building_file, with_mesh
    from test_3d_structure import channel_with_building

    knob = study.mesh_knob(2, coarse=True, ratio=2.0, three_d=True)
    case = case_mod.validate(channel_with_building())
    coarse = study.level_case(case, knob, knob.values[0])
    assert coarse.geometry.fluid.mesh_size == pytest.approx(0.2)
    assert coarse.geometry.structure.mesh_size == pytest.approx(0.1)
    assert coarse.epsilon() == pytest.approx(4 * case.epsilon())   # "auto" follows the level's h
    from_file = case_mod.validate(with_mesh(channel_with_building(), building_file(tmp_path)))
    with pytest.raises(CaseError) as info:
        study.level_case(from_file, knob, knob.values[0])
    assert "geometry.structure.mesh_file" in str(info.value)
