"""What a new user meets first (issue 23): every problem of a case at once, the same validation
behind the API as behind the file, --json on every error path, completion of real keys only."""

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from conftest import default_case_dict
from fsi_cli.cli import main


def _misspelt(tmp_path):
    """The quick start's case with two keys misspelt, as a user's sed would leave it."""
    import tomli_w

    data = default_case_dict()
    data["structure"]["youngs_modulus"] = data["structure"].pop("young_modulus")
    data["fluids"] = data.pop("fluid")
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(data))
    return path


def test_every_problem_of_a_case_is_named_unknown_keys_first(tmp_path):
    res = CliRunner().invoke(main, ["check", str(_misspelt(tmp_path))])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert all(line.startswith("fsi: error: ") for line in lines), lines
    # the first line still names a key and the reason: the unknown key with its fix
    assert lines[0].endswith("structure.youngs_modulus: unknown key (did you mean 'young_modulus'?)"), lines
    assert any(line.endswith("fluids: unknown key (did you mean 'fluid'?)") for line in lines[:2]), lines
    assert any(line.endswith("structure.young_modulus: required key is missing") for line in lines), lines
    assert any(line.endswith("fluid: required key is missing") for line in lines), lines
    assert not any("more problem" in line for line in lines)


def test_json_lists_every_problem(tmp_path):
    res = CliRunner().invoke(main, ["check", "--json", str(_misspelt(tmp_path))])
    assert res.exit_code == 2
    error = json.loads(res.stdout)
    keys = [p["key"] for p in error["problems"]]
    assert error["key"] == keys[0] == "structure.youngs_modulus"
    assert set(keys[:2]) == {"structure.youngs_modulus", "fluids"}
    assert {"structure.young_modulus", "fluid"} <= set(keys)
    assert "did you mean 'fluid'" in error["problems"][keys.index("fluids")]["reason"]


def test_the_api_error_holds_every_problem(tmp_path):
    import fsi_cli
    from fsi_cli.errors import CaseError

    with pytest.raises(CaseError) as caught:
        fsi_cli.load_case(_misspelt(tmp_path))
    assert caught.value.key == "structure.youngs_modulus"
    assert len(caught.value.problems) >= 4 and len(str(caught.value).splitlines()) == len(caught.value.problems)


def test_a_thousand_problems_are_bounded(tmp_path):
    from fsi_cli.case import loading, validate
    from fsi_cli.errors import CaseError

    data = default_case_dict()
    data["probes"] = {f"p{i}": {"point": [0.0, 0.0], "field": "pressure", "colour": 1} for i in range(1000)}
    with pytest.raises(CaseError) as caught:
        validate(data)
    problems = caught.value.problems
    assert len(problems) == loading.MAX_PROBLEMS + 1
    assert problems[-1][1] == f"and {1000 - loading.MAX_PROBLEMS} more problems"


# ---------------------------------------------------------------- --json on every error path
@pytest.mark.parametrize("argv, key", [
    (["run", "--json", "--bogus"], "--bogus"),
    (["run", "--bogus", "--json"], "--bogus"),
    (["check", "--json", "--set"], "--set"),
    (["sweep", "--json", "--jobs", "0", "--out", "x", "--vary", "a=1"], "--jobs"),
    (["study", "--json", "--out", "", "--refine", "1"], "--out"),
    (["sweep-eps", "--json", "--out", "x", "--executor", "mpi"], "--executor"),
    (["report", "--format", "json", "--bogus", "x"], "--bogus"),
    (["report", "--format=json"], "folders"),
    (["run", "--json", "no_such_case.toml"], ""),
])
def test_json_error_on_stdout_for_usage_errors(tmp_path, monkeypatch, argv, key):
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(main, argv)
    assert res.exit_code == 2
    error = json.loads(res.stdout)
    assert error["status"] == "error" and error["exit_code"] == 2 and error["key"] == key
    assert error["reason"] and error["problems"][0]["key"] == key
    assert res.stderr.startswith("fsi: error: ")  # the line for a person stays
    assert not any(tmp_path.iterdir())


def test_no_json_unless_asked_or_offered(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for argv in (["run", "--bogus"], ["render", "--json", "--out", "x"], ["report", "--format", "csv", "--bogus"]):
        res = CliRunner().invoke(main, argv)
        assert res.exit_code == 2 and res.stdout == "", argv


# ---------------------------------------------------------------- the API validates as the file does
@pytest.mark.parametrize("key, value, reason", [
    ("young_modulus", "abc", "Input should be a valid number (got 'abc')"),
    ("poisson_ratio", 0.7, "Input should be less than 0.5 (got 0.7)"),
    ("poisson_ratio", 0.49999, "lambda/mu"),  # a cross-check of case/checks.py
    ("density", object(), "not a value a case file can hold"),
])
def test_a_case_changed_through_the_api_is_validated_before_it_runs(tmp_path, key, value, reason):
    import fsi_cli
    from fsi_cli.errors import CaseError

    case = fsi_cli.load_case(fsi_cli_case())
    setattr(case.structure, key, value)
    with pytest.raises(CaseError) as caught:
        fsi_cli.run(case, tmp_path / "run")
    assert caught.value.key == f"structure.{key}" and reason in caught.value.reason, str(caught.value)
    assert not (tmp_path / "run").exists()


def test_a_formula_assigned_through_the_api_meets_the_grammar(tmp_path):
    import fsi_cli
    from fsi_cli.errors import CaseError

    case = fsi_cli.load_case(fsi_cli_case())
    case.fluid.boundary["left"].x = 'exec("ls")'
    with pytest.raises(CaseError) as caught:
        fsi_cli.run(case, tmp_path / "run")
    assert caught.value.key == "fluid.boundary.left.x" and "unknown function 'exec'" in caught.value.reason
    assert not (tmp_path / "run").exists()


def fsi_cli_case():
    from fsi_cli.resources import default_case_path

    return default_case_path()


def test_an_unchanged_case_validates_to_itself_and_a_changed_choice_stays():
    import fsi_cli
    from fsi_cli.case import revalidate

    case = fsi_cli.load_case(Path(__file__).parents[1] / "cases/validation/cantilever.toml")
    assert revalidate(case).model_dump(mode="json") == case.model_dump(mode="json")
    assert case.structure.element == "P2" and "structure.element" in [c.key for c in case.choices]
    case.structure.element = "P1"  # the user's now: not chosen for again
    assert revalidate(case).structure.element == "P1"


def test_dir_lists_the_api():
    import fsi_cli

    assert {"load_case", "run", "resume", "Result", "__version__"} <= set(dir(fsi_cli))


# ---------------------------------------------------------------- shell completion: real keys only
CASES = Path(__file__).parents[1] / "cases"


def _complete(line: str) -> list[str]:
    """What bash is offered for the last word of `line`, through click's completion protocol
    (the script `_FSI_COMPLETE=bash_source fsi` installs sets these variables)."""
    import os
    import subprocess
    import sys

    words = line.split(" ")
    env = {**os.environ, "COMP_WORDS": line, "COMP_CWORD": str(len(words) - 1), "_FSI_COMPLETE": "bash_complete",
           "PYTHONPATH": str(Path(__file__).parents[1])}
    out = subprocess.run([sys.executable, "-c", "from fsi_cli.cli import main; main(prog_name='fsi')"],
                         env=env, capture_output=True, text=True, check=True).stdout
    return [row.split(",", 1)[1] for row in out.splitlines() if row]


def test_a_table_of_named_entries_completes_by_its_names():
    offered = _complete("fsi check --set fluid.boundary.")
    assert "fluid.boundary.type=" not in offered and "fluid.boundary.x=" not in offered
    assert {"fluid.boundary.left.type=", "fluid.boundary.left.x=", "fluid.boundary.top.y="} <= set(offered)
    assert all(key.split(".")[2] in ("left", "right", "bottom", "top") for key in offered)


def test_arrays_and_probes_complete_by_the_case_files_names():
    case = CASES / "validation" / "fsi1.toml"
    holes = _complete(f"fsi check {case} --set geometry.holes.")
    assert "geometry.holes.cylinder.mesh_size=" in holes and "geometry.holes.0.mesh_size=" in holes
    assert not any(k.startswith("geometry.holes.1.") for k in holes)  # the file has one hole
    assert _complete(f"fsi check {case} --set probes.tip.") == ["probes.tip.point=", "probes.tip.field="]
    assert _complete(f"fsi check {case} --set probes.tip.field=") == [
        "probes.tip.field=displacement", "probes.tip.field=velocity", "probes.tip.field=pressure"]
    # the default case has no holes: none are offered
    assert _complete("fsi check --set geometry.holes.") == []


def test_enum_values_complete_for_set_and_vary():
    assert _complete("fsi check --set structure.element=") == ["structure.element=P1", "structure.element=P2"]
    assert _complete("fsi sweep --vary structure.element=P1,") == ["structure.element=P1,P1", "structure.element=P1,P2"]
    assert _complete("fsi study --vary coupling.method=a") == ["coupling.method=aitken"]
    assert _complete("fsi check --set effects.gravity=") == ["effects.gravity=true", "effects.gravity=false"]
    assert _complete("fsi check --set penalization.ep") == ["penalization.epsilon="]


def test_every_offered_key_is_accepted_by_set():
    from fsi_cli import completion
    from fsi_cli.case import paths, schema
    import tomllib

    data = tomllib.loads((CASES / "validation" / "fsi1.toml").read_text())
    for key, _ in completion.leaves(schema.Case, data):
        assert paths.split_key(key) is not None, key


# ---------------------------------------------------------------- fsi report on a shell batch
@pytest.mark.freefem
def test_report_of_a_shell_batch_shows_what_differs_and_the_probes(tmp_path):
    from conftest import make_case

    path = make_case(tmp_path, output__pictures=False, output__vtk_every_iteration=False,
                     probes={"top": {"point": [195.0, 170.0], "field": "displacement"},
                             "wake": {"point": [400.0, 100.0], "field": "pressure"}})
    batch = tmp_path / "batch"
    for e in ("2.3e8", "4.6e8"):  # what `for E in ...; do fsi run --set ...; done` leaves
        res = CliRunner().invoke(main, ["run", str(path), "--out", str(batch / f"E_{e}"), "--quiet",
                                        "--set", f"structure.young_modulus={e}"])
        assert res.exit_code == 0, res.output
    (batch / "E_index.json").write_text("{}")  # what the glob batch/E_* matches too
    res = CliRunner().invoke(main, ["report", "--format", "json", *sorted(str(p) for p in batch.glob("E_*"))])
    assert res.exit_code == 0, res.output
    assert "E_index.json: left out: not a folder" in res.stderr
    table = json.loads(res.stdout)
    columns = table["columns"]
    assert "structure.young_modulus" in columns and "output.folder" not in columns
    assert columns.index("structure.young_modulus") < columns.index("status")
    assert {"probe_top_x", "probe_top_y", "probe_wake"} <= set(columns)
    assert "case.name" not in columns and "geometry.fluid.mesh_size" not in columns  # the same in both runs
    rows = table["rows"]
    assert [r["structure.young_modulus"] for r in rows] == [2.3e8, 4.6e8]
    # twice as stiff, about half the deflection: the probe columns hold each run's own value
    assert rows[0]["probe_top_x"] > 0 and 1.8 < rows[0]["probe_top_x"] / rows[1]["probe_top_x"] < 2.2
    assert all(isinstance(r["probe_wake"], float) for r in rows)


def test_report_with_nothing_but_files_is_refused(tmp_path):
    (tmp_path / "a.json").write_text("{}")
    res = CliRunner().invoke(main, ["report", str(tmp_path / "a.json")])
    assert res.exit_code == 2 and "none of them is a folder" in res.stderr


def test_every_command_says_its_exit_codes():
    from fsi_cli.errors import EXIT_MEANINGS

    for name in [None, *main.commands]:
        res = CliRunner().invoke(main, ([name] if name else []) + ["--help"])
        assert res.exit_code == 0
        codes = res.output.split("Exit codes:")[1].split()
        listed = {int(w) for w in codes if w.isdigit() and int(w) in EXIT_MEANINGS}
        assert {0, 1, 2} <= listed, name
    report_help = CliRunner().invoke(main, ["report", "--help"]).output
    assert "3    a listed run did not converge" in report_help


# ---------------------------------------------------------------- ./dev.sh reinstalls only what changed
def _dev_sh(root: Path, venv: Path) -> str:
    import os
    import subprocess

    proc = subprocess.run(["bash", str(root / "dev.sh"), "fsi", "--version"], capture_output=True, text=True,
                          env={**os.environ, "FSI_VENV": str(venv)})
    assert proc.returncode == 0, proc.stderr
    return proc.stderr


def test_dev_sh_installs_again_only_when_the_sources_changed(tmp_path):
    """dev.sh's own logic, on a copy of the sources, with a venv whose python records what pip is
    asked to do (the real install is what every `./dev.sh test` does first)."""
    import shutil

    repo = Path(__file__).parents[1]
    root = tmp_path / "src"
    root.mkdir()
    shutil.copy(repo / "dev.sh", root)
    shutil.copy(repo / "pyproject.toml", root)
    for folder in ("fsi_cli", "templates", "cases"):
        shutil.copytree(repo / folder, root / folder, ignore=shutil.ignore_patterns("__pycache__"))
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    log = tmp_path / "pip-calls"
    (venv / "bin" / "python").write_text(f'#!/bin/sh\n[ "$2" = pip ] && echo "$*" >>{log}\nexit 0\n')
    (venv / "bin" / "fsi").write_text("#!/bin/sh\nexit 0\n")
    for name in ("python", "fsi"):
        (venv / "bin" / name).chmod(0o755)

    def installs() -> int:
        return len(log.read_text().splitlines()) if log.exists() else 0

    assert "installing fsi" in _dev_sh(root, venv) and installs() == 1
    assert "is current" in _dev_sh(root, venv) and installs() == 1
    (root / "fsi_cli" / "report.py").write_text((root / "fsi_cli" / "report.py").read_text() + "\n# changed\n")
    assert "installing fsi" in _dev_sh(root, venv) and installs() == 2
    assert "is current" in _dev_sh(root, venv) and installs() == 2
    (root / "templates" / "new.edp.j2").write_text("")  # a new file counts
    assert "installing fsi" in _dev_sh(root, venv) and installs() == 3
    (root / "pyproject.toml").write_text((root / "pyproject.toml").read_text() + "\n")
    assert "installing fsi" in _dev_sh(root, venv) and installs() == 4


# ---------------------------------------------------------------- fsi clean
@pytest.mark.freefem
def test_clean_removes_fsi_entries_of_a_real_run_only(tmp_path):
    from conftest import make_case

    path = make_case(tmp_path, output__vtk_every_iteration=False)
    run, alone = tmp_path / "run", tmp_path / "alone"
    for folder in (run, alone):
        assert CliRunner().invoke(main, ["run", str(path), "--out", str(folder), "--quiet"]).exit_code == 0
    (run / "notes.txt").write_text("mine")
    (run / "plots").mkdir()
    before = sorted(p.name for p in run.iterdir())
    res = CliRunner().invoke(main, ["clean", "--dry-run", str(run)])
    assert res.exit_code == 0 and sorted(p.name for p in run.iterdir()) == before  # nothing removed
    listed = {Path(line).name for line in res.stdout.splitlines()}
    assert {"run.json", "summary.json", "history.csv", "work", "vtk", "figures", "logs", "scripts"} <= listed
    assert not listed & {"notes.txt", "plots"}
    res = CliRunner().invoke(main, ["clean", str(run), str(alone)])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in run.iterdir()) == ["notes.txt", "plots"]
    assert not alone.exists()  # nothing of the user's was in it
    assert "the folder kept" in res.stderr and "the folder removed" in res.stderr


def _fake_run(folder: Path) -> Path:
    (folder / "work").mkdir(parents=True)
    (folder / "run.json").write_text(json.dumps({"fsi_run": 1, "fsi_version": "0.1.0", "case": {}}))
    (folder / "summary.json").write_text("{}")
    return folder


def test_clean_refuses_what_force_refuses_and_removes_nothing(tmp_path):
    from fsi_cli import runlock

    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "summary.json").write_text("{}")  # no run.json of fsi's
    good = _fake_run(tmp_path / "good")
    res = CliRunner().invoke(main, ["clean", str(good), str(mine)])
    assert res.exit_code == 2 and "is not an fsi run folder" in res.stderr
    assert (good / "run.json").exists() and (mine / "summary.json").exists()  # checked all before removing any

    linked = _fake_run(tmp_path / "linked")
    (linked / "vtk").symlink_to(tmp_path / "mine")
    res = CliRunner().invoke(main, ["clean", str(linked)])
    assert res.exit_code == 2 and "is a symbolic link" in res.stderr and (mine / "summary.json").exists()

    planted = _fake_run(tmp_path / "planted")
    (planted / "work" / "freefem++.pref").write_text("")
    res = CliRunner().invoke(main, ["clean", str(planted)])
    assert res.exit_code == 2 and "was not written by fsi" in res.stderr

    with runlock.hold(good / "run.lock", "test"):
        res = CliRunner().invoke(main, ["clean", "--dry-run", str(good)])
        assert res.exit_code == 2 and "is in use by" in res.stderr
        res = CliRunner().invoke(main, ["clean", str(good)])
        assert res.exit_code == 2 and (good / "summary.json").exists()
    res = CliRunner().invoke(main, ["clean", "--json", str(good)])
    assert res.exit_code == 2 and res.stdout == ""  # clean has no --json
