"""The outputs of a 3D run (issue #24, item 3): the pictures (the flow on a slice plane the case
may name, the deformed structure), the .pvd series, and probes; their hostile inputs; the
coupled runs through gmsh and FreeFem++ on the coarse building of test_3d_structure."""

from __future__ import annotations

import copy
import json
import re

import numpy as np
import pytest

from fsi_cli import case as case_mod
from fsi_cli.errors import CaseError

from test_3d import box_with_hole, st3d
from test_3d_structure import channel_with_building


def _error(data: dict) -> CaseError:
    with pytest.raises(CaseError) as info:
        case_mod.validate(data, source="case.toml")
    return info.value


def _with(data: dict, table: str, key: str, value) -> dict:
    data = copy.deepcopy(data)
    data.setdefault(table, {})[key] = value
    return data


# ---------------------------------------------------------------------- the slice plane
def test_the_slice_is_the_structure_s_mid_plane_by_default_else_the_box_s():
    case = case_mod.validate(channel_with_building())
    assert case.slice_plane() == (2, pytest.approx(0.15 + 0.1 / 2))
    named = case_mod.validate(_with(channel_with_building(), "output", "slice", {"normal": "x"}))
    assert named.slice_plane() == (0, pytest.approx(0.3 + 0.1 / 2))
    fluid = case_mod.validate(_with(box_with_hole(), "output", "slice", {"normal": "y"}))
    assert fluid.slice_plane() == (1, pytest.approx(0.2))
    at = case_mod.validate(_with(box_with_hole(), "output", "slice", {"normal": "z", "at": 0.05}))
    assert at.slice_plane() == (2, 0.05)
    # written back and read again (run.json, --resume): the same plane
    assert case_mod.validate(at.model_dump(mode="json")).slice_plane() == (2, 0.05)


SLICE_HOSTILE = [
    ({"normal": "z", "at": 0.5}, "output.slice.at", "outside the box along z"),
    ({"normal": "x", "at": -0.1}, "output.slice.at", "outside the box along x"),
    ({"normal": "y", "at": 0.0}, "output.slice.at", "0 < at < 0.4"),  # on the wall: a face, not a cut
    ({"normal": "w"}, "output.slice.normal", "'x', 'y' or 'z'"),
    ({"normal": "z", "at": "0.2"}, "output.slice.at", "number"),
    ({"normal": "z", "at": float("nan")}, "output.slice.at", ""),
    ({"normal": "z", "offset": 0.1}, "output.slice.offset", ""),
]


@pytest.mark.parametrize("plane,named,reason", SLICE_HOSTILE, ids=[str(h[0]) for h in SLICE_HOSTILE])
def test_a_hostile_slice_plane_is_one_line_naming_the_key(plane, named, reason):
    exc = _error(_with(box_with_hole(), "output", "slice", plane))
    assert exc.key == named, str(exc)
    assert reason in exc.reason, str(exc)
    assert len(str(exc).splitlines()) == 1


def test_a_2d_case_refuses_the_slice_key_with_its_reason():
    import tomllib

    from fsi_cli.resources import cases_dir

    data = tomllib.loads((cases_dir() / "tall_building.toml").read_text())
    exc = _error(_with(data, "output", "slice", {"normal": "z", "at": 1.0}))
    assert exc.key == "output.slice" and "3D scenes" in exc.reason
    assert len(str(exc).splitlines()) == 1


# ---------------------------------------------------------------------- through FreeFem++
def _picture_is_drawn(path, min_side: int = 400) -> None:
    """A real image: large enough, and not one colour (a blank or failed render)."""
    from PIL import Image

    with Image.open(path) as image:
        assert min(image.size) >= min_side, image.size
        pixels = np.asarray(image.convert("RGB")).reshape(-1, 3)
    colours = np.unique(pixels[:: max(1, len(pixels) // 20000)], axis=0)
    assert len(colours) > 50, f"{path.name}: {len(colours)} colours"


# on the inflow face, where the wind is (y / 0.5, 0, 0); in the wake; at the building's top
# corner (a vertex of its mesh) and inside it
PROBES = {"inflow": {"point": [0.0, 0.25, 0.2], "field": "velocity"},
          "wake": {"point": [0.61, 0.13, 0.17], "field": "pressure"},
          "corner": {"point": [0.4, 0.2, 0.25], "field": "displacement"},
          "inside": {"point": [0.33, 0.11, 0.21], "field": "displacement"}}


@pytest.fixture(scope="module")
def coupled(tmp_path_factory):
    """The coarse building coupled to 1e-6 with pictures on: (folder, summary)."""
    from fsi_cli import pipeline

    data = channel_with_building()
    data["output"] = {"pictures": True}
    data["probes"] = PROBES
    folder = tmp_path_factory.mktemp("coupled3d") / "run"
    return folder, pipeline.run(case_mod.validate(data), folder).summary


@pytest.mark.freefem
def test_a_coupled_3d_run_draws_the_flow_slice_and_the_deformed_structure(coupled):
    folder, s = coupled
    assert s["status"] == "converged"
    for key in ("velocity_slice_png", "deformed_structure_png"):
        assert s["files"][key] == f"figures/{key.removesuffix('_png')}.png"
        _picture_is_drawn(folder / s["files"][key])
    assert 0 < s["timings"]["pictures"] < s["seconds"]


@pytest.mark.freefem
def test_the_slice_draws_the_deformed_structure_s_section(coupled):
    """The section of the deformed building on its mid-plane z = 0.2: a closed outline around
    its footprint (x 0.3-0.4, y 0-0.2) moved by at most the largest displacement."""
    import meshio

    from fsi_cli import coupled3d, pictures3d

    folder, s = coupled
    structure = coupled3d.Structure(folder / "work")
    u = np.asarray(meshio.read(folder / "vtk" / "structure_final.vtu").point_data["displacement"])
    segments = pictures3d.section_segments(structure.mesh.points, structure.mesh.tetrahedra, u, 2, 0.2)
    assert len(segments) >= 4
    ends = segments.reshape(-1, 2)
    slack = s["max_displacement"] + 1e-12
    assert ends[:, 0].min() >= 0.3 - slack and ends[:, 0].max() <= 0.4 + slack
    assert ends[:, 1].min() >= -slack and ends[:, 1].max() <= 0.2 + slack
    assert ends[:, 1].max() > 0.2 - slack and ends[:, 0].min() < 0.3 + slack
    # a plane that misses the structure cuts nothing
    assert len(pictures3d.section_segments(structure.mesh.points, structure.mesh.tetrahedra, u, 2, 0.05)) == 0


def _series(pvd) -> list[tuple[float, str]]:
    text = pvd.read_text()
    return [(float(t), f) for t, f in re.findall(r'timestep="([^"]+)" group="" part="0" file="([^"]+)"', text)]


@pytest.mark.freefem
def test_the_pvd_series_list_one_file_per_iteration_and_the_final_is_the_last(coupled):
    import meshio

    folder, s = coupled
    vtk = folder / "vtk"
    assert s["iterations"] >= 2
    for which, field in (("fluid", "velocity"), ("structure", "displacement")):
        assert s["files"][f"{which}_series"] == f"vtk/{which}.pvd"
        series = _series(vtk / f"{which}.pvd")
        assert series == [(float(k), f"{which}_{k:04d}.vtu") for k in range(1, s["iterations"] + 1)]
        assert all((vtk / name).is_file() for _, name in series)
        last = meshio.read(vtk / series[-1][1])
        assert last.point_data[field].shape == (len(last.points), 3)
        # the final state is the last iteration's file itself, not a second copy
        assert (vtk / f"{which}_final.vtu").samefile(vtk / series[-1][1])
    first = meshio.read(vtk / "structure_0001.vtu").point_data["displacement"]
    final = meshio.read(vtk / "structure_final.vtu").point_data["displacement"]
    assert not np.allclose(first, final)  # the iterates differ: each file is its own iteration's


@pytest.mark.freefem
def test_vtk_every_iteration_off_leaves_the_final_files_alone(tmp_path):
    """The plate in a fluid at rest (one structure step): with output.vtk_every_iteration its one
    iteration's file and structure.pvd; without, the final file alone. No fluid step, no fluid file."""
    from fsi_cli import pipeline

    from test_3d_structure import plate

    data = plate()
    data["output"] = {"pictures": False}
    s = pipeline.run(case_mod.validate(data), tmp_path / "on").summary
    assert _series(tmp_path / "on" / "vtk" / "structure.pvd") == [(1.0, "structure_0001.vtu")]
    assert "fluid_series" not in s["files"] and "fluid_vtk" not in s["files"]
    data["output"]["vtk_every_iteration"] = False
    s = pipeline.run(case_mod.validate(data), tmp_path / "off").summary
    assert sorted(p.name for p in (tmp_path / "off" / "vtk").iterdir()) == ["structure_final.vtu"]
    assert "structure_series" not in s["files"] and s["files"]["structure_vtk"] == "vtk/structure_final.vtu"


# ---------------------------------------------------------------------- probes
def test_3d_probes_are_read_with_three_components():
    data = channel_with_building()
    data["probes"] = PROBES
    case = case_mod.validate(data)
    assert case.probes["corner"].point == (0.4, 0.2, 0.25)
    from fsi_cli import coupled3d

    assert coupled3d.columns(case)[-11:] == ["probe_inflow_x", "probe_inflow_y", "probe_inflow_z", "probe_wake",
                                             "probe_corner_x", "probe_corner_y", "probe_corner_z",
                                             "probe_inside_x", "probe_inside_y", "probe_inside_z", "note"]


PROBE_HOSTILE = [
    ("building", {"a": {"point": [1.2, 0.2, 0.2], "field": "velocity"}}, "probes.a.point", "outside the fluid box"),
    ("building", {"a": {"point": [0.5, 0.2, -0.01], "field": "pressure"}}, "probes.a.point", "outside the fluid box"),
    ("building", {"a": {"point": [0.5, 0.1, 0.2], "field": "displacement"}}, "probes.a.point",
     "outside the structure's box"),
    ("building", {"a": {"point": [0.5, 0.1], "field": "velocity"}}, "probes.a.point", "three components"),
    ("building", {"a": {"point": [0.5, 0.1, 0.2, 0.0], "field": "velocity"}}, "probes.a.point", "not 4"),
    ("building", {"a": {"point": [0.5, 0.1, "z"], "field": "velocity"}}, "probes.a.point.2", ""),
    ("building", {"a": {"point": [0.5, 0.1, 0.2], "field": "vorticity"}}, "probes.a.field", "'velocity'"),
    ("building", {"9a": {"point": [0.5, 0.1, 0.2], "field": "velocity"}}, "probes", "must start with a letter"),
    ("building", {"a": {"point": [0.5, 0.1, 0.2], "field": "velocity"}, "a_x": {"point": [0.5, 0.1, 0.2],
                                                                             "field": "pressure"}},
     "probes.a_x", "also a column of probe 'a'"),
    ("hole", {"a": {"point": [0.41, 0.2, 0.19], "field": "pressure"}}, "probes.a.point", "inside hole 'ball'"),
    ("hole", {"a": {"point": [0.5, 0.2, 0.2], "field": "displacement"}}, "probes.a.field", "needs a structure"),
]


@pytest.mark.parametrize("scene,probes,named,reason", PROBE_HOSTILE, ids=[f"{h[0]}-{h[2]}-{h[3][:20]}" for h in PROBE_HOSTILE])
def test_a_hostile_3d_probe_is_one_line_naming_the_key(scene, probes, named, reason):
    data = channel_with_building() if scene == "building" else box_with_hole()
    data["probes"] = probes
    exc = _error(data)
    assert exc.key == named, str(exc)
    assert reason in exc.reason, str(exc)
    assert len(str(exc).splitlines()) == 1


def test_the_fluid_step_gets_the_probes_as_numbers_only():
    from fsi_cli import templates3d

    data = channel_with_building()
    data["probes"] = PROBES
    script = templates3d.render(case_mod.validate(data))["fluid3d"]
    lines = [line for line in script.splitlines() if "probe" in line]
    number = r"-?[0-9.]+(?:e-?[0-9]+)?"
    pattern = rf'  f << "probe[0-9]+(?:_[xyz])? " << (?:vx|vy|vz|p)\({number}, {number}, {number}\) << endl;'
    assert len(lines) == 4 and all(re.fullmatch(pattern, line) for line in lines), lines
    assert "probe0_x" in lines[0] and "vx(0.0, 0.25, 0.2)" in lines[0] and "p(0.61, 0.13, 0.17)" in lines[3]


def test_a_fluid_probe_in_a_fluid_at_rest_is_refused():
    from test_3d_structure import plate

    data = plate()
    data["probes"] = {"a": {"point": [0.5, 0.0, 0.1], "field": "velocity"}}
    exc = _error(data)
    assert exc.key == "probes.a.field" and "at rest" in exc.reason


def test_the_hole_shapes_know_their_inside():
    case = case_mod.validate(box_with_hole("sphere"))
    ball = case.geometry.holes[0]
    assert ball.contains((0.4, 0.2, 0.2)) and not ball.contains((0.4, 0.2, 0.2 + 0.081))
    brick = case_mod.validate(box_with_hole("box")).geometry.holes[0]
    assert brick.contains((0.35, 0.2, 0.2)) and not brick.contains((0.29, 0.2, 0.2))
    st = case_mod.validate(st3d()).geometry.holes[0]  # along z, radius 0.05 at (0.5, 0.2)
    assert st.contains((0.5, 0.2, 0.3)) and st.contains((0.54, 0.2, 0.01))
    assert not st.contains((0.5, 0.26, 0.3)) and not st.contains((0.56, 0.2, 0.2))


@pytest.mark.freefem
def test_3d_probes_against_the_inflow_and_the_exported_fields(coupled):
    """The velocity on the inflow face is the wind's (y / 0.5, 0, 0), which both elements
    interpolate exactly there; the pressure (P1) in the wake is the linear interpolation of the
    exported vertex values (to the six digits the .vtu's points keep); a displacement at a vertex
    is the exported one; summary.json holds the last row of history.csv."""
    import csv

    import meshio
    import pyvista as pv

    folder, s = coupled
    probes = s["probes"]
    assert probes["inflow"]["value"] == pytest.approx([0.5, 0.0, 0.0], abs=1e-12)
    fluid = meshio.read(folder / "vtk" / "fluid_final.vtu")
    grid = pv.UnstructuredGrid({pv.CellType.TETRA: fluid.cells_dict["tetra"]}, fluid.points)
    grid.point_data["p"] = fluid.point_data["pressure"]
    sampled = pv.PolyData(np.array([PROBES["wake"]["point"]], dtype=float)).sample(grid)
    assert probes["wake"]["value"] == pytest.approx(float(sampled.point_data["p"][0]), rel=1e-6)
    assert abs(probes["wake"]["value"]) > 1e-3 * np.abs(fluid.point_data["pressure"]).max()
    structure = meshio.read(folder / "vtk" / "structure_final.vtu")
    corner = int(np.argmin(np.linalg.norm(structure.points - PROBES["corner"]["point"], axis=1)))
    assert np.allclose(structure.points[corner], PROBES["corner"]["point"], atol=1e-9)
    exported = structure.point_data["displacement"][corner]
    assert probes["corner"]["value"] == pytest.approx(exported.tolist(), rel=1e-12, abs=1e-15)
    assert np.linalg.norm(exported) > 0.3 * s["max_displacement"]
    inside = np.linalg.norm(probes["inside"]["value"])
    assert 0 < inside < np.linalg.norm(exported)  # nearer the clamped floor, it moves less
    with open(folder / "history.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == s["iterations"]
    last = rows[-1]
    assert float(last["probe_wake"]) == probes["wake"]["value"]
    assert [float(last[f"probe_corner_{c}"]) for c in "xyz"] == probes["corner"]["value"]
    assert float(rows[0]["probe_corner_x"]) != float(last["probe_corner_x"])  # per iteration, not copied


@pytest.mark.freefem
def test_a_p2_displacement_probe_is_exact_for_the_element(tmp_path):
    """The plate (P2, one structure step): the probe at the tip's corner is the exported vertex
    value, and the evaluation reproduces any quadratic field given at the P2 nodes (the element's
    own space) at points inside tetrahedra."""
    import meshio

    from fsi_cli import coupled3d, pipeline

    from test_3d_structure import plate

    data = plate()
    data["output"] = {"pictures": False}
    tip = [1.0, 0.025, 0.2]
    data["probes"] = {"tip": {"point": tip, "field": "displacement"}}
    s = pipeline.run(case_mod.validate(data), tmp_path / "run").summary
    vtu = meshio.read(tmp_path / "run" / "vtk" / "structure_final.vtu")
    at = int(np.argmin(np.linalg.norm(vtu.points - tip, axis=1)))
    assert s["probes"]["tip"]["value"] == pytest.approx(vtu.point_data["displacement"][at].tolist(), rel=1e-12)
    assert s["probes"]["tip"]["value"][1] < 0  # the plate bends down under its weight
    structure = coupled3d.Structure(tmp_path / "run" / "work")
    assert len(structure.nodes) > len(structure.vertices)  # P2: edge nodes too

    def quadratic(q):
        x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
        return np.stack([1 + x * y - 3 * z * z, x * x + 2 * y * z, 0.5 - x + y * y * 7 + x * z], axis=-1)

    u = quadratic(structure.nodes).reshape(-1)
    rng = np.random.default_rng(0)
    for point in rng.uniform([0, -0.025, 0], [1, 0.025, 0.2], size=(5, 3)):
        assert structure.value_at(u, point) == pytest.approx(quadratic(point), rel=1e-10, abs=1e-12)


def test_a_study_reports_each_component_of_a_3d_probe():
    from fsi_cli import study

    out = study.quantities({"probes": {"a": {"field": "velocity", "point": [0, 0, 0], "value": [1.0, 2.0, 3.0]},
                                       "b": {"field": "pressure", "point": [0, 0, 0], "value": 4.0}}})
    assert (out["probe_a_x"], out["probe_a_y"], out["probe_a_z"], out["probe_b"]) == (1.0, 2.0, 3.0, 4.0)
    two = study.quantities({"probes": {"a": {"field": "velocity", "point": [0, 0], "value": [1.0, 2.0]}}})
    assert (two["probe_a_x"], two["probe_a_y"]) == (1.0, 2.0) and "probe_a_z" not in two


@pytest.mark.freefem
@pytest.mark.parametrize("axis,at", [(0, 0.35), (1, 0.1)])
def test_a_slice_across_the_wind_or_level_with_the_ground_is_drawn(coupled, tmp_path, axis, at):
    """The planes x = 0.35 and y = 0.1 cut the building: drawn with its section, their axes the
    plane's two others (the picture's own check: an image of many colours)."""
    import meshio

    from fsi_cli import coupled3d, fields, pictures3d, protocol

    folder, _ = coupled
    work = folder / "work"
    mesh = fields.read_mesh3(work / protocol.MESH3D_SAVED)
    flow = fields.read_flow3(work / protocol.FLOW3D, mesh.n_vertices)
    structure = coupled3d.Structure(work)
    u = meshio.read(folder / "vtk" / "structure_final.vtu").point_data["displacement"]
    bounds = ((0.0, 1.0), (0.0, 0.5), (0.0, 0.4))
    path = pictures3d.flow_slice(mesh, flow, bounds, axis, at, tmp_path / "slice.png",
                                 structure=(structure.mesh.points, structure.mesh.tetrahedra, u), columns=200)
    _picture_is_drawn(path, min_side=250)
    h, v = pictures3d.PLANE_AXES[axis]
    xs, ys, speed = pictures3d.slice_grid(mesh, flow, bounds, axis, at, columns=50)
    assert (xs[0], xs[-1], ys[0], ys[-1]) == (*bounds[h], *bounds[v])
    assert speed.count() > 0.9 * speed.size  # no hole: the fluid is everywhere on the plane
    assert len(pictures3d.section_segments(structure.mesh.points, structure.mesh.tetrahedra, u, axis, at)) >= 4


@pytest.mark.freefem
@pytest.mark.parametrize("fmt,magic", [("pdf", b"%PDF"), ("svg", b"<?xml")])
def test_the_deformed_structure_in_a_vector_format_holds_the_rendered_image(tmp_path, fmt, magic):
    """VTK renders rasters only: output.picture_format = "pdf" or "svg" gets a page of its own
    holding the image (the plate in a fluid at rest: one structure step, no flow picture)."""
    from fsi_cli import pipeline

    from test_3d_structure import plate

    data = plate()
    data["output"] = {"pictures": True, "picture_format": fmt}
    s = pipeline.run(case_mod.validate(data), tmp_path / "run").summary
    assert s["status"] == "converged"
    assert s["files"][f"deformed_structure_{fmt}"] == f"figures/deformed_structure.{fmt}"
    assert "velocity_slice_" + fmt not in s["files"]
    picture = tmp_path / "run" / s["files"][f"deformed_structure_{fmt}"]
    assert picture.read_bytes().startswith(magic) and picture.stat().st_size > 20_000


@pytest.mark.freefem
def test_a_renderer_that_fails_leaves_the_results_and_says_the_picture_is_missing(tmp_path, monkeypatch):
    from fsi_cli import pictures3d, pipeline

    def no_screen(*args, **kwargs):
        raise RuntimeError("no EGL display")

    monkeypatch.setattr(pictures3d, "deformed_structure", no_screen)
    data = channel_with_building()
    data["output"] = {"pictures": True}
    s = pipeline.run(case_mod.validate(data), tmp_path / "run").summary
    assert s["status"] == "converged"
    assert any("a picture could not be drawn (RuntimeError: no EGL display)" in w for w in s["warnings"])
    assert (tmp_path / "run" / "vtk" / "structure_final.vtu").stat().st_size > 0
    assert "deformed_structure_png" not in s["files"]
