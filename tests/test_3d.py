"""3D fluid scenes (issue #24, first slice): the case, the refusals of what 3D does not build
yet, the gmsh mesh, and runs through FreeFem++ on coarse meshes."""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from fsi_cli import case as case_mod
from fsi_cli import fields, formula
from fsi_cli.errors import CaseError, FieldFileError
from fsi_cli.resources import cases_dir

ST3D = cases_dir() / "validation" / "schaefer_turek_3d1z.toml"


def st3d() -> dict:
    return tomllib.loads(ST3D.read_text())


def box_with_hole(shape: str = "sphere") -> dict:
    """A channel 1 x 0.4 x 0.4 with a hole in its middle, Stokes, a plug-like inflow on the left."""
    hole = {
        "sphere": {"name": "ball", "shape": "sphere", "center": [0.4, 0.2, 0.2], "radius": 0.08, "mesh_size": 0.04},
        "box": {"name": "brick", "shape": "box", "origin": [0.3, 0.12, 0.12], "size": [0.16, 0.16, 0.16],
                "mesh_size": 0.05},
    }[shape]
    wall = {"type": "no_slip"}
    return {
        "case": {"name": "box3d"},
        "effects": {"inflow": True},
        "geometry": {"fluid": {"origin": [0.0, 0.0, 0.0], "size": [1.0, 0.4, 0.4], "mesh_size": 0.1},
                     "holes": [hole]},
        "fluid": {"viscosity": 1.0, "density": 1.0, "element": "P1b",
                  "boundary": {"left": {"type": "velocity", "x": "16*y*z*(0.4 - y)*(0.4 - z)/0.4^4", "y": 0, "z": 0},
                               "right": {"type": "outflow"}, "bottom": wall, "top": wall, "front": wall,
                               "back": wall}},
        "output": {"pictures": True},
    }


def _error(data: dict) -> CaseError:
    with pytest.raises(CaseError) as info:
        case_mod.validate(data, source="case.toml")
    return info.value


def _set(data: dict, dotted: str, value) -> dict:
    data = copy.deepcopy(data)
    node = data
    parts = dotted.split(".")
    for part in parts[:-1]:
        node = node[int(part)] if isinstance(node, list) else node.setdefault(part, {})
    node[parts[-1]] = value
    return data


# ---------------------------------------------------------------------- the case
def test_the_3d1z_case_is_a_3d_case_with_formulas_in_z():
    case = case_mod.load(ST3D)
    assert case.dimension == 3 and not case.has_structure
    inflow = case.fluid.boundary["left"].x
    # U(0, y, z) = 16 Um y z (H - y)(H - z) / H^4 is Um at the channel's center
    assert inflow.value_at(0.0, 0.205, 0.205) == pytest.approx(0.45)
    assert "z" in inflow.to_freefem()


def test_z_is_a_variable_in_3d_only():
    assert formula.parse("x + z", variables=formula.VARIABLES_3D).value_at(1.0, 0.0, 2.0) == 3.0
    with pytest.raises(formula.FormulaError, match="unknown name 'z'"):
        formula.parse("x + z")
    from conftest import default_case_dict

    data = default_case_dict()
    data["fluid"]["boundary"]["left"]["x"] = "z"
    assert "unknown name 'z'" in str(_error(data))


def test_a_2d_case_is_still_a_2d_case():
    from conftest import default_case_dict

    case = case_mod.validate(default_case_dict())
    assert getattr(case, "dimension", 2) == 2 and type(case).__name__ == "Case"


def test_the_mesh_spec_holds_only_numbers_and_shape_words():
    from fsi_cli import templates3d

    data = st3d()
    data["case"]["title"] = 'x"); exec("rm -rf /'  # a case's text never reaches gmsh
    spec = templates3d.mesh_spec(case_mod.validate(data))

    def leaves(node):
        if isinstance(node, dict):
            for v in node.values():
                yield from leaves(v)
        elif isinstance(node, list):
            for v in node:
                yield from leaves(v)
        else:
            yield node

    words = [v for v in leaves(spec) if isinstance(v, str)]
    assert set(words) <= {"box", "sphere", "cylinder"}
    assert all(isinstance(v, (int, float)) for v in leaves(spec) if not isinstance(v, str))


# ---------------------------------------------------------------------- hostile 3D input
HOSTILE = [
    ("fluid.boundary.side", {"type": "no_slip"}, "fluid.boundary", "'side' is not a face"),
    ("geometry.holes.0.center", [0.5, 0.2, 0.9], "geometry.holes.0", "outside the fluid box"),
    ("geometry.holes.0.center", [0.5, 0.2, 0.1], "geometry.holes.0", "cuts the box's wall"),
    ("geometry.holes.0.center", [0.5, 0.02, 0.205], "geometry.holes.0", "cuts the box's wall"),
    ("geometry.holes.0.radius", 0.0, "geometry.holes.0.radius", "greater than 0"),
    ("geometry.holes.0.length", 0.0, "geometry.holes.0.length", "greater than 0"),
    ("geometry.holes.0.axis", [0.0, 0.0, 0.0], "geometry.holes.0", "has no direction"),
    ("geometry.holes.0.axis", [1.0, 1.0, 0.0], "geometry.holes.0", "not a unit vector"),
    ("geometry.holes.0.axis", "w", "geometry.holes.0.axis", ""),
    ("geometry.holes.0.shape", "circle", "geometry.holes.0.shape", "2D holes"),
    ("geometry.holes.0.mesh_size", 0.08, "geometry.holes.0.mesh_size", "larger than the radius of hole 'cylinder'"),
    ("geometry.structure", {"origin": [1, 0, 0], "size": [0.1, 0.1, 0.1], "mesh_size": 0.05},
     "structure", "geometry.structure needs [structure]"),
    ("structure", {"young_modulus": 1e6, "poisson_ratio": 0.3, "density": 1.0}, "geometry.structure",
     "[structure] needs geometry.structure"),
    ("effects.indicator", "conforming", "effects.indicator", "the conforming indicator is not built in 3D yet"),
    ("geometry.splits", 1, "geometry.splits", "not built in 3D yet"),
    ("geometry.fluid.mesh_file", "box.msh", "geometry.fluid.mesh_file", "mesh files are not built in 3D yet"),
    ("probes", {"a": {"point": [3.0, 0.2, 0.2], "field": "pressure"}}, "probes.a.point", "outside the fluid box"),
    ("run.resident", True, "run.resident", "not built in 3D yet"),
    ("geometry.fluid.size", [2.5, 0.41], "geometry.fluid.origin", "give 2 of each (a box in R^2) or 3 of each"),
    ("fluid.boundary.left.z", None, "fluid.boundary.left", "needs the components x, y and z"),
    ("fluid.boundary.left.x", "1/x", "fluid.boundary.left.x", "not a finite number at (0, "),
    ("fluid.boundary.right", {"type": "no_slip"}, "fluid.boundary", "needs an outflow face"),
    ("effects.inflow", False, "effects.inflow", "set effects.inflow = true"),
]


@pytest.mark.parametrize("key,value,named,reason", HOSTILE, ids=[f"{h[0]}={h[1]!r}"[:60] for h in HOSTILE])
def test_hostile_3d_input_is_one_line_naming_the_key(key, value, named, reason):
    data = st3d()
    if value is None:
        data = copy.deepcopy(data)
        del data["fluid"]["boundary"]["left"]["z"]
    else:
        data = _set(data, key, value)
    exc = _error(data)
    assert exc.key == named, str(exc)
    assert reason in exc.reason, str(exc)
    assert "\n" not in str(exc).split("\n")[0] and len(str(exc).splitlines()) <= 2


def test_a_box_held_by_nothing_is_refused():
    data = st3d()
    data["effects"]["inflow"] = False
    data["geometry"]["holes"] = []
    data["fluid"]["boundary"] = {face: {"type": "outflow"} for face in data["fluid"]["boundary"]}
    exc = _error(data)
    assert exc.key == "fluid.boundary" and "nothing holds the flow" in exc.reason


def test_a_missing_face_and_overlapping_holes_are_refused():
    data = st3d()
    del data["fluid"]["boundary"]["back"]
    assert "no condition for the face(s) back" in _error(data).reason
    data = st3d()
    data["geometry"]["holes"].append({"name": "ball", "shape": "sphere", "center": [0.5, 0.2, 0.2], "radius": 0.03,
                                      "mesh_size": 0.01})
    exc = _error(data)
    assert exc.key == "geometry.holes.1" and "meets hole 'cylinder'" in exc.reason
    data["geometry"]["holes"][1]["name"] = "cylinder"
    data["geometry"]["holes"][1]["center"] = [1.5, 0.2, 0.2]
    assert "names another hole" in _error(data).reason


def test_fsi_check_of_a_hostile_3d_case_exits_2_with_one_line(tmp_path):
    import tomli_w

    data = _set(st3d(), "geometry.holes.0.radius", 0.0)
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(data))
    out = subprocess.run([sys.executable, "-m", "fsi_cli", "check", str(path)], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parent.parent)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "geometry.holes.0.radius" in lines[0], out.stderr


def test_fsi_check_says_the_dimension_and_the_estimates():
    out = subprocess.run([sys.executable, "-m", "fsi_cli", "check", str(ST3D)], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parent.parent)
    assert out.returncode == 0, out.stderr
    assert "valid, 3D" in out.stdout and "tetrahedra" in out.stdout and "MB" in out.stdout and " s for" in out.stdout


def test_a_3d_scene_too_large_for_the_machine_is_refused_before_it_runs():
    case = case_mod.validate(_set(_set(st3d(), "geometry.fluid.mesh_size", 0.004), "geometry.holes.0.mesh_size", 0.002))
    est = case_mod.estimate(case)
    assert est["fluid_tetrahedra"] > 1_000_000 and est["memory_mb"] > 100_000
    with pytest.raises(CaseError) as info:
        case_mod.check_size(case, force=True)  # no --force lifts what no machine here could hold
    assert info.value.key == "geometry.fluid.mesh_size" and "more than this machine's" in info.value.reason
    small = case_mod.validate(st3d())
    case_mod.check_size(small)
    assert case_mod.estimate(small)["seconds"] > 0


# ---------------------------------------------------------------------- files read back
def test_a_truncated_3d_mesh_file_is_refused(tmp_path):
    path = tmp_path / "m.mesh"
    path.write_text("MeshVersionFormatted 2\nDimension 3\nVertices\n4\n0 0 0 1\n1 0 0 1\n0 1 0 1\n0 0 1 1\n"
                    "Tetrahedra\n1\n1 2 3 4 1\nTriangles\n1\n1 2 3 5\nEnd\n")
    mesh = fields.read_mesh3(path)
    assert mesh.n_tetrahedra == 1 and mesh.volumes()[0] == pytest.approx(1 / 6)
    path.write_text(path.read_text().replace("1 2 3 4 1\n", "1 2 3 9 1\n"))
    with pytest.raises(FieldFileError, match="does not exist"):
        fields.read_mesh3(path)
    path.write_text("MeshVersionFormatted 2\nDimension 3\nVertices\n4\n0 0 0 1\n")
    with pytest.raises(FieldFileError, match="truncated"):
        fields.read_mesh3(path)


# ---------------------------------------------------------------------- gmsh
def _mesh(case, folder: Path) -> dict:
    from fsi_cli import templates3d

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "spec.json").write_text(json.dumps(templates3d.mesh_spec(case)))
    subprocess.run([sys.executable, "-m", "fsi_cli.mesh3d", "spec.json", "m.msh", "report.json"], cwd=folder,
                   check=True, capture_output=True)
    return json.loads((folder / "report.json").read_text())


def test_gmsh_labels_every_face_and_a_tilted_cylinder(tmp_path):
    from fsi_cli.meshfiles import read_tetra_msh

    data = box_with_hole()
    data["geometry"]["holes"] = [{"name": "tilted", "shape": "cylinder", "center": [0.5, 0.2, 0.2],
                                  "axis": [0.6, 0.8, 0.0], "radius": 0.05, "length": 0.2, "mesh_size": 0.04}]
    case = case_mod.validate(data)
    report = _mesh(case, tmp_path)
    assert report["labels"] == [1, 2, 3, 4, 5, 6, 7]
    got = read_tetra_msh(tmp_path / "m.msh", report["labels"])
    assert got.tetrahedra == report["tetrahedra"] and all(n > 0 for n in got.triangles_by_label.values())


@pytest.mark.parametrize("h,hc", [(0.08, 0.02), (0.06, 0.012), (0.1, 0.006)])
def test_the_estimated_tetrahedra_are_within_a_quarter_of_gmsh(tmp_path, h, hc):
    data = _set(_set(st3d(), "geometry.fluid.mesh_size", h), "geometry.holes.0.mesh_size", hc)
    case = case_mod.validate(data)
    made = _mesh(case, tmp_path)["tetrahedra"]
    assert case_mod.estimate(case)["fluid_tetrahedra"] == pytest.approx(made, rel=0.25)


# ---------------------------------------------------------------------- through FreeFem++
@pytest.mark.freefem
@pytest.mark.parametrize("shape", ["sphere", "box"])
def test_stokes_in_a_box_with_a_hole(tmp_path, shape):
    import meshio

    from fsi_cli import pipeline

    data = box_with_hole(shape)
    data["probes"] = {"behind": {"point": [0.7, 0.17, 0.23], "field": "pressure"}}
    case = case_mod.validate(data)
    result = pipeline.run(case, tmp_path / "run")
    s = result.summary
    assert s["status"] == "converged" and s["dimension"] == 3
    (name, force), = s["forces"].items()
    # Stokes flow pushes the hole downstream; a symmetric hole in a symmetric inflow feels no net
    # lift but for the unstructured coarse mesh's asymmetry
    assert math.isfinite(force["drag"]) and force["drag"] > 0
    assert abs(force["lift"]) < 0.1 * force["drag"] and abs(force["side"]) < 0.1 * force["drag"]
    # what flows in flows out: the discrete velocity is divergence-free to the solver's residual in P1b/P1's weak sense
    assert s["flux"]["in"] < 0 < s["flux"]["out"]
    assert s["flux"]["out"] == pytest.approx(-s["flux"]["in"], rel=1e-8)
    vtu = meshio.read(tmp_path / "run" / s["files"]["fluid_vtk"])
    assert len(vtu.cells_dict["tetra"]) == s["mesh"]["tetrahedra"]
    assert vtu.point_data["velocity"].shape == (len(vtu.points), 3) and "pressure" in vtu.point_data
    assert (tmp_path / "run" / s["files"]["velocity_slice_png"]).stat().st_size > 0
    # a fluid-only scene's probe, FreeFEM's P1 pressure: the linear interpolation of the exported vertex values
    import pyvista as pv

    grid = pv.UnstructuredGrid({pv.CellType.TETRA: vtu.cells_dict["tetra"]}, vtu.points)
    grid.point_data["p"] = vtu.point_data["pressure"]
    sampled = pv.PolyData(np.array([[0.7, 0.17, 0.23]])).sample(grid)
    assert s["probes"]["behind"]["value"] == pytest.approx(float(sampled.point_data["p"][0]), rel=1e-6)
    # and in history.csv's one row, as a 2D single pass writes it
    import csv

    with open(tmp_path / "run" / s["files"]["history"], newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert float(row["probe_behind"]) == s["probes"]["behind"]["value"]
    assert float(row["force_x"]) == pytest.approx(force["drag"], rel=1e-12)
    assert s["mesh"]["unknowns"] > 3 * s["mesh"]["vertices"]


@pytest.mark.freefem
def test_schaefer_turek_3d1z_on_a_coarse_mesh(tmp_path, monkeypatch):
    """Navier-Stokes around the spanning cylinder at about 5 000 tetrahedra (P2/P1), against the
    reference 6.185: the band 5.9-6.4 holds twice over the error docs/3d.md measured at this mesh,
    and misses Stokes flow (c_D far lower on such meshes, docs/3d.md), a lost density or a force
    off by a factor. Its Newton steps are progress events while the step runs."""
    from fsi_cli import pipeline
    from fsi_cli.runner import newton

    monkeypatch.setattr(newton, "QUIET_SECONDS", 0.0)  # every line, however quick the step
    data = _set(_set(st3d(), "geometry.fluid.mesh_size", 0.1), "geometry.holes.0.mesh_size", 0.025)
    data["fluid"]["newton_tolerance"] = 1e-8
    data["output"] = {"pictures": False}
    case = case_mod.validate(data)
    events = []
    s = pipeline.run(case, tmp_path / "run", progress=events.append).summary
    assert s["status"] == "converged" and s["newton_iterations"] >= 3
    lines = [e for e in events if e["event"] == "newton"]
    assert [e["newton"] for e in lines] == list(range(1, s["newton_iterations"] + 1))
    assert all(e["step"] == "fluid" and e["iteration"] == 1 and e["update"] >= 0 for e in lines)
    f = s["forces"]["cylinder"]
    u, d, h = 0.2, 0.1, 0.41
    c_d, c_l = 2 * f["drag"] / (u**2 * d * h), 2 * f["lift"] / (u**2 * d * h)
    assert 5.9 < c_d < 6.4, c_d
    assert abs(c_l) < 0.05, c_l  # the reference's 0.0094 is below what 5 000 tetrahedra resolve (docs/3d.md)
    assert s["reynolds"]["value"] == pytest.approx(20, rel=1e-2)
    assert s["mesh"]["tetrahedra"] < 8000


@pytest.mark.freefem
def test_a_3d_run_resumes_by_running_again(tmp_path):
    from fsi_cli import pipeline

    case = case_mod.validate(box_with_hole("sphere"))
    first = pipeline.run(case, tmp_path / "run").summary
    (tmp_path / "run" / "summary.json").write_text(json.dumps({**first, "status": "interrupted"}))
    again = pipeline.resume(tmp_path / "run").summary
    assert again["status"] == "converged"
    assert again["forces"]["ball"]["drag"] == pytest.approx(first["forces"]["ball"]["drag"], rel=1e-9)


@pytest.mark.freefem
def test_fsi_run_of_a_3d_case_prints_its_mesh_and_forces(tmp_path):
    import tomli_w
    from click.testing import CliRunner

    from fsi_cli.cli import main

    path = tmp_path / "box3d.toml"
    path.write_text(tomli_w.dumps(box_with_hole("sphere")))
    res = CliRunner().invoke(main, ["run", str(path), "--out", str(tmp_path / "run")])
    assert res.exit_code == 0, res.output
    assert "tetrahedra (gmsh)" in res.stderr
    assert "done in a single pass (mesh, fluid)" in res.stdout and "force on ball (" in res.stdout
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["dimension"] == 3 and summary["case"]["geometry"]["fluid"]["size"] == [1.0, 0.4, 0.4]
    # the other commands are 2D only yet: refused naming the key, before any folder is made
    res = CliRunner().invoke(main, ["sweep", str(path), "--vary", "fluid.viscosity=1,2", "--out", str(tmp_path / "sw")])
    assert res.exit_code == 2 and "geometry.fluid.origin: a 3D case runs with fsi run and fsi check" in res.stderr
    assert not (tmp_path / "sw").exists()


def test_a_missing_gmsh_is_exit_4_with_a_summary(tmp_path, monkeypatch):
    from fsi_cli import pipeline, run3d
    from fsi_cli.errors import EXIT_FREEFEM, MesherError

    monkeypatch.setattr(run3d, "gmsh_available", lambda: False)
    with pytest.raises(MesherError) as info:
        pipeline.run(case_mod.validate(box_with_hole()), tmp_path / "run")
    assert info.value.exit_code == EXIT_FREEFEM and "pip install gmsh" in str(info.value)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "freefem_failed" and "gmsh" in summary["error"] and not summary["converged"]
