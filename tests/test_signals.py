"""Signals: SIGTERM and Ctrl-C to a sweep or a study end its FreeFem++ children at once and keep
the finished points indexed; SIGKILL of fsi takes its FreeFem++ child with it; and the smaller
robustness fixes found with them (the __main__ guard, absurd step timeouts, the progress line of
a rejected iterate)."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import tomli_w
from click.testing import CliRunner

from conftest import processes_running, make_case, make_fake_freefem, relative_folder, PER_STEP
from fsi_cli import batch, freefem
from fsi_cli import case as case_mod
from fsi_cli.cli import main
from fsi_cli.resources import cases_dir

ROOT = Path(__file__).resolve().parent.parent
EPS = [1e-3, 5e-4, 1e-4, 5e-5]
ENDED = 30  # seconds: generous, only to tell "it ended" from "it ran on"

# In the stand-in, every point but epsilon = 1e-3 hangs in its first fluid step; the point's case
# is read from its run.json, so the test does not depend on how point folders are named.
SLEEP_UNLESS_FIRST_EPS = (
    "import json\n"
    "eps = json.loads(pathlib.Path('../run.json').read_text())['case']['penalization']['epsilon']\n"
    "if eps != 1e-3:\n"
    "    time.sleep(120)"
)


_processes_running = processes_running


def _kill_leftovers(marker: str) -> None:
    for pid in _processes_running(marker):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _fsi(args: list[str], fake: str) -> subprocess.Popen:
    env = {**os.environ, "FREEFEM": fake, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "fsi_cli", *args], env=env, cwd=os.getcwd(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)


def _until(condition, proc: subprocess.Popen, what: str, seconds: float = 120) -> None:
    end = time.monotonic() + seconds
    while not condition():
        assert proc.poll() is None, (what, proc.communicate())
        assert time.monotonic() < end, f"{what} never happened"
        time.sleep(0.05)


def _finished_summaries(out: Path) -> list[dict]:
    found = []
    for path in out.rglob("summary.json"):
        try:
            found.append(json.loads(path.read_text()))
        except ValueError:  # being written
            pass
    return found


COMMANDS = {
    "sweep-eps": ["sweep-eps", "--eps", ",".join(map(str, EPS))],
    "sweep": ["sweep", "--vary", "penalization.epsilon=" + ",".join(map(str, EPS))],
    "study": ["study", "--vary", "penalization.epsilon=" + ",".join(map(str, EPS))],
}


def _index(command: str, out: Path) -> dict[float, tuple[str, object]]:
    """epsilon -> (status, a quantity only a finished point has), from the command's own index."""
    if command == "sweep-eps":
        rows = json.loads((out / "sweep.json").read_text())["rows"]
        assert (out / "sweep.csv").read_text().count("\n") == 1 + len(EPS)
        return {r["penalization.epsilon"]: (r["status"], r["v_structure_l2"]) for r in rows}
    if command == "sweep":
        points = json.loads((out / "manifest.json").read_text())["points"]
        assert (out / "sweep.csv").read_text().count("\n") == 1 + len(EPS)
        return {p["params"]["penalization.epsilon"]: (p["status"], p["summary"].get("v_structure_l2")) for p in points}
    rows = json.loads((out / "study.json").read_text())["rows"]
    assert (out / "study.csv").read_text().count("\n") == 1 + len(EPS)
    return {r["value"]: ("converged" if r["converged"] else "interrupted", r["v_structure_l2"]) for r in rows}


@pytest.mark.parametrize("command, sig", [("sweep-eps", signal.SIGTERM), ("sweep-eps", signal.SIGINT),
                                          ("sweep", signal.SIGTERM), ("study", signal.SIGINT)],
                         ids=["sweep-eps-sigterm", "sweep-eps-ctrl-c", "sweep-sigterm", "study-ctrl-c"])
def test_an_interrupted_batch_ends_its_children_and_indexes_the_finished_points(tmp_path, command, sig):
    fake = make_fake_freefem(tmp_path, "fluid", 0, SLEEP_UNLESS_FIRST_EPS)
    out = tmp_path / "out"
    case = make_case(tmp_path, **{"output.pictures": False, **PER_STEP})
    proc = _fsi([*COMMANDS[command], str(case), "--out", str(out), "--jobs", "2"], fake)
    try:
        # one point finished, and both workers are blocked in a hanging fluid step
        _until(lambda: _finished_summaries(out) and len(_processes_running(fake, "fluid.edp -k 0")) >= 2,
               proc, "one point finished, two hanging")
        finished = _finished_summaries(out)
        assert len(finished) == 1, [(f["status"], f.get("error")) for f in finished]
        sent = time.monotonic()
        os.kill(proc.pid, sig)
        _, err = proc.communicate(timeout=ENDED)
        print(f"{command}: {time.monotonic() - sent:.2f} s from {sig.name} to exit")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        leftovers = _processes_running(str(tmp_path))
        _kill_leftovers(str(tmp_path))
    assert proc.returncode == 130, err.decode()
    assert err.decode().rstrip().endswith("fsi: error: interrupted")
    assert leftovers == []  # neither a stand-in nor a real FreeFem++ under this test's folder
    index = _index(command, out)
    assert sorted(index) == sorted(EPS)
    status, value = index[1e-3]
    assert status == "converged" and value is not None  # the finished point is not lost
    assert {index[e][0] for e in EPS[1:]} == {"interrupted"}
    # the fourth point was still queued: cancelled, never started
    assert not any(json.loads(p.read_text())["case"]["penalization"]["epsilon"] == EPS[3]
                   for p in out.rglob("run.json"))


def test_a_point_caught_mid_step_keeps_its_interrupted_summary(tmp_path):
    """The points that were running write summary.json with status interrupted, so that the
    next sweep (which skips only finished points) runs them again."""
    fake = make_fake_freefem(tmp_path, "fluid", 0, SLEEP_UNLESS_FIRST_EPS)
    out = tmp_path / "out"
    proc = _fsi(["sweep", "--vary", "penalization.epsilon=1e-3,5e-4", str(make_case(tmp_path, **PER_STEP)), "--out", str(out),
                 "--jobs", "2", "--quiet", "--set", "output.pictures=false"], fake)
    try:
        _until(lambda: _finished_summaries(out) and _processes_running(fake, "fluid.edp -k 0"), proc, "a point hanging")
        os.kill(proc.pid, signal.SIGTERM)
        proc.communicate(timeout=ENDED)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        _kill_leftovers(str(tmp_path))
    assert proc.returncode == 130
    points = json.loads((out / "manifest.json").read_text())["points"]
    hung = next(p for p in points if p["params"]["penalization.epsilon"] == 5e-4)
    assert hung["status"] == "interrupted"
    assert json.loads((out / hung["folder"] / "summary.json").read_text())["status"] == "interrupted"
    assert json.loads((out / "manifest.json").read_text())["exit_code"] == 130


def test_stop_children_kills_the_live_steps_and_refuses_new_ones_until_allowed(tmp_path):
    fake = make_fake_freefem(tmp_path, "hang", None, "time.sleep(120)")
    ff = freefem.FreeFem(fake, freefem.find_plugin_dir())
    (tmp_path / "hang.edp").write_text("cout << 1 << endl;\n")
    (tmp_path / "ok.edp").write_text("cout << 1 << endl;\n")
    caught = []

    def step():
        try:
            freefem.run_script(ff, tmp_path / "hang.edp", tmp_path, tmp_path / "hang.log")
        except BaseException as exc:  # noqa: BLE001 - the test wants to see which
            caught.append(exc)

    worker = threading.Thread(target=step)
    worker.start()
    try:
        end = time.monotonic() + 60
        # running, and registered (the thread registers the child just after it started it)
        while not (_processes_running(fake) and freefem._children):
            assert time.monotonic() < end and worker.is_alive()
            time.sleep(0.02)
        assert freefem.stop_children() == 1
        worker.join(ENDED)
        assert not worker.is_alive() and len(caught) == 1 and type(caught[0]) is KeyboardInterrupt
        with pytest.raises(KeyboardInterrupt):  # while stopping, nothing new starts
            freefem.run_script(ff, tmp_path / "ok.edp", tmp_path, tmp_path / "ok.log")
        assert not (tmp_path / "ok.log").exists()
    finally:
        freefem.allow_children()
        _kill_leftovers(fake)
    assert freefem.run_script(ff, tmp_path / "ok.edp", tmp_path, tmp_path / "ok.log") > 0
    assert _processes_running(fake) == []
    left = freefem.stop_children()  # none still registered: an interrupt now would kill nothing
    freefem.allow_children()
    assert left == 0


def test_a_sigkilled_fsi_takes_its_freefem_child_with_it(tmp_path):
    fake = make_fake_freefem(tmp_path, "fluid", 0, "time.sleep(120)")
    proc = _fsi(["run", str(make_case(tmp_path, **{"output.pictures": False, **PER_STEP})), "--quiet"], fake)
    try:
        _until(lambda: _processes_running(fake, "fluid.edp -k 0"), proc, "the fluid step hanging")
        os.kill(proc.pid, signal.SIGKILL)  # the fsi process alone: its child is in another session
        proc.wait(timeout=ENDED)
        killed = time.monotonic()
        end = killed + 10
        while _processes_running(fake) and time.monotonic() < end:
            time.sleep(0.01)
        left = _processes_running(fake)
        print(f"child gone {time.monotonic() - killed:.3f} s after fsi was killed")
    finally:
        _kill_leftovers(fake)
    assert left == []


def test_importing_the_main_module_does_not_run_the_cli():
    # what multiprocessing's and Dask's spawned workers do with the parent's __main__
    res = subprocess.run([sys.executable, "-c", "import fsi_cli.__main__; print('imported')"], cwd=ROOT,
                         capture_output=True, text=True, timeout=ENDED)
    assert res.returncode == 0 and res.stdout == "imported\n", res.stdout + res.stderr
    res = subprocess.run([sys.executable, "-m", "fsi_cli", "--version"], cwd=ROOT, capture_output=True, text=True,
                         timeout=ENDED)
    assert res.returncode == 0 and "fsi" in res.stdout


@pytest.mark.parametrize("timeout", [1e300, float("inf"), float("nan"), None])
def test_an_absurd_step_timeout_means_no_timer(tmp_path, monkeypatch, timeout):
    failures = []
    monkeypatch.setattr(threading, "excepthook", lambda args: failures.append(args.exc_value))
    script = tmp_path / "hello.edp"
    script.write_text('cout << "HELLO" << endl;\n')
    seconds = freefem.run_script(freefem.locate(), script, tmp_path, tmp_path / "hello.log", timeout=timeout)
    for thread in threading.enumerate():
        if isinstance(thread, threading.Timer):
            thread.join(ENDED)
    assert failures == [] and seconds > 0
    assert "HELLO" in (tmp_path / "hello.log").read_text()


def _hard_case(tmp_path: Path, **changes) -> Path:
    c = case_mod.with_overrides(
        case_mod.load(cases_dir() / "hard" / "second_guess.toml"),
        **{"geometry.fluid.mesh_size": 15.0, "geometry.structure.mesh_size": 15.0, "output.pictures": False,
           "output.folder": relative_folder(tmp_path / "run"), **changes})
    path = tmp_path / "hard.toml"
    path.write_text(tomli_w.dumps(c.model_dump(mode="json", exclude_none=True)))
    return path


@pytest.mark.parametrize("changes, status", [
    # a building 23 000 times softer than the paper's: the first iterate inverts its triangles
    ({"structure.young_modulus": 1e4, "coupling.initial_displacement.x": "0"}, "inverted_elements"),
    ({"coupling.initial_displacement.x": "600"}, "left_domain"),
], ids=["inverted", "left-domain"])
def test_a_rejected_iterate_is_exit_3_with_progress_shown(tmp_path, changes, status):
    res = CliRunner().invoke(main, ["run", str(_hard_case(tmp_path, **changes))])
    assert res.exit_code == 3, res.output
    assert "internal error" not in res.stderr
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["status"] == status and not s["converged"]
    assert f"stopped at iteration {s['stopped_at_iteration']}: {status}" in res.stderr
    if status == "inverted_elements":
        assert "rejected: inverted_elements" in res.stderr  # the rejected iterate's line, its time '-'


def test_the_batch_exit_code_of_an_interrupted_point_is_130(tmp_path):
    point = batch.Point("p", case_mod.load(make_case(tmp_path)), tmp_path / "p")
    outcomes = [batch.Outcome(point, {"status": "converged"}), batch.Outcome(point, {"status": "interrupted"}),
                batch.Outcome(point, {"status": "freefem_failed"})]
    assert batch.exit_code(outcomes) == 130
    assert batch.exit_code(outcomes[::2]) == 4
