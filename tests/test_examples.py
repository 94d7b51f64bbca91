"""Each case under cases/ is a regression test: it runs and a number from it is checked."""

import pytest
from click.testing import CliRunner

from fsi_cli import case as case_mod
from fsi_cli import pipeline, sweep
from fsi_cli.cli import main
from fsi_cli.resources import cases_dir

ALL_CASES = sorted(p.relative_to(cases_dir()).as_posix() for p in cases_dir().rglob("*.toml"))


@pytest.mark.parametrize("name", ALL_CASES)
def test_every_case_file_validates(name):
    case_mod.load(cases_dir() / name)


def test_tall_building_at_the_papers_resolution(tmp_path):
    # paper, section 8: 2 iterations, max displacement 0.12 m; NOTES.md (uniform mesh): 0.103 m
    c = case_mod.load(cases_dir() / "tall_building.toml")
    s = pipeline.run(c, tmp_path / "run").summary
    assert s["converged"] and s["iterations"] <= 3
    assert 0.09 <= s["max_displacement"] <= 0.13
    assert 15_000 <= s["mesh"]["fluid_triangles"] <= 19_000
    assert s["mesh"]["structure_triangles"] == 192 and s["mesh"]["structure_vertices"] == 125


def test_tall_building_table_1_ratio_is_constant(tmp_path):
    # paper, Table 1: ||v||/eps nearly constant for eps = 1e-3, 5e-4, 1e-4
    c = case_mod.with_overrides(case_mod.load(cases_dir() / "tall_building.toml"),
                                **{"output.pictures": False, "output.vtk_every_iteration": False})
    result = sweep.sweep_eps(c, [1e-3, 5e-4, 1e-4], tmp_path / "sweep", jobs=2)
    ratios = [r["ratio"] for r in result.rows]
    assert all(r["converged"] for r in result.rows)
    assert (max(ratios) - min(ratios)) / min(ratios) < 0.10
    assert 1.0 < ratios[0] < 20.0


def test_default_case_runs_with_no_argument(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(main, ["run", "--quiet"])
    assert res.exit_code == 0, res.output
    assert "converged in" in res.stdout and "fsi-results/tall_building" in res.stdout
    assert (tmp_path / "fsi-results" / "tall_building" / "summary.json").is_file()


def test_soft_building_aitken_needs_at_most_half_the_plain_iterations(tmp_path):
    # NOTES.md: the plain iteration needs 12 iterations at tol 0.01 on this stress case
    c = case_mod.with_overrides(case_mod.load(cases_dir() / "hard" / "soft_building.toml"),
                                **{"output.pictures": False, "output.vtk_every_iteration": False})
    aitken = pipeline.run(c, tmp_path / "aitken").summary
    plain = pipeline.run(case_mod.with_overrides(c, **{"coupling.method": "none"}), tmp_path / "plain").summary
    assert plain["converged"] and aitken["converged"]
    assert aitken["iterations"] <= 6
    assert aitken["iterations"] <= plain["iterations"] / 2
    assert aitken["max_displacement"] == pytest.approx(plain["max_displacement"], rel=1e-3)
