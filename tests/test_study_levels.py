"""`fsi study --refine`: what a level changes. Every mesh length of the scene halves together
(the box's sides, the holes' arcs, the structure's sides, the closing arc of a clamped flap) and
epsilon = "auto" follows the level's mesh size; a mesh read from a file cannot be refined."""

import json
import re

import numpy as np
import pytest
from click.testing import CliRunner

from fsi_cli import case as case_mod
from fsi_cli import fields, freefem, study, templates
from fsi_cli.case.schema import AUTO_EPSILON
from fsi_cli.cli import main
from fsi_cli.errors import CaseError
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
    knob = study.mesh_knob(2, coarse=True, nested=False)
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
    assert [r["value"] for r in rows] == [2.0, 1.0] and [r["splits"] for r in rows] == [0, 1]  # nested by default
    assert rows[0]["epsilon"] == pytest.approx(AUTO_EPSILON * 0.016**2) and rows[1]["epsilon"] == pytest.approx(
        AUTO_EPSILON * 0.008**2)  # mu_F = 1: a quarter per level, as "auto" defines it
    assert 3.0 < rows[1]["fluid_triangles"] / rows[0]["fluid_triangles"] < 5.0
    assert "epsilon" in (out / "study.csv").read_text().splitlines()[0].split(",")
    # two levels of the mesh: Richardson at second order times 3, i.e. the last change itself
    drag = [r["drag"] for r in rows]
    assert rows[1]["drag_estimate_method"] == "two_levels"
    assert rows[1]["drag_estimated_error"] == pytest.approx(abs(drag[1] - drag[0]))


def centroids(m) -> set:
    return {tuple(np.round(m.points[t].mean(axis=0), 9)) for t in m.triangles}


def on_circle(m, label, center, radius) -> float:
    """The largest distance of a vertex of the mesh's edges labelled `label` from the circle."""
    ends = np.unique(m.edges[m.edge_labels == label])
    assert len(ends) > 0, label
    return float(np.abs(np.hypot(*(m.points[ends] - center).T) - radius).max())


def test_a_nested_level_is_the_level_before_split_in_four(tmp_path):
    # FSI1 from four times the "test" size: the cylinder a hole (label 5) drawn in two arcs, the
    # flap's sides internal borders of a conforming mesh, the structure mesh its triangles of the fluid mesh
    base = case_mod.with_overrides(case_mod.load(FSI1), **TEST_SIZE)
    knob = study.mesh_knob(3, coarse=True)
    assert knob.nested and [study.level_splits(knob, v) for v in knob.values] == [0, 1, 2]
    levels = [study.level_case(base, knob, v) for v in knob.values]
    meshes = []
    for i, c in enumerate(levels):
        assert c.geometry.splits == i and c.geometry.fluid.mesh_size == pytest.approx(0.04 * 4)
        # "auto" follows the split level's h: a quarter per level
        h = 0.004 * 4 / 2**i
        assert c.mesh_size_at_structure() == pytest.approx(h)
        assert c.penalization.epsilon == pytest.approx(AUTO_EPSILON * h**2 / c.fluid.viscosity)
        mesh(c, tmp_path / f"level{i}")
        meshes.append((fields.read_mesh(tmp_path / f"level{i}" / "fluid.msh"),
                       fields.read_mesh(tmp_path / f"level{i}" / "structure.msh")))
    for (coarse, coarse_s), (fine, fine_s) in zip(meshes, meshes[1:]):
        assert fine.n_triangles == 4 * coarse.n_triangles and fine_s.n_triangles == 4 * coarse_s.n_triangles
        assert set(fine.edge_labels) == set(coarse.edge_labels) and set(fine_s.edge_labels) == set(coarse_s.edge_labels)
        assert set(fine.triangle_labels) == set(coarse.triangle_labels)
        # the vertices of the level before are vertices of this one: a refinement, not a new mesh
        # (buildmesh's vertices on a circle are off it by about 1e-8, its integer grid: the split puts them on it)
        kept = np.abs(fine.points[:coarse.n_vertices] - coarse.points).max(axis=1)
        assert kept.max() < 1e-6
        assert (kept > 1e-11).sum() <= (coarse.edge_labels == 5).sum()
    for fluid, structure in meshes[1:]:
        assert on_circle(fluid, 5, (0.2, 0.2), 0.05) < 1e-12
        assert (fluid.areas() > 0).all()
        # conforming: every structure triangle is a triangle of the fluid mesh
        assert centroids(structure) <= centroids(fluid)
    assert {1001, 1002, 1003} <= set(meshes[-1][0].edge_labels)  # the flap's sides, internal borders
    assert {1, 2, 3, 4, 5} <= set(meshes[-1][0].edge_labels)


def test_a_split_circle_structure_stays_on_its_circle(tmp_path):
    # the penalized cylinder of Schaefer-Turek: the P0 indicator's own structure mesh (a circle,
    # label 1) is split with the fluid mesh and its new vertices moved onto the circle too
    c = case_mod.with_overrides(case_mod.load(cases_dir() / "validation" / "schaefer_turek_2d1_penalized.toml"),
                                **{"geometry.fluid.mesh_size": 0.08, "geometry.fluid.refinement.mesh_size": 0.012,
                                   "geometry.structure.mesh_size": 0.012, "geometry.splits": 2})
    mesh(c, tmp_path / "split")
    s = fields.read_mesh(tmp_path / "split" / "structure.msh")
    assert on_circle(s, 1, (0.2, 0.2), 0.05) < 1e-12 and (s.areas() > 0).all()
    log = (tmp_path / "split" / "mesh.log").read_text()
    assert "structure mesh split 2" in log and "fluid mesh split 2" in log


def test_splits_refuse_a_mesh_read_from_a_file(tmp_path):
    rectangle_gmsh(tmp_path / "channel.msh", 0, 0, 6, 1, 12, 2,
                   {"left": "inlet", "right": "outlet", "bottom": "walls", "top": "walls"})
    path = poiseuille_case(tmp_path, "channel.msh")
    res = CliRunner().invoke(main, ["check", str(path), "--set", "geometry.splits=1"])
    assert res.exit_code == 2, res.output
    assert "geometry.splits" in res.stderr and "mesh_file" in res.stderr


def test_splits_halve_every_length_the_case_derives_from_the_mesh():
    from fsi_cli.case.estimates import estimate

    base = case_mod.with_overrides(case_mod.load(FSI1), **TEST_SIZE)
    split = case_mod.with_overrides(base, **{"geometry.splits": 2})
    assert split.mesh_size_at_structure() == pytest.approx(base.mesh_size_at_structure() / 4)
    assert split.penalization.epsilon == pytest.approx(base.penalization.epsilon / 16)
    one, four = estimate(base), estimate(split)
    assert four["fluid_triangles"] == 16 * one["fluid_triangles"]
    assert four["structure_triangles"] == 16 * one["structure_triangles"]
    with pytest.raises(CaseError, match="geometry.splits"):
        case_mod.with_overrides(base, **{"geometry.splits": 6})
    with pytest.raises(CaseError, match="geometry.splits"):
        study.level_case(case_mod.with_overrides(base, **{"geometry.splits": 4}), study.mesh_knob(3), 0.25)
