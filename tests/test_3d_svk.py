"""St. Venant-Kirchhoff in 3D and the validity checks of a 3D run: a cantilever beam bent far
beyond small displacements, against fsi's 2D answer for the same beam (with nu = 0 the 3D
solution does not depend on z and is the plane one, so the two codes must agree), the linear law
on it judged not valid, and the checks' 3D measures on single tetrahedra."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsi_cli import case as case_mod
from fsi_cli import validity

WALL = {"type": "no_slip"}
# a 1 x 0.1 x 0.1 steel-density beam, soft enough that its own weight bends its tip by a third
# of its length: 0.30 m by Euler-Bernoulli (1.5 rho g L^4 / (E t^2))
E, RHO = 4.9e6, 1000.0


def beam(dimension: int, mesh_size: float, **structure) -> dict:
    three = dimension == 3
    faces = ("left", "right", "bottom", "top") + (("front", "back") if three else ())
    return {
        "case": {"name": f"beam{dimension}d"},
        "gravity": [0.0, -9.81, 0.0] if three else [0.0, -9.81],
        "effects": {"gravity": True},
        "geometry": {"fluid": {"origin": [0.0, -0.6] + ([-0.1] if three else []),
                               "size": [1.3, 0.8] + ([0.3] if three else []), "mesh_size": 0.1},
                     "structure": {"origin": [0.0, -0.05] + ([0.0] if three else []),
                                   "size": [1.0, 0.1] + ([0.1] if three else []), "mesh_size": mesh_size,
                                   "clamped": ["left"]}},
        "fluid": {"viscosity": 1.0, "density": 1.0, "boundary": {f: WALL for f in faces}},
        "structure": {"young_modulus": E, "poisson_ratio": 0.0, "density": RHO,
                      **({} if three else {"model": "plane_strain"}), **structure},
        **({} if three else {"probes": {"tip": {"point": [1.0, 0.0], "field": "displacement"}}}),
        "output": {"pictures": False},
    }


def tip_3d(folder) -> np.ndarray:
    import meshio

    vtu = meshio.read(folder / "vtk" / "structure_final.vtu")
    return vtu.point_data["displacement"][np.isclose(vtu.points[:, 0], 1.0)].mean(axis=0)


@pytest.mark.freefem
def test_a_3d_beam_bent_far_follows_st_venant_kirchhoff_by_default_as_2d_does(tmp_path, monkeypatch):
    from fsi_cli import pipeline
    from fsi_cli.runner import newton

    monkeypatch.setattr(newton, "QUIET_SECONDS", 0.0)  # every Newton line as progress, however quick
    case3 = case_mod.validate(beam(3, 0.05))
    # no law given: the large-displacement law, as in 2D, and said so
    assert case3.structure.law == "saint_venant_kirchhoff"
    events = []
    s3 = pipeline.run(case3, tmp_path / "3d", progress=events.append).summary
    assert s3["status"] == "converged" and s3["valid"]
    lines = [e for e in events if e["event"] == "newton"]
    assert lines and all(e["step"] == "structure" and e["iteration"] == 1 for e in lines)
    # every step from the first to the converged one (its update below the tolerance)
    assert [e["newton"] for e in lines] == list(range(1, len(lines) + 1))
    assert lines[-1]["update"] < case3.structure.newton_tolerance < lines[0]["update"]
    assert {c["key"]: c["value"] for c in s3["choices"]}["structure.law"] == "saint_venant_kirchhoff"
    s2 = pipeline.run(case_mod.validate(beam(2, 0.025)), tmp_path / "2d").summary
    assert s2["status"] == "converged"
    ux2, uy2 = s2["probes"]["tip"]["value"]
    ux3, uy3, uz3 = tip_3d(tmp_path / "3d")
    # far from linear: the tip shortens by a sixth of its deflection, and deflects 6 % less than
    # the linear law says
    assert ux2 < -0.1 * abs(uy2) and abs(uy2) < 0.97 * 1.5 * RHO * 9.81 / (E * 0.1**2)
    assert uy3 == pytest.approx(uy2, rel=5e-3) and ux3 == pytest.approx(ux2, rel=1e-2)
    assert abs(uz3) < 1e-4 * abs(uy3)


@pytest.mark.freefem
def test_the_linear_law_on_a_beam_bent_far_is_not_valid_in_3d(tmp_path):
    from fsi_cli import pipeline

    s = pipeline.run(case_mod.validate(beam(3, 0.05, law="linear")), tmp_path / "lin").summary
    assert s["status"] == "converged_invalid" and s["valid"] is False
    failed = {c["name"]: c for c in s["validity"] if c["verdict"] == "fail"}
    assert list(failed) == ["small_strain"] and failed["small_strain"]["figure"] > 0.05
    assert any("small_strain FAIL" in w for w in s["warnings"])


# ---------------------------------------------------------------------- the measures (pure)
TET = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0]])


def test_the_gradient_of_a_linear_displacement_on_a_tetrahedron_is_exact():
    grad = np.array([[0.1, -0.2, 0.3], [0.05, 0.0, -0.4], [0.7, 0.2, 0.1]])
    disp = TET @ grad.T + np.array([1.0, 2.0, 3.0])
    g, volume = validity.gradients(TET, np.array([[0, 1, 2, 3]]), disp)
    assert g[0] == pytest.approx(grad) and volume[0] == pytest.approx(1.0)


def test_a_rigid_rotation_in_3d_has_its_angle_and_no_strain():
    angle = 0.3
    c, s = math.cos(angle), math.sin(angle)
    rot = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])   # about x
    disp = TET @ rot.T - TET
    nonlinearity, rotation, strain = validity.strain_measures(TET, np.array([[0, 1, 2, 3]]), disp)
    assert rotation == pytest.approx(angle)
    # a rotation's Green-Lagrange strain is zero: its quadratic part cancels the linear one
    assert nonlinearity == pytest.approx(1.0)


def test_the_linear_law_error_judges_each_of_three_components():
    disp = np.array([[0.0, 0.0, 0.0], [0.01, -0.3, 1e-9]])
    # a step of 1e-3 on uz is not judged: uz is below the component floor of the largest
    assert validity.linear_law_error((0.002, 0.003, 1e-3), disp) == (pytest.approx(0.2), "x")


# ---------------------------------------------------------------------- Newton that stops short
@pytest.mark.freefem
def test_a_3d_structure_newton_that_stops_short_ends_the_run_with_its_diagnosis(tmp_path):
    from fsi_cli import pipeline

    s = pipeline.run(case_mod.validate(beam(3, 0.05, newton_max_iterations=2)), tmp_path / "short").summary
    assert s["status"] == "structure_newton_not_converged" and not s["converged"]
    assert "stopped after 2 iterations" in s["diagnosis"] and "structure.newton_max_iterations" in s["diagnosis"]


@pytest.mark.freefem
def test_a_3d_navier_stokes_newton_that_stops_short_ends_the_coupled_run(tmp_path):
    from fsi_cli import pipeline
    from test_3d_structure import channel_with_building

    data = channel_with_building()
    data["effects"]["convection"] = True
    data["fluid"]["newton_max_iterations"] = 1
    s = pipeline.run(case_mod.validate(data), tmp_path / "short").summary
    assert s["status"] == "newton_not_converged" and s["stopped_at_iteration"] == 1
    assert "Navier-Stokes step stopped after 1 iterations" in s["diagnosis"]


def test_a_newton_whose_updates_fall_while_its_residual_rises_asks_for_more_steps():
    from fsi_cli import protocol as p
    from fsi_cli.runner import newton

    case = case_mod.validate(beam(3, 0.05, newton_max_iterations=3))
    steps = {p.SVK_CHANGE: 1e-3, **{f"{p.SVK_RESIDUAL}{i}": r for i, r in ((1, 1.0), (2, 600.0), (3, 50.0))},
             **{f"{p.SVK_UPDATE}{i}": u for i, u in ((1, 1.0), (2, 0.15), (3, 1e-3))}}
    assert "larger structure.newton_max_iterations (3 now)" in newton.structure_diagnosis(case, steps)
    # and a Newton that gets nowhere is told the load is too large
    flat = {**steps, f"{p.SVK_UPDATE}2": 1.0, f"{p.SVK_UPDATE}3": 1.0, f"{p.SVK_RESIDUAL}3": 900.0}
    assert "the load is too large" in newton.structure_diagnosis(case, flat)


# ---------------------------------------------------------------------- the deformed structure
@pytest.mark.freefem
def test_a_3d_structure_pushed_out_of_the_box_stops_the_run(tmp_path):
    from fsi_cli import pipeline

    # five times softer: the linear law's tip goes 1.5 m down, through the box's floor 0.55 m below
    s = pipeline.run(case_mod.validate(beam(3, 0.05, law="linear", young_modulus=E / 5)), tmp_path / "out").summary
    assert s["status"] == "left_domain" and "outside the fluid box D" in s["diagnosis"]


def test_a_tetrahedron_turned_inside_out_is_counted():
    from fsi_cli import geometry_checks

    cells = np.array([[0, 1, 2, 3]])
    assert geometry_checks.inverted_tetrahedra(TET, cells, np.zeros_like(TET)) == 0
    through = np.zeros_like(TET)
    through[3, 2] = -6.0  # the apex pushed through the opposite face
    assert geometry_checks.inverted_tetrahedra(TET, cells, through) == 1
    assert geometry_checks.outside_bounds(TET + through, ((0, 1), (0, 2), (0, 3))) == 1
    assert geometry_checks.outside_bounds(np.array([[np.nan, 0.0, 0.0]]), ((0, 1), (0, 2), (0, 3))) == 1


# ---------------------------------------------------------------------- the fluid's weight
def immersed(fluid_density: float, **changes) -> dict:
    """The beam, stiffer (small displacements, linear law), in a fluid at rest that weighs."""
    data = beam(3, 0.05, law="linear", young_modulus=1e10)
    data["effects"]["fluid_weight"] = "hydrostatic"
    data["fluid"]["density"] = fluid_density
    data["fluid"].update(changes)
    return data


@pytest.mark.freefem
def test_a_beam_in_a_fluid_at_rest_that_weighs_half_as_much_bends_half_as_far(tmp_path):
    """Buoyancy: the hydrostatic pressure on the beam's faces lifts it by rho_F g per unit volume,
    so in a fluid of half its density its net load, and its deflection, are halved: to beam theory's
    accuracy, since a pressure on the faces is not quite a load in the volume (the tip face's
    pressure, varying over its height, bends it too, by (t / L)^2 / 6 = 0.2 % of the weight's moment)."""
    from fsi_cli import pipeline

    dry = pipeline.run(case_mod.validate(beam(3, 0.05, law="linear", young_modulus=1e10)), tmp_path / "dry").summary
    wet = pipeline.run(case_mod.validate(immersed(RHO / 2)), tmp_path / "wet").summary
    assert dry["status"] == wet["status"] == "converged"
    assert "fluid weight (hydrostatic)" in wet["scene"]["effects"]
    assert tip_3d(tmp_path / "wet")[1] == pytest.approx(0.5 * tip_3d(tmp_path / "dry")[1], rel=5e-3)
    # the level where p_h = 0 moves a uniform pressure onto the free faces: it squeezes the beam
    # along its axis, and bends it no more
    high = pipeline.run(case_mod.validate(immersed(RHO / 2, hydrostatic_reference_y=0.2)), tmp_path / "high").summary
    assert high["status"] == "converged"
    assert tip_3d(tmp_path / "high")[1] == pytest.approx(tip_3d(tmp_path / "wet")[1], rel=1e-5)


@pytest.mark.parametrize("changes, key, reason", [
    ({"effects": {"fluid_weight": "body"}}, "effects.fluid_weight", "'hydrostatic' takes it into a known pressure"),
    ({"effects": {"fluid_weight": "hydrostatic", "gravity": False}}, "effects.fluid_weight", "needs effects.gravity"),
    ({"effects": {"fluid_weight": "heavy"}}, "effects.fluid_weight", "'off' or 'hydrostatic'"),
])
def test_the_fluid_s_weight_in_3d_is_hydrostatic_and_needs_gravity(changes, key, reason):
    data = immersed(RHO / 2)
    data["effects"].update(changes["effects"])
    with pytest.raises(Exception) as info:
        case_mod.validate(data, source="case.toml")
    assert key in str(info.value) and reason in str(info.value) and "\n" not in str(info.value)
