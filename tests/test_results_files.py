"""Results files read back are input: bounded, regular-file-only reads (files.read_bytes); what
`fsi report` believes of a batch's index; text escaped for CSV, Markdown and the terminal
(issue #19, items 4, 5 and 6). Synthetic folders: no FreeFem++ here."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fsi_cli import files, output, report, runlock
from fsi_cli.errors import CaseError
from fsi_cli.escaping import csv_cell, markdown_cell

ENDED = 60  # seconds: only to turn a hang of the old code into a failure, never a measure


# ------------------------------------------------------------------ bounded reads
@pytest.mark.parametrize("plant, reason", [
    (lambda p: os.mkfifo(p), "is a FIFO, not a regular file"),
    (lambda p: p.symlink_to("/dev/zero"), "is a symbolic link"),
    (lambda p: p.symlink_to(p.parent / "real.json"), "is a symbolic link"),
    (lambda p: p.mkdir(), "is a folder, not a regular file"),
    (lambda p: p.write_bytes(b" " * (files.JSON_LIMIT + 1)), f"(limit {files.JSON_LIMIT:,})"),
], ids=["fifo", "dev-zero-link", "link", "folder", "oversized"])
def test_a_results_file_that_is_not_a_small_regular_file_is_refused_at_once(tmp_path, plant, reason):
    (tmp_path / "real.json").write_text("{}")
    path = tmp_path / "summary.json"
    plant(path)
    with pytest.raises(OSError) as caught:
        files.read_json(path)
    assert reason in str(caught.value)


def test_a_bounded_read_returns_the_file(tmp_path):
    path = tmp_path / "a.json"
    path.write_text('{"status": "converged"}')
    assert files.read_json(path) == {"status": "converged"}
    assert files.read_bytes(path, limit=len(path.read_bytes())) == path.read_bytes()
    with pytest.raises(files.NotAResultsFile):
        files.read_bytes(path, limit=3)


# ------------------------------------------------------------------ what report believes
CASE = {"penalization": {"epsilon": 1e-3}, "case": {"name": "t"}}


def summary(status="converged", case=CASE, **more):
    return {"status": status, "iterations": 3, "max_displacement": 0.1, "v_structure_l2": 1e-3,
            "forces": {"structure": {"drag": 10.0, "lift": 1.0}}, "mesh": {"fluid_triangles": 1000},
            "seconds": 1.5, "case": case, **more}


def write_run(folder: Path, status="converged", case=CASE, mark=True, summary_too=True, **more):
    folder.mkdir(parents=True)
    if mark:
        (folder / "run.json").write_text(json.dumps({"fsi_run": 1, "fsi_version": "0.1.0", "case": case}))
    if summary_too:
        (folder / "summary.json").write_text(json.dumps(summary(status, case, **more)))
    return folder


def write_manifest(sweep: Path, *entries):
    sweep.mkdir(parents=True, exist_ok=True)
    (sweep / "manifest.json").write_text(json.dumps({"points": [
        {"folder": folder, "label": folder, "params": params, "status": status} for folder, params, status in entries]}))


def _statuses(rows):
    return {Path(r["folder"]).name: r["status"] for r in rows}


def test_report_reads_no_folder_outside_the_sweep(tmp_path):
    sweep = tmp_path / "sweep"
    write_run(sweep / "p1")
    outside = write_run(tmp_path / "secret", status="not_converged")
    (sweep / "link").symlink_to(outside)
    (sweep / "sub").mkdir(parents=True)
    (sweep / "sub" / "up").symlink_to(outside)
    write_manifest(sweep, ("p1", {}, "converged"), ("../secret", {}, "converged"), (str(outside), {}, "converged"),
                   ("link", {}, "converged"), ("sub/up", {}, "converged"), ("p1/../../secret", {}, "converged"))
    assert [Path(r["folder"]) for r in report.rows_of(sweep)] == [sweep / "p1"]
    notes = []
    report.rows_of(sweep, notes)
    assert len(notes) == 5 and all("left out" in n for n in notes)
    assert any("symbolic link" in n for n in notes)


def test_a_forged_index_row_is_left_out_and_results_come_from_the_point(tmp_path):
    sweep = tmp_path / "sweep"
    write_run(sweep / "p1")  # ran with epsilon 1e-3
    write_run(sweep / "p2", status="not_converged")
    write_run(sweep / "stranger", mark=False)  # a summary.json fsi's mark does not vouch for
    write_run(sweep / "swapped", case={"penalization": {"epsilon": 1e-3}})
    (sweep / "swapped" / "summary.json").write_text(json.dumps(summary(case={"penalization": {"epsilon": 5.0}})))
    write_manifest(sweep, ("p1", {"penalization.epsilon": 1e-9}, "converged"),
                   ("p2", {"penalization.epsilon": 1e-3}, "converged"),
                   ("stranger", {}, "converged"), ("swapped", {}, "converged"))
    notes = []
    rows = report.rows_of(sweep, notes)
    # p2's index says converged; its own summary says not
    assert _statuses(rows) == {"p2": "not_converged"} and rows[0]["converged"] is False
    assert len(notes) == 3
    assert "the index says penalization.epsilon = 1e-09, its run.json says 0.001" in notes[0]
    assert "no run.json written by fsi" in notes[1] and "not the summary of the case" in notes[2]


def test_a_point_that_never_ran_is_not_shown_converged(tmp_path):
    sweep = tmp_path / "sweep"
    write_manifest(sweep, ("never", {"penalization.epsilon": 1e-3}, "converged"))
    rows = report.rows_of(sweep)
    assert rows[0]["status"] == "not_run" and rows[0]["converged"] is False


def test_a_sweep_eps_and_a_study_index_are_checked_too(tmp_path):
    eps = tmp_path / "eps"
    write_run(eps / "eps_0.001")
    outside = write_run(tmp_path / "outside")
    eps.joinpath("sweep.json").write_text(json.dumps({"rows": [
        {"folder": "eps_0.001", "penalization.epsilon": 1e-3, "status": "converged"},
        {"folder": "eps_0.001", "penalization.epsilon": 7.0, "status": "converged"},
        {"folder": str(outside), "penalization.epsilon": 1e-3, "status": "converged"}]}))
    notes = []
    assert [r["point"] for r in report.rows_of(eps, notes)] == ["penalization.epsilon=0.001"] and len(notes) == 2
    study = tmp_path / "study"
    write_run(study / "penalization_epsilon" / "level0_0.001")
    study.joinpath("study.json").write_text(json.dumps({"rows": [
        {"folder": "penalization_epsilon/level0_0.001", "knob": "penalization.epsilon", "level": 0, "value": 1e-3},
        {"folder": "../outside", "knob": "penalization.epsilon", "level": 1, "value": 1e-3}]}))
    notes = []
    assert len(report.rows_of(study, notes)) == 1 and len(notes) == 1


def test_a_run_in_progress_is_a_running_row_not_a_failed_report(tmp_path):
    started = write_run(tmp_path / "started", summary_too=False)  # run.json written, no summary yet
    resuming = write_run(tmp_path / "resuming", status="interrupted")
    finished = write_run(tmp_path / "finished")
    with runlock.hold(resuming / "run.lock", "test"):
        rows, _ = report.collect([started, resuming, finished])
        assert _statuses(rows) == {"started": "running", "resuming": "running", "finished": "converged"}
        assert runlock.is_held(resuming / "run.lock")
        # the report only looked: the run holding the lock keeps it, nobody else can take it
        with pytest.raises(CaseError, match="in use by another fsi process"):
            with runlock.hold(resuming / "run.lock", "other"):
                pass
    assert not runlock.is_held(resuming / "run.lock")
    assert _statuses(report.rows_of(resuming)) == {"resuming": "interrupted"}


def _report(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fsi_cli", "report", *map(str, args)], capture_output=True,
                          text=True, timeout=ENDED)


@pytest.mark.parametrize("plant", [lambda p: os.mkfifo(p), lambda p: p.symlink_to("/dev/zero")],
                         ids=["fifo", "dev-zero"])
def test_report_of_a_planted_summary_answers_instead_of_hanging(tmp_path, plant):
    run = write_run(tmp_path / "run", summary_too=False)
    plant(run / "summary.json")
    res = _report(run)
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and "summary.json" in res.stderr
    sweep = tmp_path / "sweep"
    write_run(sweep / "good")
    write_run(sweep / "bad", summary_too=False)
    plant(sweep / "bad" / "summary.json")
    write_manifest(sweep, ("good", {}, "converged"), ("bad", {}, "converged"))
    res = _report(sweep, "--format", "json")
    assert res.returncode == 0, res.stderr
    assert [Path(r["folder"]).name for r in json.loads(res.stdout)["rows"]] == ["good"]
    assert "fsi: warning: report: " in res.stderr and "bad/summary.json" in res.stderr


# ------------------------------------------------------------------ escaping
@pytest.mark.parametrize("value, cell", [
    ("=HYPERLINK(\"http://x\",\"y\")", "'=HYPERLINK(\"http://x\",\"y\")"),
    ("+1+cmd|' /C calc'!A0", "'+1+cmd|' /C calc'!A0"),
    ("-2+3", "'-2+3"),
    ("@SUM(A1:A9)", "'@SUM(A1:A9)"),
    ("\tx", "'\tx"),
    (-1.5e-3, "-0.0015"),
    ("-1.5e-3", "-1.5e-3"),  # a number written as text stays a number
    (-7, "-7"),
    (True, "true"),
    (None, ""),
    ("tall_building", "tall_building"),
])
def test_csv_cells_are_never_formulas_and_numbers_stay_numbers(value, cell):
    assert csv_cell(value) == cell


def test_every_csv_fsi_writes_escapes_formula_cells(tmp_path):
    path = tmp_path / "sweep.csv"
    output.write_csv(path, [{"title": "=1+1", "fluid.boundary.left.x": "-100*y", "drag": -1.5e-3}])
    assert path.read_text().splitlines()[1] == "'=1+1,'-100*y,-0.0015"


def test_report_tables_escape_pipes_newlines_formulas_and_terminal_sequences(tmp_path):
    rows = [{"folder": "a|b\nc", "kind": "run", "point": "=cmd()", "status": "\x1b]0;owned\x07\x1b[2J",
             "drag": -2.5, "converged": False}]
    columns = ["folder", "kind", "point", "status", "drag", "converged"]
    md = report.render(rows, columns, "markdown")
    assert md.splitlines()[2] == "| a\\|b\\nc | run | =cmd() | \\x1b]0;owned\\x07\\x1b[2J | -2.5 | false |"
    csv_text = report.render(rows, columns, "csv")
    assert "\x1b" not in csv_text and "\n" not in csv_text.splitlines()[1]
    assert csv_text.splitlines()[1] == "a|b\\nc,run,'=cmd(),\\x1b]0;owned\\x07\\x1b[2J,-2.5,false"
    assert markdown_cell("x|y") == "x\\|y"


def test_report_prints_a_tampered_summary_escaped(tmp_path):
    run = write_run(tmp_path / "run", status="\x1b[31mconverged\x1b[0m")
    res = _report(run, "--format", "markdown")
    assert res.returncode == 3, res.stderr
    assert "\x1b" not in res.stdout and "\\x1b[31mconverged\\x1b[0m" in res.stdout


# a link to the outside stands for one to /dev/zero, which the old code copied until the disk was full
@pytest.mark.parametrize("plant", [lambda p: os.mkfifo(p), lambda p: p.symlink_to(p.parents[3] / "secret")],
                         ids=["fifo", "link"])
def test_a_planted_file_in_a_shared_mesh_cache_is_not_copied(tmp_path, plant):
    (tmp_path / "secret").write_text("not the cache's")
    from fsi_cli import mesh_cache

    entry = tmp_path / "cache" / "k"
    (entry / "work").mkdir(parents=True)
    (entry / "complete").write_text("")
    (entry / "mesh.log").write_text("meshed\n")
    plant(entry / "work" / "fluid.msh")
    work = tmp_path / "work"
    work.mkdir()
    # the point runs its own mesh step instead, which rewrites every file
    assert mesh_cache.restore(tmp_path / "cache", "k", work, tmp_path / "mesh.log") is False
    assert not (work / "fluid.msh").exists()


# ------------------------------------------------------------------ as another user
TEST_USER = "fsi-report-test"


@pytest.fixture(scope="module")
def other_user():
    """(uid, gid) of an unprivileged user, created here when the tests run as root; the current
    user when they do not (then every file is already someone else's to read)."""
    if os.geteuid() != 0:
        return None
    import pwd

    try:
        entry = pwd.getpwnam(TEST_USER)
    except KeyError:
        subprocess.run(["useradd", "--system", "--no-create-home", "--shell", "/usr/sbin/nologin", TEST_USER],
                       check=True, capture_output=True)
        entry = pwd.getpwnam(TEST_USER)
    return entry.pw_uid, entry.pw_gid


def _report_as(user, *args) -> subprocess.CompletedProcess:
    """`fsi report` as `user` (None: as this process's user). The venv's interpreter may live where
    another user cannot reach it (pyenv under /root): the system's Python 3.11 then runs the same
    packages, found through PYTHONPATH."""
    python, env = sys.executable, {**os.environ, "HOME": "/tmp"}
    extra = {}
    if user is not None:
        import site
        import sysconfig

        python = f"/usr/bin/python{sys.version_info.major}.{sys.version_info.minor}"
        env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).resolve().parent.parent),
                                             sysconfig.get_paths()["purelib"], *site.getsitepackages()])
        extra = {"user": user[0], "group": user[1], "extra_groups": []}
    return subprocess.run([python, "-m", "fsi_cli", "report", *map(str, args)], capture_output=True,
                          text=True, timeout=ENDED, env=env, cwd="/", **extra)


def test_another_users_report_sees_a_held_lock_and_skips_what_it_cannot_read(other_user):
    import tempfile

    base = Path(tempfile.mkdtemp(prefix="fsi-report-"))
    try:
        base.chmod(0o755)
        running = write_run(base / "running", status="interrupted")  # a resume holds it now
        sweep = base / "sweep"
        write_run(sweep / "open")
        write_run(sweep / "closed")
        write_manifest(sweep, ("open", {}, "converged"), ("closed", {}, "converged"))
        for path in [base, *base.rglob("*")]:
            path.chmod(0o755 if path.is_dir() else 0o644)
        (sweep / "closed" / "summary.json").chmod(0o600)
        with runlock.hold(running / "run.lock", "test"):
            (running / "run.lock").chmod(0o644)
            res = _report_as(other_user, running, sweep, "--format", "json")
        assert res.returncode == 3, res.stderr
        statuses = {Path(r["folder"]).name: r["status"] for r in json.loads(res.stdout)["rows"]}
        # the lock is seen without write access to it, and without taking it
        assert statuses["running"] == "running"
        if other_user is not None:
            # closed/summary.json is not the other user's to read: a note, not a failed report
            assert statuses == {"running": "running", "open": "converged"}
            assert "closed/summary.json: Permission denied" in res.stderr
        # its owner reads every file: the same folders give every row
        mine = _report_as(None, sweep, "--format", "json")
        assert {Path(r["folder"]).name: r["status"] for r in json.loads(mine.stdout)["rows"]} == {
            "open": "converged", "closed": "converged"}
    finally:
        import shutil

        shutil.rmtree(base, ignore_errors=True)
