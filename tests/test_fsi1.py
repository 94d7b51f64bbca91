"""Turek-Hron FSI1 and CFD1 on a conforming, moving fluid mesh (docs/accuracy.md), on a coarse
level that runs in seconds; penalization.epsilon = "auto" and the schema of the new keys."""

import math

import pytest

from conftest import case_with
from fsi_cli import case as case_mod
from fsi_cli import fields, pipeline, scene, templates, validity
from fsi_cli.errors import CaseError
from fsi_cli.physics import conforming
from fsi_cli.resources import cases_dir

# benchmarks/fsi1.py's "test" level: h = 0.004 at the cylinder and the flap, 0.04 in the channel
COARSE_H, COARSE_H0 = 0.004, 0.04


def coarse(name: str, **changes):
    c = case_mod.load(cases_dir() / "validation" / f"{name}.toml")
    hole = c.geometry.holes[0].model_dump(mode="json")
    hole["mesh_size"] = COARSE_H
    return case_mod.with_overrides(c, **{
        "geometry.holes": [hole], "geometry.structure.mesh_size": COARSE_H, "geometry.fluid.mesh_size": COARSE_H0,
        "output.pictures": False, "output.vtk_every_iteration": False, **changes})


def totals(s):
    f = s["forces"]
    return f["cylinder"]["drag"] + f["structure"]["drag"], f["cylinder"]["lift"] + f["structure"]["lift"]


def test_cfd1_rigid_flap_on_a_conforming_mesh(tmp_path):
    # CFD1: drag 14.2929, lift 1.11905. Measured at this level: drag +0.48 %, lift -1.1 %; the P0
    # indicator on a box mesh was 26-33 % off in lift (docs/validation.md, section 6)
    s = pipeline.run(coarse("cfd1"), tmp_path / "run").summary
    drag, lift = totals(s)
    assert s["converged"] and s["scene"]["steps"]["structure"] == "skipped"
    assert drag == pytest.approx(14.2929, rel=0.01)
    assert lift == pytest.approx(1.11905, rel=0.05)
    assert s["chi_area_ratio"] == pytest.approx(1.0, abs=1e-9)  # chi is the flap's triangles, exactly


def test_fsi1_elastic_flap_svk_on_a_moving_conforming_mesh(tmp_path):
    # FSI1: (ux, uy)(A) = (2.27e-5, 8.209e-4), drag 14.295, lift 0.7638. Measured at this level:
    # ux +0.9 %, uy -2.0 %, drag +0.5 %, lift -0.7 % in 5 iterations
    s = pipeline.run(coarse("fsi1"), tmp_path / "run").summary
    drag, lift = totals(s)
    ux, uy = s["probes"]["tip"]["value"]
    assert s["converged"] and s["iterations"] <= 8
    assert drag == pytest.approx(14.295, rel=0.01)
    assert lift == pytest.approx(0.7638, rel=0.05)
    assert uy == pytest.approx(8.209e-4, rel=0.10)
    assert ux == pytest.approx(2.27e-5, rel=0.10)
    work = tmp_path / "run" / "work"
    n = s["iterations"]
    fluid = fields.read_scalars(work / f"fluid_{n - 1}.scalars")
    # the load (37) tested with a translation is the penalization's volume force: the stress
    # terms vanish on it, and the deformed structure is the chi region of the moved mesh
    assert fluid["load_x"] + fluid["load_held_x"] == pytest.approx(fluid["force_x"], rel=1e-8)
    assert fluid["load_y"] + fluid["load_held_y"] == pytest.approx(fluid["force_y"], rel=1e-8)
    # warm start: Newton from the previous flow needs fewer steps than from Stokes
    assert fluid["newton_iterations"] < fields.read_scalars(work / "fluid_0.scalars")["newton_iterations"]
    structure = fields.read_scalars(work / f"structure_{n}.scalars")
    assert structure["svk_change"] < 1e-6 and 1 <= structure["svk_iterations"] <= 20  # the case file's tolerance
    # the tangent (assembled from fields of A_ijkl) is the residual's derivative: Newton converges
    # quadratically, where a tangent off by a relative d would shrink each small update by d only
    pairs = 0
    for k in range(1, n + 1):
        sk = fields.read_scalars(work / f"structure_{k}.scalars")
        updates = [sk[f"svk_update_{i}"] for i in range(1, int(sk["svk_iterations"]) + 1)]
        for before, after in zip(updates, updates[1:]):
            if 1e-6 < before < 1e-2:
                assert after < 100 * before**2, (k, updates)
                pairs += 1
    assert pairs >= 2


def test_svk_is_the_linear_law_for_small_loads(tmp_path):
    # the tall building's displacement is small against its size: St. Venant-Kirchhoff and linear
    # elasticity agree to the geometric nonlinearity's order, (u/L)
    base = {"geometry.fluid.mesh_size": 15.0, "geometry.structure.mesh_size": 10.0,
            "output.pictures": False, "output.vtk_every_iteration": False}
    c = case_mod.load(cases_dir() / "tall_building.toml")
    lin = pipeline.run(case_mod.with_overrides(c, **base), tmp_path / "lin").summary
    svk = pipeline.run(case_mod.with_overrides(c, **base, **{"structure.law": "saint_venant_kirchhoff"}),
                       tmp_path / "svk").summary
    assert svk["converged"] and lin["status"] in ("converged", "converged_invalid")
    assert svk["max_displacement"] == pytest.approx(lin["max_displacement"], rel=0.02)
    # the linear run's small-strain check measured what St. Venant-Kirchhoff changes (its figure is
    # one Newton step from the linear answer, the largest relative change of a component)
    check = next(c for c in lin["validity"] if c["name"] == "small_strain")
    assert 0 < check["figure"] < 0.05
    assert svk["max_displacement"] != lin["max_displacement"]


def test_the_flap_is_cut_at_the_cylinder():
    c = case_mod.load(cases_dir() / "validation" / "fsi1.toml")
    pieces, closing, wetted = conforming.outline(c.geometry.structure, c.geometry.holes)
    x_root = 0.2 + math.sqrt(0.05**2 - 0.01**2)
    assert [p["label"] for p in pieces] == [1, 2, 3]  # bottom, right, top; the left side is inside the hole
    assert pieces[0]["a"] == pytest.approx((x_root, 0.19)) and pieces[2]["b"] == pytest.approx((x_root, 0.21))
    th = math.asin(0.01 / 0.05)
    assert (closing[0]["t0"], closing[0]["t1"]) == pytest.approx((-th, th))
    assert wetted[0]["t1"] - wetted[0]["t0"] == pytest.approx(2 * math.pi - 2 * th)
    px, py = conforming.inner_point(c.geometry.structure, c.geometry.holes)
    assert x_root < px < 0.6 and 0.19 < py < 0.21
    scripts = templates.render(c)
    # the root arc is clamped as the left side it replaces; the flap's sides never get a Dirichlet condition
    assert "int[int] relabel = [1001, 1, 1002, 2, 1003, 3, 5, 4];" in scripts["mesh"]
    assert "on(4, sx = 0, sy = 0)" in scripts["structure"]
    assert not any(f"on({label}" in scripts["fluid"] for label in (1001, 1002, 1003))


def test_epsilon_auto_is_resolved_from_the_mesh_size_at_the_structure():
    c = case_with(penalization__epsilon="auto")
    h = c.mesh_size_at_structure()
    assert c.penalization.auto and c.penalization.epsilon == pytest.approx(1e-3 * h**2 / c.fluid.viscosity)
    # written back as "auto", so that a changed mesh resolves it again
    assert c.model_dump(mode="json")["penalization"]["epsilon"] == "auto"
    finer = case_mod.with_overrides(c, **{"geometry.fluid.mesh_size": h / 2})
    assert finer.penalization.epsilon == pytest.approx(c.penalization.epsilon / 4)
    assert f"real epsilon = {templates.number(c.penalization.epsilon)};" in templates.render(c)["fluid"]
    fsi1 = case_mod.load(cases_dir() / "validation" / "fsi1.toml")
    assert fsi1.penalization.epsilon == pytest.approx(1e-3 * 0.0018**2 / 1.0)  # the flap's mesh size


def test_a_large_epsilon_is_refused_by_its_validity_check_and_auto_is_not():
    def verdict(case):
        checks = validity.evaluate(validity.Outcome(case, scene.plan(case), {}))
        return next(c.verdict for c in checks if c.name == "penalization")

    c = case_with(penalization__epsilon="auto")
    assert verdict(c) == "pass"
    h_mu = c.mesh_size_at_structure() ** 2 / c.fluid.viscosity
    assert verdict(case_mod.with_overrides(c, **{"penalization.epsilon": 0.2 * h_mu})) == "fail"
    assert verdict(case_mod.with_overrides(c, **{"penalization.epsilon": 0.05 * h_mu})) == "warn"
    assert verdict(case_mod.with_overrides(c, **{"penalization.epsilon": 0.005 * h_mu})) == "pass"


@pytest.mark.parametrize("key, value, message", [
    ("penalization.epsilon", "automatic", "penalization.epsilon"),
    ("penalization.epsilon", -1.0, "penalization.epsilon"),
    ("structure.law", "neo_hookean", "structure.law"),
    ("structure.newton_max_iterations", 0, "structure.newton_max_iterations"),
    ("fluid.warm_start", "yes", "fluid.warm_start"),
    ("effects.indicator", "conformal", "effects.indicator"),
])
def test_new_keys_are_checked(key, value, message):
    with pytest.raises(CaseError, match=message.replace(".", r"\.")):
        case_with(**{key.replace(".", "__"): value})


def test_conforming_needs_a_shape_and_small_transport():
    with pytest.raises(CaseError, match="effects.transport"):
        case_with(effects__indicator="conforming", effects__transport="full")


def test_svk_and_warm_start_reach_the_scripts_only_when_asked():
    plain = templates.render(case_with())
    # the linear law solves A u = b; St. Venant-Kirchhoff's forms serve only its small-strain check
    assert "svk_change" not in plain["structure"] and "for (int it = 0;" not in plain["structure"]
    assert "svk_step_x" in plain["structure"]
    rigid = templates.render(case_with(structure__rigid=True))
    assert "PgradW" not in rigid["structure"]
    assert "flow_\" + (k - 1) + \".bin\");\n    f.read(vx[]);" not in plain["fluid"]
    svk = templates.render(case_with(structure__law="saint_venant_kirchhoff", structure__newton_tolerance=1e-9))
    assert "if (svkChange < 1e-09) break;" in svk["structure"] and "matrix A =" not in svk["structure"]
    warm = templates.render(case_with(effects__convection=True, fluid__warm_start=True))
    assert "if (k > 0) {\n    ifstream f(\"flow_\" + (k - 1) + \".bin\");" in warm["fluid"]


def test_conforming_building_standing_on_the_box_bottom(tmp_path):
    # the paper's tall building: its clamped side is a piece of the box's bottom, split at its
    # corners; p0 gives 0.1023 m on the paper's mesh (docs/validation.md)
    c = case_mod.with_overrides(case_mod.load(cases_dir() / "tall_building.toml"), **{
        "effects.indicator": "conforming", "structure.law": "saint_venant_kirchhoff", "output.pictures": False,
        "output.vtk_every_iteration": False})
    assert "fbottom2(4)" in templates.render(c)["mesh"]  # 30 m under the building at its mesh size 7.5 m
    s = pipeline.run(c, tmp_path / "run").summary
    assert s["converged"] and s["chi_area_ratio"] == pytest.approx(1.0, abs=1e-9)
    assert s["max_displacement"] == pytest.approx(0.1023, rel=0.05)
