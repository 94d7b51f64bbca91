"""A structure in a 3D scene (issue #24, second slice): the case and its hostile inputs, the
structure's tetrahedra from gmsh, the structure step alone against beam theory, and Algorithm 1
in 3D (a coupled run that converges, and its resume) through FreeFem++ on coarse meshes."""

from __future__ import annotations

import copy

import pytest

from fsi_cli import case as case_mod
from fsi_cli.errors import CaseError

WALL = {"type": "no_slip"}


def channel_with_building() -> dict:
    """A channel 1 x 0.5 x 0.4 (x the wind, y up, z across), a soft box 0.1 x 0.2 x 0.1 standing on
    its floor, a linear shear inflow: a few thousand tetrahedra."""
    wind = {"type": "velocity", "x": "y/0.5", "y": 0, "z": 0}
    return {
        "case": {"name": "building3d"},
        "effects": {"inflow": True, "gravity": True},
        "geometry": {"fluid": {"origin": [0.0, 0.0, 0.0], "size": [1.0, 0.5, 0.4], "mesh_size": 0.1},
                     "structure": {"origin": [0.3, 0.0, 0.15], "size": [0.1, 0.2, 0.1], "mesh_size": 0.05,
                                   "clamped": ["bottom"]}},
        "fluid": {"viscosity": 1.0, "density": 1.0, "element": "P1b",
                  "boundary": {"left": wind, "top": wind, "right": {"type": "outflow"}, "bottom": WALL,
                               "front": WALL, "back": WALL}},
        "structure": {"young_modulus": 2e4, "poisson_ratio": 0.3, "density": 1.0, "element": "P1"},
        "coupling": {"tolerance": 1e-6, "max_iterations": 20, "method": "aitken"},
        "output": {"pictures": False},
    }


def _set(data: dict, dotted: str, value) -> dict:
    data = copy.deepcopy(data)
    node = data
    *parts, last = dotted.split(".")
    for part in parts:
        node = node[int(part)] if isinstance(node, list) else node.setdefault(part, {})
    node[last] = value
    return data


def _error(data: dict) -> CaseError:
    with pytest.raises(CaseError) as info:
        case_mod.validate(data, source="case.toml")
    return info.value


# ---------------------------------------------------------------------- the case
def test_a_3d_case_with_a_structure_is_coupled_with_y_up():
    case = case_mod.validate(channel_with_building())
    assert case.dimension == 3 and case.has_structure and case.elastic
    assert case.gravity == (0.0, -9.81, 0.0)  # y is up, as in 2D
    # the 2D "auto" rule: 1e-3 h^2 / mu_F with h the fluid's size in the structure's box
    assert case.epsilon() == pytest.approx(1e-3 * 0.05**2 / 1.0)
    assert case.structure.lame() == pytest.approx((2e4 * 0.3 / (1.3 * 0.4), 2e4 / 2.6))
    # written back and read again (run.json, --resume): the same case
    again = case_mod.validate(case.model_dump(mode="json"))
    assert again.epsilon() == case.epsilon() and again.coupling == case.coupling


HOSTILE = [
    ("geometry.structure.origin", [1.2, 0.0, 0.15], "geometry.structure", "lies outside the fluid box"),
    ("geometry.structure.origin", [0.3, 0.0, 0.35], "geometry.structure", "cuts the box's wall"),
    ("geometry.structure.origin", [0.3, -0.05, 0.15], "geometry.structure", "cuts the box's wall"),
    ("geometry.structure.size", [0.1, 0.0, 0.1], "geometry.structure.size.1", "greater than 0"),
    ("geometry.structure.clamped", ["ground"], "geometry.structure.clamped", "'ground' is not a face"),
    ("geometry.structure.clamped", [], "geometry.structure.clamped", "at least one clamped face"),
    ("geometry.structure.shape", "sphere", "geometry.structure.shape", "a 3D structure is a box, a cylinder or a mesh_file"),
    ("geometry.structure.mesh_size", 0.2, "geometry.structure.mesh_size", "larger than the structure's smallest"),
    ("structure.model", "plane_strain", "structure.model", "2D models"),
    ("structure.law", "neo_hookean", "structure.law", "'linear' or 'saint_venant_kirchhoff'"),
    ("structure.newton_max_iterations", 0, "structure.newton_max_iterations", "greater than or equal to 1"),
    ("structure.element", "P3", "structure.element", "'P1' or 'P2'"),
    ("structure.poisson_ratio", 0.5, "structure.poisson_ratio", "less than 0.5"),
    ("structure.rigid", True, "structure.rigid", "not built in 3D yet"),
    ("penalization.alpha", 1.5, "penalization.alpha", "penalty_law = \"power\""),
    ("penalization.regularization", 0.1, "penalization.regularization", "regularized indicator"),
    ("coupling.initial_displacement", {"x": "0"}, "coupling.initial_displacement", "u^0 = 0"),
    ("coupling.method", "newton", "coupling.method", "'aitken'"),
]


@pytest.mark.parametrize("key,value,named,reason", HOSTILE, ids=[f"{h[0]}={h[1]!r}"[:60] for h in HOSTILE])
def test_hostile_3d_structure_input_is_one_line_naming_the_key(key, value, named, reason):
    exc = _error(_set(channel_with_building(), key, value))
    assert exc.key == named, str(exc)
    assert reason in exc.reason, str(exc)
    assert len(str(exc).splitlines()) == 1


def test_a_structure_overlapping_a_hole_and_half_a_structure_are_refused():
    data = channel_with_building()
    data["geometry"]["holes"] = [{"name": "ball", "shape": "sphere", "center": [0.35, 0.25, 0.2], "radius": 0.08,
                                  "mesh_size": 0.04}]
    exc = _error(data)
    assert exc.key == "geometry.structure" and "overlaps hole 'ball'" in exc.reason
    data = channel_with_building()
    del data["structure"]
    assert _error(data).key == "structure"
    data = channel_with_building()
    del data["geometry"]["structure"]
    assert _error(data).key == "geometry.structure"


def test_a_structure_in_a_fluid_at_rest_needs_no_outflow():
    data = channel_with_building()
    data["effects"]["inflow"] = False
    data["fluid"]["boundary"] = {face: WALL for face in data["fluid"]["boundary"]}
    assert case_mod.validate(data).has_structure


def chimney(**changes) -> dict:
    """channel_with_building with a cylinder standing on the floor instead of the box."""
    data = channel_with_building()
    data["geometry"]["structure"] = {"shape": "cylinder", "center": [0.35, 0.1, 0.2], "axis": "y", "radius": 0.05,
                                     "length": 0.2, "mesh_size": 0.05, **changes}
    return data


def test_a_cylinder_structure_names_its_ends_as_the_faces_they_face():
    case = case_mod.validate(chimney())
    sb = case.geometry.structure
    # along y: the ends are bottom and top, the curved surface is the side; the low end is held by default
    assert sb.faces() == ("bottom", "top", "side") and sb.clamped == ["bottom"]
    assert [list(e) for e in sb.extent()] == [pytest.approx(e) for e in ([0.3, 0.4], [0.0, 0.2], [0.15, 0.25])]
    assert sb.labels() == [1, 3, 7]


CYLINDER_HOSTILE = [
    ({"clamped": ["left"]}, "geometry.structure", "'left' is not a face of the structure's cylinder"),
    ({"axis": [0.0, 1.0, 0.0]}, "geometry.structure.axis", "'x', 'y' or 'z'"),
    ({"radius": 0.0}, "geometry.structure.radius", "greater than 0"),
    ({"center": [0.35, 0.1, 0.37]}, "geometry.structure", "cuts the box's wall"),
    ({"center": [0.35, 0.45, 0.2]}, "geometry.structure", "cuts the box's wall"),
    ({"mesh_size": 0.08}, "geometry.structure.mesh_size", "larger than the structure's smallest side"),
]


@pytest.mark.parametrize("changes, named, reason", CYLINDER_HOSTILE)
def test_hostile_cylinder_structures_are_one_line_naming_the_key(changes, named, reason):
    err = _error(chimney(**changes))
    assert named in str(err) and reason in str(err) and "\n" not in str(err)


# ---------------------------------------------------------------------- through gmsh and FreeFem++
def plate(thickness: float = 0.05, element: str = "P2") -> dict:
    """cases/validation/plate_3d.toml, thicker and coarser: a test's few hundred tetrahedra."""
    import tomllib

    from fsi_cli.resources import cases_dir

    data = tomllib.loads((cases_dir() / "validation" / "plate_3d.toml").read_text())
    data["geometry"]["structure"].update(origin=[0.0, -thickness / 2, 0.0], size=[1.0, thickness, 0.2],
                                         mesh_size=thickness)
    data["structure"]["element"] = element
    return data


def tip_deflection(folder, length: float = 1.0) -> float:
    import meshio
    import numpy as np

    vtu = meshio.read(folder / "vtk" / "structure_final.vtu")
    tip = np.isclose(vtu.points[:, 0], length)
    return -float(vtu.point_data["displacement"][tip, 1].mean())


@pytest.mark.freefem
def test_the_structure_step_alone_bends_a_cantilever_plate_as_beam_theory(tmp_path):
    """The plate under its own weight, the fluid at rest: one structure step. Euler-Bernoulli's
    tip deflection q L^4 / (8 E I) = 1.5 rho g L^4 / (E t^2) (nu = 0: a plate's cylindrical bending
    gives the same). Shear adds 2 (t / L)^2 / (3 kappa) = 0.2 % at t / L = 0.05, so P2's band is 1 %;
    P1 tetrahedra lock in bending (a quarter of it here), which the same band would miss."""
    from fsi_cli import pipeline

    theory = 1.5 * 7850 * 9.81 / (2e11 * 0.05**2)
    s = pipeline.run(case_mod.validate(plate()), tmp_path / "p2").summary
    assert s["status"] == "converged" and s["iterations"] == 1 and s["scene"]["steps"]["fluid"] == "skipped"
    assert s["mesh"]["structure"]["tetrahedra"] < 2000
    assert tip_deflection(tmp_path / "p2") == pytest.approx(theory, rel=0.01)
    assert s["max_displacement"] == pytest.approx(theory, rel=0.02)
    p1 = pipeline.run(case_mod.validate(plate(element="P1")), tmp_path / "p1").summary
    assert tip_deflection(tmp_path / "p1") < 0.5 * theory
    # and fsi says so: P1 on a plate 20 times longer than thick is not the answer
    assert p1["status"] == "converged_invalid" and not p1["valid"]
    assert [c["name"] for c in p1["validity"] if c["verdict"] == "fail"] == ["bending_locking"]


@pytest.mark.freefem
def test_gmsh_meshes_the_structure_and_refines_the_fluid_around_it(tmp_path):
    import numpy as np

    from fsi_cli import fields, pipeline, protocol

    data = channel_with_building()
    data["coupling"]["max_iterations"] = 1
    s = pipeline.run(case_mod.validate(data), tmp_path / "run").summary
    work = tmp_path / "run" / "work"
    mesh = fields.read_mesh3(work / protocol.MESH3D_SAVED)
    centres = mesh.points[mesh.tetrahedra].mean(axis=1)
    inside = np.all((centres > [0.3, 0.0, 0.15]) & (centres < [0.4, 0.2, 0.25]), axis=1)
    volumes = mesh.volumes()
    # the structure's size (0.05) in its box, the box's (0.1) far from it: an eighth of the volume
    assert volumes[inside].mean() < 0.35 * volumes[~inside].mean()
    own = fields.read_mesh3(work / protocol.STRUCTURE3D_SAVED)
    assert sorted(set(own.triangle_labels.tolist())) == [1, 2, 3, 4, 5, 6]
    assert own.volumes().sum() == pytest.approx(0.1 * 0.2 * 0.1, rel=1e-9)
    assert s["mesh"]["structure"]["tetrahedra"] == own.n_tetrahedra


@pytest.mark.freefem
def test_a_cylinder_standing_in_a_3d_channel_is_meshed_with_its_ends_and_side_and_converges(tmp_path):
    import math

    from fsi_cli import fields, pipeline, protocol

    s = pipeline.run(case_mod.validate(chimney()), tmp_path / "run").summary
    assert s["status"] == "converged" and s["valid"]
    own = fields.read_mesh3(tmp_path / "run" / "work" / protocol.STRUCTURE3D_SAVED)
    assert sorted(set(own.triangle_labels.tolist())) == [1, 3, 7]
    # straight tetrahedra inscribed in the circle: less than pi r^2 L, by a tenth with edges as
    # long as the radius (an octagon's area is 0.90 of its circle's)
    exact = math.pi * 0.05**2 * 0.2
    assert 0.8 * exact < own.volumes().sum() < exact
    # the wind bends it downstream, as it does the box
    assert s["forces"]["structure"]["drag"] > 0 and s["max_displacement"] > 0


@pytest.mark.freefem
def test_a_small_building_in_a_3d_channel_converges(tmp_path):
    """Algorithm 1 with Aitken's relaxation to 1e-6 in L2(Omega_S). The wind pushes the building
    downstream: its top moves along +x by about a cantilever's F L^3 / (8 E I) for the fluid's force F
    (a short thick block also shears, and the load is not uniform: a factor 3 either way)."""
    import meshio

    from fsi_cli import pipeline

    s = pipeline.run(case_mod.validate(channel_with_building()), tmp_path / "run").summary
    assert s["status"] == "converged" and 2 <= s["iterations"] <= 20
    assert s["convergence_measure"] <= 1e-6 and s["coupling"]["method"] == "aitken"
    drag = s["forces"]["structure"]["drag"]
    beam = drag * 0.2**3 / (8 * 2e4 * 0.1**4 / 12)
    assert drag > 0 and beam / 3 < s["max_displacement"] < 3 * beam
    assert abs(s["forces"]["structure"]["lift"]) < drag
    vtu = meshio.read(tmp_path / "run" / "vtk" / "structure_final.vtu")
    u = vtu.point_data["displacement"]
    assert u.shape == (len(vtu.points), 3) and u[:, 0].max() > 0.5 * s["max_displacement"]
    rows = (tmp_path / "run" / "history.csv").read_text().splitlines()
    assert len(rows) == s["iterations"] + 1 and rows[0].startswith("iteration,displacement_change")
    assert (tmp_path / "run" / "vtk" / "fluid_final.vtu").stat().st_size > 0


@pytest.mark.freefem
def test_an_interrupted_coupled_3d_run_resumes_to_the_same_numbers(tmp_path):
    from fsi_cli import pipeline

    data = channel_with_building()
    # probes: their history columns go on from the checkpoint with the same numbers too
    data["probes"] = {"wake": {"point": [0.61, 0.13, 0.17], "field": "velocity"},
                      "top": {"point": [0.35, 0.2, 0.2], "field": "displacement"}}
    case = case_mod.validate(data)
    whole = pipeline.run(case, tmp_path / "whole")

    def interrupt_after_two(event):
        if event["event"] == "iteration" and event["iteration"] == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        pipeline.run(case, tmp_path / "cut", progress=interrupt_after_two)
    import json

    assert json.loads((tmp_path / "cut" / "summary.json").read_text())["status"] == "interrupted"
    events = []
    resumed = pipeline.resume(tmp_path / "cut", progress=events.append)
    assert {"event": "resumed", "iteration": 2} in events
    assert resumed.summary["status"] == "converged"
    assert resumed.summary["iterations"] == whole.summary["iterations"]
    assert resumed.summary["max_displacement"] == whole.summary["max_displacement"]
    cut_rows = (tmp_path / "cut" / "history.csv").read_text().splitlines()
    whole_rows = (tmp_path / "whole" / "history.csv").read_text().splitlines()
    import csv

    def strip(rows):  # every number but the steps' wall times
        return [{k: v for k, v in r.items() if not k.endswith("_seconds")} for r in csv.DictReader(rows)]

    assert strip(cut_rows) == strip(whole_rows) and len(strip(cut_rows)) == whole.summary["iterations"]
    assert "probe_top_z" in cut_rows[0] and resumed.summary["probes"] == whole.summary["probes"]
    # the .pvd series go on from the checkpoint: the resumed run lists every iteration, as the whole one
    for which in ("fluid", "structure"):
        pvd = f"vtk/{which}.pvd"
        assert (tmp_path / "cut" / pvd).read_text() == (tmp_path / "whole" / pvd).read_text()


@pytest.mark.freefem
def test_a_fluid_step_whose_indicator_has_not_changed_reuses_the_flow_with_the_same_numbers(tmp_path):
    """A stiff building moves far less than a tetrahedron: chi is the same at every iteration,
    so the fluid steps after the first take the previous flow instead of solving for it again."""
    import csv

    from fsi_cli import pipeline

    data = channel_with_building()
    data["structure"]["young_modulus"] = 2e8
    data["coupling"].update(measure="relative", tolerance=1e-8)
    runs = {}
    for reuse in (True, False):
        data["run"] = {"reuse_fluid": reuse}
        folder = tmp_path / f"reuse_{reuse}"
        runs[reuse] = pipeline.run(case_mod.validate(data), folder).summary
        rows = list(csv.DictReader(open(folder / "history.csv")))
        assert [r["fluid_reused"] for r in rows] == ["False"] + ["True" if reuse else "False"] * (len(rows) - 1)
    on, off = runs[True], runs[False]
    assert on["status"] == off["status"] == "converged" and on["iterations"] == off["iterations"] >= 2
    assert on["max_displacement"] == pytest.approx(off["max_displacement"], rel=1e-9)
    assert on["forces"]["structure"]["drag"] == pytest.approx(off["forces"]["structure"]["drag"], rel=1e-9)
    # a reused step solves nothing: FreeFEM's own solve clock stays at 0 there (no wall-time race)
    from fsi_cli import fields, protocol

    for reuse, expect_zero in ((True, True), (False, False)):
        work = tmp_path / f"reuse_{reuse}" / "work"
        solve = [fields.read_scalars(work / protocol.fluid_scalars(k))[protocol.SECONDS + "solve"]
                 for k in range(1, runs[reuse]["iterations"])]
        assert all(s == 0 for s in solve) if expect_zero else all(s > 0 for s in solve)


# ---------------------------------------------------------------------- fsi check's memory rule
def test_a_stokes_step_is_estimated_at_one_factorization_a_navier_stokes_step_at_two():
    """Navier-Stokes keeps the Stokes matrix's factorization while it factorizes each Jacobian, a
    Stokes step holds one: the same mesh's Stokes estimate is about half the Navier-Stokes one."""
    for element in ("P1b", "P2"):
        stokes = case_mod.validate(_set(channel_with_building(), "fluid.element", element))
        navier_stokes = case_mod.validate(_set(_set(channel_with_building(), "fluid.element", element),
                                               "effects.convection", True))
        a, b = case_mod.estimate(stokes), case_mod.estimate(navier_stokes)
        assert a["fluid_unknowns"] == b["fluid_unknowns"]
        assert 1.5 < b["memory_mb"] / a["memory_mb"] < 2.5


@pytest.mark.freefem
def test_fsi_check_estimates_the_peak_memory_of_a_coupled_3d_run(tmp_path):
    """The tall building of cases/ on a coarse mesh (about 11 000 tetrahedra, the smallest size of
    the fit in docs/3d.md): the estimate within a quarter of the run's peak resident memory (the
    largest of its processes, FreeFem++'s fluid step)."""
    import subprocess
    import sys
    import tomllib
    from pathlib import Path

    from fsi_cli.resources import cases_dir

    path = cases_dir() / "tall_building_3d.toml"
    # pictures off: the estimate is of FreeFem++'s fluid step, not of the Python process drawing
    sizes = ["--set", "geometry.fluid.mesh_size=40", "--set", "geometry.structure.mesh_size=15"]
    data = tomllib.loads(path.read_text())
    data["geometry"]["fluid"]["mesh_size"], data["geometry"]["structure"]["mesh_size"] = 40.0, 15.0
    estimated = case_mod.estimate(case_mod.validate(data))["memory_mb"]
    # a fresh interpreter whose only descendants are this run's: RUSAGE_CHILDREN's peak is theirs
    code = ("import resource, subprocess, sys; r = subprocess.run(sys.argv[1:]); "
            "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); sys.exit(r.returncode)")
    out = subprocess.run([sys.executable, "-c", code, sys.executable, "-m", "fsi_cli", "run", str(path), *sizes,
                          "--out", str(tmp_path / "run"), "--quiet", "--set", "output.pictures=false"],
                         capture_output=True, text=True, cwd=Path(__file__).resolve().parent.parent)
    assert out.returncode == 0, out.stderr
    peak_mb = int(out.stdout.split()[-1]) / 1024  # Linux gives kilobytes
    assert estimated == pytest.approx(peak_mb, rel=0.25)
@pytest.mark.freefem
def test_the_power_law_penalization_in_3d_tends_to_the_linear_law_and_holds_the_fluid_out_harder(tmp_path):
    """The paper's P(v)_i = |v_i|^(alpha-1) sgn(v_i): at alpha near 2 it is the linear law; at 1.5 it
    penalizes the slow flow in the structure harder (|v|^0.5 >> |v| there), so less of it goes through.
    With either law the structure's load is the fluid's force on it, to rounding (the force balance:
    the load weighted by chi(x + u) on the structure lost half of it on this mesh)."""
    from fsi_cli import pipeline

    def run(name, **penalization):
        data = channel_with_building()
        data["coupling"].update(measure="relative", tolerance=1e-6)
        if penalization:
            data["effects"]["penalty_law"] = "power"
            data["penalization"] = penalization
        return pipeline.run(case_mod.validate(data), tmp_path / name).summary

    linear, near, power = run("linear"), run("near", alpha=1.9999), run("power", alpha=1.5)
    assert linear["status"] == near["status"] == power["status"] == "converged"
    assert near["max_displacement"] == pytest.approx(linear["max_displacement"], rel=1e-4)
    assert power["v_structure_l2"] < 0.1 * linear["v_structure_l2"]
    assert "power-law penalization" in power["scene"]["effects"]
    for s in (linear, power):
        balance = s["force_balance"]
        assert balance["relative_mismatch"] < 1e-9
        drag, load, held = (balance[k][0] for k in ("fluid_on_structure", "applied_to_structure", "held_by_supports"))
        assert abs(held) < 0.2 * abs(drag) and load == pytest.approx(drag - held, rel=1e-9)
        assert {c["name"]: c["verdict"] for c in s["validity"]}["force_balance"] == "pass"
    # the two laws give the same answer where the penalization holds the fluid out
    assert power["max_displacement"] == pytest.approx(linear["max_displacement"], rel=0.1)


@pytest.mark.parametrize("changes, key, reason", [
    ({"effects": {"penalty_law": "power", "convection": True}}, "effects.penalty_law", "Stokes flow only"),
    ({"effects": {"penalty_law": "power"}}, "penalization.alpha", "1 < alpha < 2"),
    ({"penalization": {"alpha": 0.5}}, "penalization.alpha", "greater than 1"),
    ({"penalization": {"regularization": 0.1}}, "penalization.regularization", "regularized indicator"),
])
def test_hostile_power_law_keys_in_3d_are_one_line_naming_the_key(changes, key, reason):
    data = channel_with_building()
    for table, values in changes.items():
        data.setdefault(table, {}).update(values)
    err = _error(data)
    assert key in str(err) and reason in str(err) and "\n" not in str(err)


# ---------------------------------------------------------------------- the force balance (pure)
def _scalars(force, load, held) -> dict:
    from fsi_cli import protocol as p

    names = ((p.FORCE_X, p.FORCE_Y, p.FORCE_Z), (p.LOAD_X, p.LOAD_Y, p.LOAD_Z),
             (p.LOAD_HELD_X, p.LOAD_HELD_Y, p.LOAD_HELD_Z))
    return {k: v for keys, values in zip(names, (force, load, held)) for k, v in zip(keys, values)}


def test_the_force_balance_compares_each_of_three_components_with_the_largest_force():
    from fsi_cli import validity

    s = _scalars((2.0, 0.0, 1.0), (1.0, 0.0, 0.6), (0.5, 0.1, 0.0))
    b = validity.action_reaction(s, 3)
    assert b["fluid_on_structure"] == [2.0, 0.0, 1.0]
    assert b["relative_mismatch"] == pytest.approx(0.5 / 2.0)   # x: 1.0 + 0.5 - 2.0; z: 0.6 - 1.0
    assert validity.action_reaction(s, 2)["relative_mismatch"] == pytest.approx(0.5 / 2.0)
    from fsi_cli import protocol as p

    assert validity.action_reaction({k: v for k, v in s.items() if k != p.LOAD_HELD_Z}, 3) is None


def test_a_3d_run_whose_load_is_not_the_fluids_force_fails_the_force_balance():
    import numpy as np
    from types import SimpleNamespace

    from fsi_cli import protocol as p, validity

    case = case_mod.validate(channel_with_building())
    plan = SimpleNamespace(structure_solve=True, fluid_solve=True, iterate=True)

    def check(load):
        balance = validity.action_reaction(_scalars((2.0, 0.1, 0.0), load, (0.2, 0.0, 0.0)), 3)
        o = validity.Outcome(case, plan, {p.STRUCTURE_VOLUME: 0.002}, vertex_displacement=np.zeros((4, 3)),
                             force_balance=balance)
        return validity.force_balance(o)

    assert check((1.8, 0.1, 0.0)).verdict == "pass"
    lost = check((0.9, 0.1, 0.0))
    assert lost.verdict == "fail" and "fluid's force" in lost.message


def test_a_3d_structure_one_fluid_tetrahedron_thick_fails_the_resolution_check():
    """2D's rule: below two fluid mesh sizes through its thinnest side, the P0 indicator does not
    resolve the structure. The building is 0.1 thick; the fluid takes the structure's size in its box."""
    import numpy as np
    from types import SimpleNamespace

    from fsi_cli import validity

    plan = SimpleNamespace(structure_solve=True, fluid_solve=True, iterate=True)

    def check(size):
        case = case_mod.validate(_set(channel_with_building(), "geometry.structure.mesh_size", size))
        return validity.resolution_3d(validity.Outcome(case, plan, {}, vertex_displacement=np.zeros((4, 3))))

    assert check(0.05).verdict == "pass" and check(0.05).figure == pytest.approx(2.0)
    coarse = check(0.1)
    assert coarse.verdict == "fail" and "geometry.structure.mesh_size" in coarse.message
    at_rest = case_mod.validate(channel_with_building())
    assert validity.resolution_3d(validity.Outcome(at_rest, SimpleNamespace(structure_solve=True, fluid_solve=False,
                                                                            iterate=False), {})) is None
