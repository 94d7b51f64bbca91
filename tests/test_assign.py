"""--set and --vary through arrays of tables (geometry.holes by name or index): the key grammar,
the resulting case, the errors, sweep point names and shell completion; and the grading model
of the triangle estimate on geometry alone."""

import math
import re
from pathlib import Path

import pytest
import tomli_w
from click.testing import CliRunner
from conftest import relative_folder

from fsi_cli import case as case_mod
from fsi_cli import sweep as sweep_mod
from fsi_cli.case import grading, paths
from conftest import complete
from fsi_cli.cli import main
from fsi_cli.errors import EXIT_BAD_INPUT, CaseError
from fsi_cli.resources import cases_dir

FSI1 = cases_dir() / "validation" / "fsi1.toml"


def two_holes(tmp_path: Path) -> Path:
    """The FSI1 channel without the flap, with a second, polygonal hole downstream."""
    import tomllib

    data = tomllib.loads(FSI1.read_text())
    data.pop("structure"), data["geometry"].pop("structure"), data.pop("probes"), data.pop("coupling")
    data["case"].pop("references")
    data["effects"]["indicator"] = "p0"
    data["geometry"]["holes"].append({"name": "plate", "shape": "polygon", "mesh_size": 0.01,
                                      "points": [[1.0, 0.15], [1.1, 0.15], [1.1, 0.25], [1.0, 0.25]]})
    data["output"] = {"folder": relative_folder(tmp_path / "run") or "run"}
    path = tmp_path / "two.toml"
    path.write_text(tomli_w.dumps(data))
    return path


@pytest.mark.parametrize("key, parts", [
    ("geometry.holes.cylinder.mesh_size", ["geometry", "holes", "cylinder", "mesh_size"]),
    ("geometry.holes.0.mesh_size", ["geometry", "holes", 0, "mesh_size"]),
    ("geometry.holes[12].mesh_size", ["geometry", "holes", 12, "mesh_size"]),
    ("geometry.holes[0]", ["geometry", "holes", 0]),
    ("penalization.epsilon", ["penalization", "epsilon"]),
])
def test_key_paths_name_an_arrays_entry_by_name_or_index(key, parts):
    assert paths.split_key(key) == parts


@pytest.mark.parametrize("key", ["0.holes", "geometry..holes", "geometry.holes[x].a", "geometry.holes[0]x.a",
                                 "geometry.holes.[0]", "geometry.holes[-1].a", "geometry.holes.-1.a", "a[0",
                                 "geometry.holes.1e3.a", "../x"])
def test_other_key_paths_are_refused(key):
    assert paths.split_key(key) is None
    with pytest.raises(CaseError, match="not a dotted key path"):
        case_mod.parse_assignment(f"{key}=1")


def test_set_by_name_index_or_brackets_gives_the_same_case(tmp_path):
    c = case_mod.load(two_holes(tmp_path))
    cases = [case_mod.with_overrides(c, **{k: 0.02}) for k in
             ("geometry.holes.plate.mesh_size", "geometry.holes.1.mesh_size", "geometry.holes[1].mesh_size")]
    assert all(x == cases[0] for x in cases)
    assert cases[0].geometry.holes[1].mesh_size == 0.02
    assert cases[0].geometry.holes[0] == c.geometry.holes[0]  # the other hole is left as it was
    # a whole entry, as an inline table, and the CLI's parser on the way
    key, value = case_mod.parse_assignment('geometry.holes[0]={name = "cyl", center = [0.2, 0.2], radius = 0.04, '
                                           'mesh_size = 0.005}')
    whole = case_mod.with_overrides(c, **{key: value})
    assert whole.geometry.holes[0].name == "cyl" and whole.geometry.holes[0].radius == 0.04


@pytest.mark.parametrize("key, message", [
    ("geometry.holes.cyl.mesh_size", "--set: geometry.holes.cyl.mesh_size: geometry.holes has no entry named 'cyl' "
                                     "(names: cylinder, plate; or an index 0 to 1)"),
    ("geometry.holes.2.mesh_size", "--set: geometry.holes.2.mesh_size: geometry.holes has 2 entries: index 2 is out "
                                   "of range (0 to 1; names: cylinder, plate)"),
    ("geometry.fluid.0", "--set: geometry.fluid.0: geometry.fluid is not an array of tables: 0 cannot index it"),
    ("geometry.holes.plate.mesh_sise", "--set: geometry.holes.1.mesh_sise: unknown key (did you mean 'mesh_size'?)"),
])
def test_unknown_entries_are_one_line_errors_naming_the_key_and_the_names(tmp_path, key, message):
    c = case_mod.load(two_holes(tmp_path))
    with pytest.raises(CaseError) as exc:
        case_mod.with_overrides(c, **{key: 0.01})
    assert str(exc.value) == message


def test_an_entry_is_validated_like_the_file(tmp_path):
    c = case_mod.load(two_holes(tmp_path))
    with pytest.raises(CaseError, match=r"^--set: geometry.holes.1.mesh_size: Input should be greater than 0"):
        case_mod.with_overrides(c, **{"geometry.holes.plate.mesh_size": -0.01})
    with pytest.raises(CaseError, match=r"^--set: geometry.holes.0.name: "):
        case_mod.with_overrides(c, **{"geometry.holes.cylinder.name": "a b"})
    # the cross-checks too: two holes of one name, a hole outside the box
    with pytest.raises(CaseError, match="^--set: geometry.holes"):
        case_mod.with_overrides(c, **{"geometry.holes.plate.name": "cylinder"})
    with pytest.raises(CaseError, match="^--set: geometry.holes"):
        case_mod.with_overrides(c, **{"geometry.holes.cylinder.center": [5.0, 0.2]})


def test_cli_set_into_an_array_changes_the_checked_case_or_exits_2_with_one_line(tmp_path):
    import json

    path = two_holes(tmp_path)
    res = CliRunner().invoke(main, ["check", str(path), "--json", "--set", "geometry.holes.plate.mesh_size=0.02",
                                    "--set", "geometry.holes[0].radius=0.04"])
    assert res.exit_code == 0, res.output
    holes = json.loads(res.output)["case"]["geometry"]["holes"]
    assert holes[1]["mesh_size"] == 0.02 and holes[0]["radius"] == 0.04
    for cmd in (["check"], ["render", "--out", str(tmp_path / "scripts")], ["run"]):
        res = CliRunner().invoke(main, [*cmd, str(path), "--set", "geometry.holes.disc.mesh_size=0.02"])
        assert res.exit_code == EXIT_BAD_INPUT
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and "--set: geometry.holes.disc.mesh_size" in lines[0] and "cylinder, plate" in lines[0]
    assert not (tmp_path / "scripts").exists() and not (tmp_path / "run").exists()


def test_sweep_points_through_an_array_are_named_safely_and_read_like_the_file(tmp_path):
    c = case_mod.load(two_holes(tmp_path))
    grid = [sweep_mod.parse_grid_vary("geometry.holes.plate.mesh_size=0.02,0.01"),
            sweep_mod.parse_grid_vary("geometry.holes[0].mesh_size=0.004,0.008")]
    points = sweep_mod.grid_points(c, grid, tmp_path / "sweep")
    assert [p.case.geometry.holes[1].mesh_size for p in points] == [0.02, 0.02, 0.01, 0.01]
    assert [p.case.geometry.holes[0].mesh_size for p in points] == [0.004, 0.008, 0.004, 0.008]
    names = [p.folder.name for p in points]
    assert len(set(names)) == 4 and all(re.fullmatch(r"[A-Za-z0-9._=+-]+", n) and len(n) <= 120 for n in names)
    # 1 and 1.0 are one mesh size once read, under an entry's key as under a table's
    with pytest.raises(CaseError, match="are the same value once read"):
        sweep_mod.grid_points(c, [sweep_mod.parse_grid_vary("geometry.holes.plate.mesh_size=1,1.0")], tmp_path / "s")
    with pytest.raises(CaseError, match="no entry named 'disc'"):
        sweep_mod.grid_points(c, [sweep_mod.parse_grid_vary("geometry.holes.disc.mesh_size=1,2")], tmp_path / "s")


def test_study_varies_an_entry_of_an_array(tmp_path):
    from fsi_cli import study

    c = case_mod.load(two_holes(tmp_path))
    knob = study.parse_vary("geometry.holes.plate.mesh_size=0.02,0.01")
    assert [study.level_case(c, knob, v).geometry.holes[1].mesh_size for v in knob.values] == [0.02, 0.01]


def test_completion_offers_array_entries_by_index_and_by_the_files_names(tmp_path):
    keys = complete("run", str(two_holes(tmp_path)), "--set", "geometry.holes.")
    assert {"geometry.holes.0.mesh_size=", "geometry.holes.cylinder.mesh_size=", "geometry.holes.plate.radius="} <= set(keys)
    assert "geometry.holes.mesh_size=" not in keys  # not a key: an entry must be named
    assert all(case_mod.parse_assignment(k + "1") for k in keys)  # every offered key parses
    # a case "file" that is a FIFO is not read (it would block the shell): its holes are unknown,
    # and none is offered (completion offers only keys the case has)
    import os

    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    keys = complete("run", str(fifo), "--set", "geometry.holes.")
    assert keys == []


def _strip(hf, hc, d, n=10_000):
    """The integral of 1/h^2 - 1/hc^2 across a strip of width d where h grows linearly from hf to hc."""
    return sum(1 / (hf + (hc - hf) * (i + 0.5) / n) ** 2 - 1 / hc**2 for i in range(n)) * d / n


def _wedge(hf, hc, d, n=10_000):
    """The same over a unit angle of a wedge of radius d (the integrand times the radius)."""
    return sum((i + 0.5) / n * d * (1 / (hf + (hc - hf) * (i + 0.5) / n) ** 2 - 1 / hc**2) for i in range(n)) * d / n


def test_a_fine_border_adds_the_linear_grading_out_to_the_box():
    # a border of size hf whose size grows linearly to hc: the integral of 1/(k h^2) over the
    # graded region, less the box's own 1/(k hc^2)
    hf, hc = 0.01, 0.05
    # a square hole, centred in a box: four strips and four quarter wedges, each out to REACH times
    # the radius of the largest empty circle tangent there, at most to the box
    loop = grading.polygon([(0.4, 0.4), (0.6, 0.4), (0.6, 0.6), (0.4, 0.6)], hf)
    gap = 0.4
    side = min(gap, grading.REACH * gap / 2)  # the circle touches the side the border faces
    corner = min(gap * math.sqrt(2), grading.REACH * gap / (1 + 1 / math.sqrt(2)))  # and both sides at a corner
    expected = (4 * 0.2 * _strip(hf, hc, side) + 2 * math.pi * _wedge(hf, hc, corner)) / grading.K
    assert grading.extra_triangles(loop, hc, (0.0, 1.0, 0.0, 1.0)) == pytest.approx(expected, rel=1e-6)
    # clockwise points are the same border
    assert grading.extra_triangles(grading.polygon([p for p, _ in loop][::-1], hf), hc, (0.0, 1.0, 0.0, 1.0)) == \
        pytest.approx(expected, rel=1e-6)
    # a border as coarse as the box adds nothing
    assert grading.extra_triangles(grading.polygon([p for p, _ in loop], hc), hc, (0.0, 1.0, 0.0, 1.0)) == 0


def test_the_estimate_grows_with_a_finer_hole():
    # how close the estimate is to the mesh FreeFEM builds (the flap's border merged with its
    # cylinder's): tests/test_mesh_estimates.py, through FreeFem++
    c = case_mod.load(FSI1)
    finer = case_mod.with_overrides(c, **{"geometry.holes.cylinder.mesh_size": 0.001})
    assert case_mod.estimate(finer)["fluid_triangles"] > case_mod.estimate(c)["fluid_triangles"]
