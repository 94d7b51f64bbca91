"""Run folders under hostile conditions: folders fsi did not make, two processes at once,
colliding sweep points, several sweeps into one folder, planted links, full disks and
damaged files read back by --resume. Runs use the real FreeFem++ on a tiny case."""

import errno
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from conftest import make_case, make_fake_freefem, relative_folder, PER_STEP
from fsi_cli import case as case_mod
from fsi_cli import fields, files, output, pipeline, sweep
from fsi_cli.runner import folder as run_folder
from fsi_cli.cli import main

ROOT = Path(__file__).resolve().parent.parent
TINY = {"geometry__fluid__mesh_size": 15.0, "geometry__structure__mesh_size": 15.0, "output__pictures": False,
        "output__vtk_every_iteration": False}


def cli(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def one_line_error(res, *needles):
    """The error is one line, no traceback, and names each needle."""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fsi: error: "), res.stderr
    assert "Traceback" not in res.output and "internal error" not in res.stderr, res.output
    for needle in needles:
        assert str(needle) in lines[0], (needle, lines[0])
    return lines[0]


def tree(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# ------------------------------------------------------------------ 1. --force deletes only what fsi wrote
def test_force_refuses_a_folder_fsi_did_not_make_and_touches_nothing(tmp_path):
    path = make_case(tmp_path, **TINY)
    mine = tmp_path / "thesis"
    for name, text in (("scripts/deploy.sh", "#!/bin/sh\n"), ("work/thesis.tex", "\\chapter{}"),
                       ("figures/plot.png", "png"), ("logs/notes.log", "notes")):
        (mine / name).parent.mkdir(parents=True, exist_ok=True)
        (mine / name).write_text(text)
    before = tree(mine)
    for extra in ([], ["--force"]):
        res = cli("run", path, "--out", mine, *extra)
        assert res.exit_code == 2, res.output
        one_line_error(res, "not an fsi run folder", mine)
        assert tree(mine) == before and sorted(os.listdir(mine)) == ["figures", "logs", "scripts", "work"]
    # a run.json of the user's own is no mark either
    (mine / "run.json").write_text(json.dumps({"fsi_version": "0.1.0", "case": {}}))
    res = cli("run", path, "--out", mine, "--force")
    assert res.exit_code == 2 and "not an fsi run folder" in res.stderr
    assert (mine / "work" / "thesis.tex").read_text() == "\\chapter{}"


def test_force_on_a_run_folder_clears_only_fsis_entries(tmp_path):
    path = make_case(tmp_path, coupling__max_iterations=1, **TINY)
    run = tmp_path / "run"
    assert cli("run", path, "--quiet").exit_code == 3
    marker = json.loads((run / "run.json").read_text())
    assert marker["fsi_run"] == 1 and marker["fsi_version"] and marker["case"]["coupling"]["max_iterations"] == 1
    (run / "notes.txt").write_text("mine")
    (run / "work" / "u_99.txt").write_text("stale")
    assert cli("run", path, "--quiet").exit_code == 2  # without --force: refused, as before
    res = cli("run", path, "--quiet", "--force")
    assert res.exit_code == 3, res.output
    assert (run / "notes.txt").read_text() == "mine"
    assert not (run / "work" / "u_99.txt").exists() and (run / "work" / "u_1.txt").is_file()
    # an empty folder is fine too
    (tmp_path / "empty").mkdir()
    assert cli("run", path, "--quiet", "--out", tmp_path / "empty").exit_code == 3


def test_the_mark_is_written_before_any_step(tmp_path, monkeypatch):
    monkeypatch.setenv("FREEFEM", make_fake_freefem(tmp_path, "mesh", None, "sys.exit(9)"))
    path = make_case(tmp_path, **PER_STEP, **TINY)
    res = cli("run", path)
    assert res.exit_code == 4, res.output
    assert run_folder.read_marker(tmp_path / "run") is not None  # so a --force after a failed mesh step may clear it
    assert cli("run", path, "--force").exit_code == 4


# ------------------------------------------------------------------ 2. one process per run folder
def test_a_second_run_on_a_busy_folder_exits_2_naming_the_holder(tmp_path):
    fake = make_fake_freefem(tmp_path, "fluid", 0, "time.sleep(120)")
    path = make_case(tmp_path, **PER_STEP, **TINY)
    env = {**os.environ, "FREEFEM": fake, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "fsi_cli", "run", str(path), "--quiet"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    run = tmp_path / "run"
    try:
        end = time.monotonic() + 60
        while not (run / "logs" / "fluid_0001.log").exists():
            assert proc.poll() is None and time.monotonic() < end, proc.communicate()
            time.sleep(0.05)
        before = tree(run)
        for args in (["run", path, "--force"], ["run", path], ["run", "--resume", run]):
            res = cli(*args)
            assert res.exit_code == 2, (args, res.output)
            line = one_line_error(res, f"held by pid {proc.pid} since ")
            assert re.search(r"since \d{4}-\d\d-\d\dT\d\d:\d\d:\d\d", line), line
        assert tree(run) == before  # the second process wrote nothing into the first one's folder
    finally:
        os.kill(proc.pid, signal.SIGTERM)
        proc.communicate(timeout=30)
    assert proc.returncode == 130
    # the lock went with its holder
    res = cli("run", "--resume", run, "--quiet")
    assert res.exit_code == 0, res.output


# ------------------------------------------------------------------ 3. sweep point folders
def test_point_folders_are_unique_safe_and_bounded():
    from fsi_cli.resources import default_case_path

    c = case_mod.load(default_case_path())
    out = Path("out")
    names = [p.folder.name for p in sweep.grid_points(c, [sweep.parse_grid_vary('fluid.boundary.top.x="50*2","50/2"')], out)]
    assert len(set(names)) == 2 and all(n.startswith("x=50_2-") for n in names)
    # the same value under two keys of one last name: still two folders
    a = sweep.point_name({"fluid.boundary.top.x": "1"})
    b = sweep.point_name({"fluid.boundary.left.x": "1"})
    assert a != b
    wild = {"a.b": "../../etc/passwd\0 $(rm -rf ~)" + "é" * 300, "c.d": [1, {"x": "/"}], **{f"k.k{i}": "v" * 80 for i in range(9)}}
    name = sweep.point_name(wild)
    assert re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._=+-]*", name) and len(name) <= 120
    assert sweep.point_name({**wild, "c.d": [1, {"x": "\\"}]}) != name
    # sweep-eps: two epsilons that print alike at four digits
    assert sweep.point_folder(out, 1e-3) == out / "eps_1.000e-03"
    assert sweep.point_folder(out, 1.0004e-3) != sweep.point_folder(out, 1e-3)


@pytest.mark.parametrize("vary", ["penalization.epsilon=1e-3,0.001", "structure.density=160,160.0"])
def test_values_read_alike_are_refused_before_anything_runs(tmp_path, vary):
    path = make_case(tmp_path, **TINY)
    res = cli("sweep", path, "--vary", vary, "--out", tmp_path / "grid")
    assert res.exit_code == 2, res.output
    one_line_error(res, "--vary", vary.split("=")[0], "same value")
    assert not (tmp_path / "grid").exists()


# ------------------------------------------------------------------ 4. several sweeps, one index
def test_two_sweeps_into_one_folder_index_both(tmp_path):
    path = make_case(tmp_path, **TINY)
    out = tmp_path / "grid"
    assert cli("sweep", path, "--vary", "penalization.epsilon=1e-3,1e-4", "--out", out).exit_code == 0
    res = cli("sweep", path, "--vary", "penalization.epsilon=5e-4", "--out", out)
    assert res.exit_code == 0, res.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert sorted(p["params"]["penalization.epsilon"] for p in manifest["points"]) == [1e-4, 5e-4, 1e-3]
    assert manifest["vary"] == {"penalization.epsilon": [1e-3, 1e-4, 5e-4]}
    assert [p["in_last_sweep"] for p in manifest["points"]] == [False, False, True]
    # another key: sweep.csv's columns are the union, the missing cells empty
    res = cli("sweep", path, "--vary", "coupling.max_iterations=1", "--out", out)
    assert res.exit_code == 3, res.output
    lines = (out / "sweep.csv").read_text().splitlines()
    assert lines[0].startswith("penalization.epsilon,coupling.max_iterations,status,")
    assert len(lines) == 5 and lines[-1].startswith(",1,not_converged,")
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["exit_code"] == 3 and manifest["not_converged"] == ["coupling.max_iterations=1"]
    for p in manifest["points"]:
        assert json.loads((out / p["folder"] / "summary.json").read_text())["status"] == p["status"]
    # an entry whose results are gone is no longer indexed; the others stay
    gone = next(p["folder"] for p in manifest["points"] if p["params"].get("penalization.epsilon") == 1e-4)
    shutil.rmtree(out / gone)
    assert cli("sweep", path, "--vary", "penalization.epsilon=1e-3", "--out", out).exit_code == 0
    folders = [p["folder"] for p in json.loads((out / "manifest.json").read_text())["points"]]
    assert len(folders) == 3 and gone not in folders


def test_a_damaged_manifest_is_refused_before_anything_runs(tmp_path):
    path = make_case(tmp_path, **TINY)
    out = tmp_path / "grid"
    out.mkdir()
    (out / "manifest.json").write_text(json.dumps({"points": [{"folder": "../../etc", "params": {}}]}))
    res = cli("sweep", path, "--vary", "penalization.epsilon=1e-3", "--out", out)
    assert res.exit_code == 2, res.output
    one_line_error(res, "--out", "manifest.json")
    assert sorted(os.listdir(out)) == ["manifest.json"]


# ------------------------------------------------------------------ 5. links planted in a run folder
def test_writes_replace_a_link_never_its_target(tmp_path):
    target = tmp_path / "precious"
    target.write_text("keep me")
    for i, write in enumerate((lambda p: files.write_json(p, {"a": 1}), lambda p: fields.write_array(p, np.ones(3)))):
        link = tmp_path / f"link{i}"
        link.symlink_to(target)
        write(link)
        assert not link.is_symlink() and target.read_text() == "keep me"
    assert sorted(os.listdir(tmp_path)) == ["link0", "link1", "precious"]  # no temporaries left


@pytest.fixture(scope="module")
def stopped_run(tmp_path_factory):
    """A run stopped after its first iteration, as --resume finds it (an Aitken state in the npz)."""
    folder = tmp_path_factory.mktemp("stopped")
    with pytest.MonkeyPatch.context() as mp:  # a module's fixture: before the tests' own folder
        mp.chdir(folder)
        path = make_case(folder, coupling__max_iterations=1, coupling__method="aitken", **TINY)
        assert cli("run", path, "--quiet").exit_code == 3
    return folder / "run"


def resumable_copy(stopped_run: Path, tmp_path: Path, max_iterations: int = 1) -> Path:
    run = tmp_path / "run"
    shutil.copytree(stopped_run, run)
    meta = json.loads((run / "run.json").read_text())
    meta["case"]["coupling"]["max_iterations"] = max_iterations
    meta["case"]["output"]["folder"] = relative_folder(run)
    (run / "run.json").write_text(json.dumps(meta))
    s = json.loads((run / "summary.json").read_text())
    (run / "summary.json").write_text(json.dumps({**s, "status": "interrupted"}))
    return run


def test_a_planted_link_is_refused_and_its_target_untouched(stopped_run, tmp_path):
    run = resumable_copy(stopped_run, tmp_path, max_iterations=4)
    target = tmp_path / "elsewhere.txt"
    target.write_text("not fsi's")
    (run / "logs" / "fluid_0002.log").symlink_to(target)
    for args in (["run", "--resume", run], ["run", make_case(tmp_path, **TINY), "--out", run, "--force"]):
        res = cli(*args)
        assert res.exit_code == 2, res.output
        one_line_error(res, "logs/fluid_0002.log", "symbolic link")
        assert target.read_text() == "not fsi's" and (run / "logs" / "fluid_0002.log").is_symlink()
    # a whole result folder as a link
    (run / "logs" / "fluid_0002.log").unlink()
    shutil.rmtree(run / "figures")
    (run / "figures").symlink_to(tmp_path)
    res = cli("run", "--resume", run)
    assert res.exit_code == 2 and "figures" in res.stderr and "symbolic link" in res.stderr
    (run / "figures").unlink()
    res = cli("run", "--resume", run, "--quiet")
    assert res.exit_code in (0, 3), res.output  # the same folder without links resumes


# ------------------------------------------------------------------ 6. I/O failures
def _failing_write(monkeypatch, when, code):
    real = os.write

    def write(fd, data):
        if when(os.readlink(f"/proc/self/fd/{fd}")):
            raise OSError(code, os.strerror(code))
        return real(fd, data)
    monkeypatch.setattr(os, "write", write)


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EFBIG])
def test_a_failing_write_is_an_io_failure_naming_the_file(tmp_path, monkeypatch, code):
    from fsi_cli.errors import IOFailure

    dest = tmp_path / "history.csv"
    dest.write_text("old\n")
    _failing_write(monkeypatch, lambda name: "history" in name, code)
    with pytest.raises(IOFailure) as info:
        output.write_csv(dest, [{"a": 1.0}])
    assert info.value.exit_code == 5 and str(info.value) == f"cannot write {dest}: {os.strerror(code)}"
    assert dest.read_text() == "old\n" and os.listdir(tmp_path) == ["history.csv"]


def test_a_full_disk_at_the_summary_is_exit_5(tmp_path, monkeypatch):
    path = make_case(tmp_path, **TINY)
    _failing_write(monkeypatch, lambda name: os.path.basename(name).startswith(".summary."), errno.ENOSPC)
    res = cli("run", path, "--quiet")
    assert res.exit_code == 5, res.output
    one_line_error(res, "cannot write run/summary.json: No space left on device")  # output.folder is relative
    assert not (tmp_path / "run" / "summary.json").exists()
    assert [n for n in os.listdir(tmp_path / "run") if n.startswith(".")] == []


def test_a_read_only_output_folder_is_exit_5(tmp_path, monkeypatch):
    path = make_case(tmp_path, **TINY)
    ro = tmp_path / "ro"
    ro.mkdir()
    real_mkdir = os.mkdir

    def mkdir(p, *args, **kwargs):  # root ignores permissions: the file system refuses instead
        if str(p).startswith(str(ro)):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(p))
        return real_mkdir(p, *args, **kwargs)
    monkeypatch.setattr(os, "mkdir", mkdir)
    res = cli("run", path, "--out", ro / "run")
    assert res.exit_code == 5, res.output
    one_line_error(res, f"cannot write {ro / 'run'}: Read-only file system")


def test_a_folder_name_the_file_system_refuses_is_an_io_failure(tmp_path):
    from fsi_cli.errors import IOFailure

    c = case_mod.load(make_case(tmp_path, **TINY))
    with pytest.raises(IOFailure, match="File name too long"):
        pipeline.run(c, tmp_path / ("x" * 300))
    assert os.listdir(tmp_path) == ["case.toml"]


# ------------------------------------------------------------------ 7. --resume reads back untrusted files
def _npz(**arrays):
    def damage(path: Path):
        np.savez(path, **arrays)
    return damage


def _edit_json(change):
    def damage(path: Path):
        data = json.loads(path.read_text())
        change(data)
        path.write_text(json.dumps(data))
    return damage


def _edit_checkpoint(change=None, arrays=None):
    """Rewrite work/checkpoint.npz: `change` edits its records (the JSON of its meta entry),
    `arrays` replaces its other entries."""
    def damage(path: Path):
        with np.load(path) as data:
            entries = {k: data[k] for k in data.files}
        meta = json.loads(entries.pop("meta").tobytes())
        if change is not None:
            change(meta)
        if arrays is not None:
            entries = dict(arrays)
        np.savez(path, meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), **entries)
    return damage


def _raw_meta(text: bytes):
    def damage(path: Path):
        np.savez(path, meta=np.frombuffer(text, dtype=np.uint8))
    return damage


CHECKPOINT = "work/checkpoint.npz"
DAMAGES = {
    "run-json-garbage": ("run.json", lambda p: p.write_text("{not json")),
    "run-json-list": ("run.json", lambda p: p.write_text("[1, 2]")),
    "run-json-no-case": ("run.json", _edit_json(lambda d: d.update(case="tall"))),
    "run-json-bad-case": ("run.json", _edit_json(lambda d: d["case"]["fluid"].update(viscosity=-1))),
    "run-json-deep": ("run.json", lambda p: p.write_text("[" * 100000)),
    "summary-garbage": ("summary.json", lambda p: p.write_bytes(b"\xff\xfe garbage")),
    "summary-no-status": ("summary.json", lambda p: p.write_text('{"status": 7}')),
    "checkpoint-garbage": (CHECKPOINT, _raw_meta(b"}")),
    "checkpoint-list": (CHECKPOINT, _raw_meta(b"[]")),
    "checkpoint-deep": (CHECKPOINT, _raw_meta(b"[" * 100000)),
    "checkpoint-no-history": (CHECKPOINT, _edit_checkpoint(lambda d: d.pop("history"))),
    "checkpoint-iteration-str": (CHECKPOINT, _edit_checkpoint(lambda d: d.update(iteration="1"))),
    "checkpoint-iteration-big": (CHECKPOINT, _edit_checkpoint(lambda d: d.update(iteration=10**9))),
    "checkpoint-changes-str": (CHECKPOINT, _edit_checkpoint(lambda d: d.update(changes=["x"]))),
    "checkpoint-history-row": (CHECKPOINT, _edit_checkpoint(lambda d: d["history"][0].update(fluid_residual="x"))),
    "checkpoint-vtk-path": (CHECKPOINT, _edit_checkpoint(lambda d: d.update(vtk_series={"fluid": [[1, "../x"]], "structure": []}))),
    "checkpoint-warnings": (CHECKPOINT, _edit_checkpoint(lambda d: d.update(warnings=[1]))),
    "npz-garbage": (CHECKPOINT, lambda p: p.write_bytes(b"PK\x03\x04 garbage")),
    "npz-pickle": (CHECKPOINT, _npz(meta=np.array([object()]))),
    "npz-no-records": (CHECKPOINT, _npz(updater_omega=np.array([0.5]))),
    "npz-wrong-shape": (CHECKPOINT, _edit_checkpoint(arrays={"updater_omega": np.array([0.5]),
                                                             "updater_previous_residual": np.ones(7)})),
    "npz-fifo": (CHECKPOINT, lambda p: (p.unlink(), os.mkfifo(p))),
    "npz-dev-zero": (CHECKPOINT, lambda p: (p.unlink(), p.symlink_to("/dev/zero"))),
    "summary-fifo": ("summary.json", lambda p: (p.unlink(), os.mkfifo(p))),
    "summary-dev-zero": ("summary.json", lambda p: (p.unlink(), p.symlink_to("/dev/zero"))),
    "run-json-fifo": ("run.json", lambda p: (p.unlink(), os.mkfifo(p))),
    "u-missing": ("work/u_1.txt", lambda p: p.unlink()),
    "u-garbage": ("work/u_0.txt", lambda p: p.write_text("3\n1 2\n")),
    "scalars-missing": ("work/fluid_0.scalars", lambda p: p.unlink()),
    "flow-truncated": ("work/flow_0.bin", lambda p: p.write_bytes(p.read_bytes()[:100])),
    "chi-missing": ("work/chi_0.bin", lambda p: p.unlink()),
    "mesh-missing": ("work/fluid.msh", lambda p: p.unlink()),
}


@pytest.mark.parametrize("damage", sorted(DAMAGES), ids=sorted(DAMAGES))
def test_resume_of_a_damaged_folder_is_exit_2_naming_the_file(stopped_run, tmp_path, damage):
    run = resumable_copy(stopped_run, tmp_path)
    name, do = DAMAGES[damage]
    before = (run / "summary.json").read_bytes()
    do(run / name)
    res = cli("run", "--resume", run, "--quiet")
    assert res.exit_code == 2, res.output
    line = one_line_error(res, "--resume: ", Path(name).name)
    assert line.startswith("fsi: error: --resume: ")
    if name != "summary.json":
        assert (run / "summary.json").read_bytes() == before  # still resumable once repaired


def test_resume_of_an_intact_copy_works(stopped_run, tmp_path):
    # the fixture the damages start from is itself resumable: the refusals above are the damages'
    run = resumable_copy(stopped_run, tmp_path, max_iterations=3)
    res = cli("run", "--resume", run)
    assert res.exit_code in (0, 3), res.output
    assert "resuming after iteration 1" in res.stderr
    assert json.loads((run / "summary.json").read_text())["iterations"] >= 2


def test_the_sweep_index_grows_as_results_arrive(tmp_path, monkeypatch):
    """The manifest holds the finished points while the sweep still runs (every INDEX_EVERY
    seconds), so a killed driver leaves an index of what finished."""
    from fsi_cli import sweep as sweep_mod

    monkeypatch.setattr(sweep_mod, "INDEX_EVERY", 0.0)
    seen = []
    real = sweep_mod.write_index

    def spy(case, varies, outcomes, out):
        seen.append(len(outcomes))
        return real(case, varies, outcomes, out)

    monkeypatch.setattr(sweep_mod, "write_index", spy)
    c = case_mod.load(make_case(tmp_path, output__pictures=False, output__vtk_every_iteration=False))
    sweep_mod.sweep_grid(c, [sweep_mod.parse_grid_vary("penalization.epsilon=1e-3,1e-4,5e-4")], tmp_path / "s")
    assert seen[:3] == [1, 2, 3]  # one write per arriving point, then the final one
    assert len(json.loads((tmp_path / "s" / "manifest.json").read_text())["points"]) == 3
