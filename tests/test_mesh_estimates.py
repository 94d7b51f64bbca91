"""Through FreeFem++: `--set` on a hole's mesh size changes the mesh a run builds, and fsi
check's triangle estimate of conforming scenes is within 10 % of the triangles FreeFEM meshes."""

import json
import re

import pytest
from click.testing import CliRunner

from fsi_cli import case as case_mod
from fsi_cli import freefem, templates
from fsi_cli.cli import main
from fsi_cli.resources import cases_dir

CFD1 = cases_dir() / "validation" / "cfd1.toml"
FSI1 = cases_dir() / "validation" / "fsi1.toml"
TALL = cases_dir() / "tall_building.toml"
# the coarse level of tests/test_fsi1.py: a run takes seconds
COARSE = ["geometry.fluid.mesh_size=0.04", "geometry.structure.mesh_size=0.004", "output.pictures=false"]


def meshed_fluid_triangles(case, folder) -> int:
    """The fluid triangles FreeFEM meshes for the case: its mesh script alone."""
    templates.write(templates.render(case), folder)
    ff = freefem.locate()
    freefem.run_script(ff, folder / "mesh.edp", folder, folder / "mesh.log", timeout=120)
    return int(re.search(r"fluid mesh: (\d+) triangles", (folder / "mesh.log").read_text()).group(1))


def test_set_on_a_holes_mesh_size_changes_the_mesh_of_a_run(tmp_path):
    counts = {}
    for h in (0.004, 0.008):
        out = tmp_path / f"h{h}"
        res = CliRunner().invoke(main, ["run", str(CFD1), "--quiet", "--out", str(out),
                                        *(a for s in COARSE for a in ("--set", s)),
                                        "--set", f"geometry.holes.cylinder.mesh_size={h}"])
        assert res.exit_code == 0, res.output
        summary = json.loads((out / "summary.json").read_text())
        counts[h] = summary["mesh"]["fluid_triangles"]
        c = case_mod.with_overrides(case_mod.load(CFD1), **dict(case_mod.parse_assignment(s) for s in COARSE),
                                    **{"geometry.holes.cylinder.mesh_size": h})
        assert counts[h] == pytest.approx(case_mod.estimate(c)["fluid_triangles"], rel=0.10)
    # a cylinder border half as fine: fewer boundary points and a shorter grading
    assert counts[0.008] < 0.9 * counts[0.004]


@pytest.mark.parametrize("path, changes", [
    (FSI1, {"geometry.fluid.mesh_size": 0.04, "geometry.holes.cylinder.mesh_size": 0.004,
            "geometry.structure.mesh_size": 0.004}),
    (FSI1, {"geometry.fluid.mesh_size": 0.03, "geometry.holes.0.mesh_size": 0.003,
            "geometry.structure.mesh_size": 0.006}),
    (TALL, {"effects.indicator": "conforming", "geometry.fluid.mesh_size": 20.0, "geometry.structure.mesh_size": 5.0}),
])
def test_the_estimate_of_a_conforming_scene_is_within_10_percent_of_the_mesh(tmp_path, path, changes):
    c = case_mod.with_overrides(case_mod.load(path), **changes)
    assert c.effects.indicator == "conforming"
    actual = meshed_fluid_triangles(c, tmp_path)
    assert case_mod.estimate(c)["fluid_triangles"] == pytest.approx(actual, rel=0.10)
