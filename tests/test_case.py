from pathlib import Path
import copy

import pytest

from conftest import default_case_dict, set_key
from fsi_cli import case as case_mod
from fsi_cli.errors import CaseError


def validate_with(**changes):
    data = copy.deepcopy(default_case_dict())
    for key, value in changes.items():
        if value is KeyError:
            parts = key.split("__")
            node = data
            for p in parts[:-1]:
                node = node[p]
            del node[parts[-1]]
        else:
            set_key(data, key.replace("__", "."), value)
    return case_mod.validate(data, "case.toml")


def test_default_case_is_the_papers_tall_building():
    c = case_mod.load(Path(__file__).parent.parent / "cases" / "tall_building.toml")
    assert c.geometry.fluid.size == (750.0, 540.0)
    assert c.geometry.structure.divisions() == (4, 24)  # 192 triangles, 125 vertices
    assert c.geometry.structure.estimated_triangles() == 192
    assert c.geometry.fluid.segments() == (101, 73)
    lam, mu = c.structure.lame()
    assert lam == pytest.approx(9.2e7) and mu == pytest.approx(9.2e7)
    assert c.fluid.boundary["left"].x.evaluate(0.0, 180.0) == pytest.approx(100.0)
    assert c.warnings() == []


@pytest.mark.parametrize(
    "changes, key, reason",
    [
        ({"fluid__viscosity": -1.0}, "fluid.viscosity", "greater than 0"),
        ({"fluid__density": 0.0}, "fluid.density", "greater than 0"),
        ({"structure__young_modulus": "big"}, "structure.young_modulus", "valid number"),
        ({"structure__poisson_ratio": 0.5}, "structure.poisson_ratio", "less than 0.5"),
        ({"structure__poisson_ratio": -0.1}, "structure.poisson_ratio", "greater than or equal to 0"),
        ({"penalization__epsilon": 0.0}, "penalization.epsilon", "greater than 0"),
        ({"coupling__tolerance": -1e-3}, "coupling.tolerance", "greater than 0"),
        ({"coupling__max_iterations": 0}, "coupling.max_iterations", "greater than or equal to 1"),
        ({"fluid__viscosityy": 1.0}, "fluid.viscosityy", "did you mean 'viscosity'"),
        ({"structure__modell": "plane_strain"}, "structure.modell", "did you mean 'model'"),
        ({"effects__fluid_weight": "heavy"}, "effects.fluid_weight", "'off', 'body' or 'hydrostatic'"),
        ({"fluid__boundary__left__x": 'exec("ls")'}, "fluid.boundary.left.x", "unknown function 'exec'"),
        ({"fluid__boundary__left__x": "100*(z/180)"}, "fluid.boundary.left.x", "unknown name 'z'"),
        ({"fluid__boundary__left": {"type": "velocity", "x": "1"}}, "fluid.boundary.left", "missing: y"),
        ({"fluid__boundary__bottom": {"type": "no_slip", "x": "1"}}, "fluid.boundary.bottom", "takes no x or y"),
        ({"fluid__boundary__middle": {"type": "no_slip"}}, "fluid.boundary.middle", "not a side of the fluid box"),
        ({"fluid__boundary__top": KeyError}, "fluid.boundary", "missing: top"),
        ({"geometry__structure__origin": [740.0, 0.0]}, "geometry.structure", "not inside the fluid box"),
        ({"geometry__structure__size": [30.0, 0.0]}, "geometry.structure.size.1", "greater than 0"),
        ({"geometry__fluid__mesh_size": 600.0}, "geometry.fluid.mesh_size", "larger than the box"),
        ({"geometry__structure__clamped": ["front"]}, "geometry.structure.clamped", "front is not a side"),
        ({"geometry__structure__clamped": []}, "", "needs at least one clamped side"),
        ({"case__name": "../../etc"}, "case.name", "must start with a letter"),
        ({"coupling__initial_displacement__x": "0.0003*y^2;"}, "coupling.initial_displacement.x", "unexpected character ';'"),
        ({"gravity": [0.0, float("nan")]}, "gravity.1", "finite number"),
    ],
)
def test_errors_name_the_key_and_the_reason(changes, key, reason):
    with pytest.raises(CaseError) as info:
        validate_with(**changes)
    err = info.value
    assert err.key == key, str(err)
    assert reason in err.reason, str(err)
    assert str(err).startswith("case.toml: ") and "\n" not in str(err)


def test_toml_syntax_error_gives_line_and_column(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[fluid]\nviscosity = = 1\n")
    with pytest.raises(CaseError, match=r"TOML syntax error: .*line 2, column"):
        case_mod.load(path)


def test_missing_case_file():
    with pytest.raises(CaseError, match="case file not found"):
        case_mod.load("/nonexistent/case.toml")


def test_constants_feed_formulas():
    c = validate_with(constants={"U": 100.0, "H": 180.0}, fluid__boundary__left__x="U*(y/H)^0.19")
    assert c.fluid.boundary["left"].x.evaluate(0.0, 180.0) == pytest.approx(100.0)
    with pytest.raises(CaseError, match="constants"):
        validate_with(constants={"sin": 1.0})


def test_body_weight_with_outflow_warns():
    c = validate_with(effects__fluid_weight="body")
    assert any("gravity current" in w for w in c.warnings())


def test_overrides_are_validated_again():
    c = validate_with()
    assert case_mod.with_overrides(c, **{"penalization.epsilon": 1e-4}).penalization.epsilon == 1e-4
    with pytest.raises(CaseError, match="penalization.epsilon"):
        case_mod.with_overrides(c, **{"penalization.epsilon": -1.0})


def test_plane_stress_lame():
    c = validate_with(structure__model="plane_stress")
    lam, mu = c.structure.lame()
    e, nu = 2.3e8, 0.25
    assert lam == pytest.approx(e * nu / (1 - nu**2)) and mu == pytest.approx(e / (2 * (1 + nu)))


def test_size_limit_refuses_absurd_meshes_unless_forced():
    c = validate_with(geometry__fluid__mesh_size=0.65)  # about 2.2 million triangles, 18 GB
    with pytest.raises(CaseError, match="--force"):
        case_mod.check_size(c)
    case_mod.check_size(c, force=True)


def test_force_does_not_lift_what_no_machine_can_run():
    with pytest.raises(CaseError, match="more than this machine's") as info:
        case_mod.check_size(validate_with(geometry__fluid__mesh_size=0.1), force=True)  # 750 GB
    assert info.value.key == "geometry.fluid.mesh_size"


def test_a_structure_without_penalization_gets_the_epsilon_its_mesh_calls_for():
    data = default_case_dict()
    del data["penalization"]
    c = case_mod.validate(data)
    assert c.penalization.auto and c.penalization.epsilon == pytest.approx(
        1e-3 * c.geometry.structure.mesh_size**2 / c.fluid.viscosity, rel=1) and c.penalization.epsilon > 0
    assert c.model_dump(mode="json")["penalization"]["epsilon"] == "auto"


# ---------------------------------------------------------------- issue 19: what fsi cannot solve, refused
@pytest.mark.parametrize("changes, key, reason", [
    ({"structure__poisson_ratio": 0.4999999999999}, "structure.poisson_ratio",
     "too close to 0.5: lambda/mu = 5e+12, above 10000 (nu <= 0.49995 in plane strain)"),
    ({"structure__poisson_ratio": 0.49996}, "structure.poisson_ratio", "too close to 0.5"),
    ({"geometry__structure__origin": [0.0, 0.0]}, "geometry.structure",
     "comes within one fluid mesh size (7.43) of the left boundary, where fluid.boundary.left sets a velocity"),
    ({"geometry__structure__origin": [180.0, 360.0]}, "geometry.structure", "of the top boundary, where fluid.boundary.top"),
    ({"geometry__structure__origin": [5.0, 0.0]}, "geometry.structure", "within one fluid mesh size (7.43) of the left"),
    ({"geometry__structure__origin": [0.0, 0.0], "geometry__structure__size": [750.0, 540.0]}, "geometry.structure",
     "reaches from the left side of the fluid box to within one fluid mesh size (7.43) of the right side: it "
     "cuts the fluid in two (or fills the box)"),
    ({"geometry__structure__size": [30.0, 540.0]}, "geometry.structure", "reaches from the bottom side"),
], ids=["nu_1e-13_below_half", "nu_above_bound", "over_the_inflow", "over_the_top_inflow", "nearer_than_h", "fills_the_box",
        "spans_the_height"])
def test_structures_fsi_cannot_solve_are_refused(changes, key, reason):
    with pytest.raises(CaseError) as info:
        validate_with(**changes)
    assert info.value.key == key and reason in info.value.reason, str(info.value)


@pytest.mark.parametrize("changes", [
    {"structure__poisson_ratio": 0.49995},  # at the bound
    {"structure__poisson_ratio": 0.4999999, "structure__model": "plane_stress"},  # lambda* < 2 mu: no limit
    {"structure__poisson_ratio": 0.4999999, "structure__rigid": True},  # no structure solve
    {"geometry__structure__origin": [720.0, 0.0]},  # on the ground against the outflow side
    {"geometry__structure__origin": [8.0, 0.0]},  # more than one fluid mesh size from the inflow
    {"geometry__structure__origin": [0.0, 0.0], "fluid__boundary__left": {"type": "velocity", "x": "0", "y": "0"},
     "fluid__boundary__top": {"type": "velocity", "x": "0", "y": "0"}, "effects__inflow": True},
], ids=["nu_at_bound", "plane_stress", "rigid", "against_the_outflow", "beyond_h", "against_a_zero_velocity"])
def test_structures_near_those_limits_are_accepted(changes):
    validate_with(**changes)


def test_the_near_incompressible_hard_case_stays_within_the_bound():
    c = case_mod.load(Path(__file__).parent.parent / "cases" / "hard" / "near_incompressible.toml")
    assert c.structure.poisson_ratio == 0.499 and c.structure.element == "P2"


def test_a_byte_order_mark_is_dropped(tmp_path):
    text = (Path(__file__).parent.parent / "cases" / "tall_building.toml").read_text()
    (tmp_path / "bom.toml").write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert case_mod.load(tmp_path / "bom.toml").name == "tall_building"


def test_a_legal_10000_point_polygon_hole_is_accepted():
    import math

    n = 10_000  # the limit: the old test of all pairs took minutes on it
    points = [[500 + 100 * math.cos(2 * math.pi * k / n) * (1 + 0.3 * (k % 2)),
               300 + 100 * math.sin(2 * math.pi * k / n) * (1 + 0.3 * (k % 2))] for k in range(n)]
    c = validate_with(geometry__holes=[{"name": "star", "shape": "polygon", "mesh_size": 10.0, "points": points}])
    assert len(c.geometry.holes[0].points) == n


def test_the_sweep_finds_what_comparing_all_pairs_finds():
    import random

    from fsi_cli.segments import first_meeting, segments_meet

    random.seed(19)
    for _ in range(3000):
        n = random.randint(4, 9)
        pts = [(random.randint(0, 5), random.randint(0, 5)) for _ in range(n)]
        segs = [(pts[i], pts[(i + 1) % n]) for i in range(n)]
        ends = [(i, (i + 1) % n) for i in range(n)]
        # neighbours that double back are refused before the sweep, which may skip them
        if any(p == q for p, q in segs):
            continue
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n) if not set(ends[i]) & set(ends[j])]
        every = any(segments_meet(*segs[i], *segs[j], 1e-9) for i, j in pairs)
        if not _doubles_back(pts):
            assert (first_meeting(segs, ends, 1e-9) is not None) == every, pts


def _doubles_back(pts) -> bool:
    from fsi_cli.segments import dot, orient

    n = len(pts)
    return any(orient(pts[i - 1], pts[i], pts[(i + 1) % n]) == 0 and dot(pts[i - 1], pts[i], pts[(i + 1) % n]) > 0
               for i in range(n))


def test_a_polygon_holes_formula_samples_are_bounded(monkeypatch):
    import math

    from fsi_cli import formula
    from fsi_cli.case import checks

    n = 10_000
    points = [[500 + 100 * math.cos(2 * math.pi * k / n), 300 + 100 * math.sin(2 * math.pi * k / n)] for k in range(n)]
    hole = {"name": "p", "shape": "polygon", "mesh_size": 1e-6, "points": points,
            "condition": "velocity", "velocity": {"x": "y", "y": "-x"}}
    asked = []
    real = formula.Formula.first_bad_point

    def counting(self, where):
        where = list(where)
        asked.append(where)
        return real(self, where)

    monkeypatch.setattr(formula.Formula, "first_bad_point", counting)
    c = validate_with(geometry__holes=[hole])  # each edge as finely as the longest took hours
    on_hole = [w for w in asked if w and all(math.dist(q, (500, 300)) <= 100 + 1e-6 for q in w)]
    assert len(on_hole) == 2  # the velocity's x and y, each at the hole's samples
    assert all(len(w) <= checks.MAX_POLYGON_SAMPLES + 2 * n for w in on_hole)
    with pytest.raises(CaseError, match="boundary segments on one border"):
        case_mod.check_size(c)
    # the samples reach the hole's extremes: a formula that blows up only at its rightmost point is caught
    monkeypatch.undo()
    hole["velocity"] = {"x": "1 / (x - 600)", "y": "0"}
    with pytest.raises(CaseError, match=r"geometry\.holes\.0\.velocity\.x: .* at \(600, 300\)"):
        validate_with(geometry__holes=[hole])


def test_a_polygons_simplicity_costs_a_bounded_number_of_comparisons_per_edge(monkeypatch):
    # the old test compared every pair of edges (5e7 for 10 000 points, 190 s); the sweep
    # compares a few neighbours per event: counted, not timed
    import math

    from fsi_cli import segments
    from fsi_cli.case import shapes

    calls = []
    real = segments.segments_meet
    monkeypatch.setattr(segments, "segments_meet", lambda *a: calls.append(1) or real(*a))
    n = 10_000
    star = [(500 + 100 * math.cos(2 * math.pi * k / n) * (1 + 0.3 * (k % 2)),
             300 + 100 * math.sin(2 * math.pi * k / n) * (1 + 0.3 * (k % 2))) for k in range(n)]
    shapes.simple_polygon(star)
    assert 0 < len(calls) <= 20 * n
