"""--executor threads, dask and slurm: the same numbers, faults, interrupts, a folder workers
cannot see, and what `fsi doctor` says.

Dask runs a LocalCluster; Slurm runs a single-node Slurm that .ci/slurm-single-node installs
(Debian's slurm-wlm and munge, as root) and starts for the session, in a folder and on ports of
this run's own. If Slurm cannot be started,
its tests fail with the reason: a CI that cannot test the executor must say so.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from conftest import make_case, make_fake_freefem, processes_running, PER_STEP
from fsi_cli import batch, executors
from fsi_cli.case import load
from fsi_cli.cli import main
from fsi_cli.errors import CaseError

ROOT = Path(__file__).resolve().parent.parent
SLURM_SCRIPT = ROOT / ".ci" / "slurm-single-node"
EPS = "1e-3,1e-4"
LEAN = ["--set", "output.pictures=false", "--set", "output.vtk_every_iteration=false"]
NUMBERS = ("v_structure_l2", "v_over_epsilon", "max_displacement", "iterations", "drag", "lift")
ENDED = 60  # seconds: generous, only to tell "it ended" from "it hung"


def _fsi(args: list[str], env: dict | None = None, **kwargs) -> subprocess.CompletedProcess:
    # a real driver process (`python -m fsi_cli`), as a user starts it: Dask's workers re-import its main module
    return subprocess.run([sys.executable, "-m", "fsi_cli", *args], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}, timeout=600, **kwargs)


def _rows(out: Path) -> dict[str, dict]:
    with open(out / "sweep.csv", newline="") as f:
        return {r["penalization.epsilon"]: r for r in csv.DictReader(f)}


def _same_numbers(a: dict[str, dict], b: dict[str, dict]) -> None:
    assert sorted(a) == sorted(b)
    for eps in a:
        assert a[eps]["status"] == b[eps]["status"] == "converged", (a[eps], b[eps])
        for key in NUMBERS:
            # MUMPS is not bitwise reproducible between runs here: agree to 1e-9 relative
            x, y = float(a[eps][key]), float(b[eps][key])
            assert abs(x - y) <= 1e-9 * max(abs(x), abs(y)), (eps, key, x, y)


@pytest.fixture(scope="module")
def threads_rows(tmp_path_factory) -> dict[str, dict]:
    tmp = tmp_path_factory.mktemp("threads")
    res = _fsi(["sweep-eps", str(make_case(tmp)), "--eps", EPS, "--out", str(tmp / "out"), "--jobs", "2", *LEAN])
    assert res.returncode == 0, res.stderr
    return _rows(tmp / "out")


@pytest.fixture(scope="session")
def slurm():
    """A single-node Slurm of this test run alone: its own folder (state, configuration, munged
    socket) and ports chosen free, so that two runs at once on one machine (two clones, or two
    runs of one) neither share it nor stop each other's; SLURM_CONF set for fsi and its
    subprocesses, and stopped and removed afterwards."""
    folder = Path(f"/var/tmp/fsi-slurm-test-{os.getpid()}-{os.urandom(3).hex()}")
    env = {**os.environ, "FSI_SLURM_DIR": str(folder)}
    res = subprocess.run(["bash", str(SLURM_SCRIPT), "start"], capture_output=True, text=True, timeout=900, env=env)
    if res.returncode != 0:
        subprocess.run(["bash", str(SLURM_SCRIPT), "stop"], capture_output=True, timeout=120, env=env)
        pytest.fail(f"could not start a single-node Slurm ({SLURM_SCRIPT} start): {res.stderr.strip()[-2000:]}")
    conf = res.stdout.strip().rsplit("=", 1)[-1]
    before = os.environ.get("SLURM_CONF")
    os.environ["SLURM_CONF"] = conf
    yield conf
    if before is None:
        os.environ.pop("SLURM_CONF", None)
    else:
        os.environ["SLURM_CONF"] = before
    subprocess.run(["bash", str(SLURM_SCRIPT), "stop"], capture_output=True, timeout=120, env=env)
    subprocess.run(["rm", "-rf", str(folder)], capture_output=True)


# ------------------------------------------------------------------ the same numbers
def test_dask_on_a_local_cluster_gives_the_threads_numbers(tmp_path, threads_rows):
    out = tmp_path / "out"
    res = _fsi(["sweep-eps", str(make_case(tmp_path)), "--eps", EPS, "--out", str(out), "--jobs", "2",
                "--executor", "dask", *LEAN])
    assert res.returncode == 0, res.stderr
    _same_numbers(threads_rows, _rows(out))
    assert not list(out.glob(".fsi-shared-*"))  # the token of the shared-folder check goes with the batch


def test_slurm_jobs_give_the_threads_numbers(tmp_path, threads_rows, slurm):
    case = make_case(tmp_path, **{"run.slurm": {"interface": "lo", "memory": "2GB", "walltime": "00:15:00"}})
    out = tmp_path / "out"
    res = _fsi(["sweep-eps", str(case), "--eps", EPS, "--out", str(out), "--jobs", "2", "--executor", "slurm", *LEAN])
    assert res.returncode == 0, res.stderr
    _same_numbers(threads_rows, _rows(out))
    # the points ran in workers that Slurm started as jobs: each job wrote its log there
    logs = list((out / ".slurm").glob("*.err"))
    assert logs and any("Starting Worker" in p.read_text() or "Start worker" in p.read_text() for p in logs), \
        [p.read_text()[-500:] for p in logs]


# ------------------------------------------------------------------ sweeps of resident processes
RESIDENT = ["--set", "run.resident=true"]


def _resident_sweep(out: Path, threads_rows: dict[str, dict]) -> None:
    """Each point ran its steps in one resident FreeFem++ process, gave the per-step runs' numbers,
    and left no FreeFem++ process behind it."""
    _same_numbers(threads_rows, _rows(out))
    points = sorted(out.glob("eps_*"))
    assert len(points) == len(EPS.split(","))
    for point in points:
        # one process per point, started by its mesh step (its log names this point's script) or,
        # where its mesh came from the sweep's cache (mesh.log is the other point's, copied), by its
        # first fluid step; every later step went to it
        own = str(point / "scripts" / "resident.edp")
        logs = ([point / "logs" / "mesh.log"] + sorted((point / "logs").glob("fluid_*.log"))
                + sorted((point / "logs").glob("structure_*.log")))
        assert len(logs) >= 5, logs
        started = [log.name for log in logs if own in log.read_text()]
        assert started in (["mesh.log"], ["fluid_0001.log"]), started
        assert all(f"> {log.name.split('_')[0].removesuffix('.log')} " in log.read_text() for log in logs)
    assert processes_running(out, "resident.edp") == []
    assert processes_running(out, "FreeFem++") == []


@pytest.mark.parametrize("executor", ["threads", "dask"])
def test_a_sweep_of_resident_runs_gives_the_per_step_numbers_and_leaves_no_process(tmp_path, threads_rows,
                                                                                   executor):
    out = tmp_path / "out"
    res = _fsi(["sweep-eps", str(make_case(tmp_path)), "--eps", EPS, "--out", str(out), "--jobs", "2",
                "--executor", executor, *LEAN, *RESIDENT])
    assert res.returncode == 0, res.stderr
    _resident_sweep(out, threads_rows)


def test_a_sweep_of_resident_runs_on_slurm_gives_the_per_step_numbers_and_leaves_no_process(tmp_path, threads_rows,
                                                                                            slurm):
    case = make_case(tmp_path, **{"run.slurm": {"interface": "lo", "memory": "2GB", "walltime": "00:15:00"}})
    out = tmp_path / "out"
    res = _fsi(["sweep-eps", str(case), "--eps", EPS, "--out", str(out), "--jobs", "2", "--executor", "slurm",
                *LEAN, *RESIDENT])
    assert res.returncode == 0, res.stderr
    _resident_sweep(out, threads_rows)


@pytest.mark.parametrize("table, says", [({"queue": "no_such_partition"}, "no_such_partition"),
                                         ({"cores": 256}, "cores 256")], ids=["partition", "cores"])
def test_a_job_slurm_refuses_is_one_line_naming_the_table_and_writes_nothing(tmp_path, slurm, table, says):
    case = make_case(tmp_path, **{"run.slurm": {"interface": "lo", **table}})
    res = _fsi(["sweep-eps", str(case), "--eps", "1e-3", "--out", str(tmp_path / "out"), "--executor", "slurm", *LEAN])
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().splitlines()[-1].startswith("fsi: error: run.slurm: Slurm refuses the workers' job")
    assert says in res.stderr
    assert not (tmp_path / "out").exists()  # not even .slurm/worker-job.sh: Slurm was asked before
    # a folder that holds an earlier sweep is left as it was
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "notes.txt").write_text("earlier\n")
    res = _fsi(["sweep", str(case), "--vary", "penalization.epsilon=1e-3", "--out", str(tmp_path / "old"),
                "--executor", "slurm", *LEAN])
    assert res.returncode == 2, res.stderr
    assert sorted(p.name for p in (tmp_path / "old").iterdir()) == ["notes.txt"]


def test_a_slurm_controller_that_does_not_answer_is_exit_2_and_writes_nothing(tmp_path, slurm):
    # this Slurm's configuration with the controller moved to a port where nothing listens
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    text = Path(slurm).read_text()
    conf = tmp_path / "slurm.conf"
    conf.write_text("\n".join(f"SlurmctldPort={port}" if line.startswith("SlurmctldPort=") else line
                              for line in text.splitlines()) + "\nMessageTimeout=2\n")
    case = make_case(tmp_path, **{"run.slurm": {"interface": "lo"}})
    res = _fsi(["sweep-eps", str(case), "--eps", "1e-3", "--out", str(tmp_path / "out"), "--executor", "slurm", *LEAN],
               env={"SLURM_CONF": str(conf)})
    assert res.returncode == 2, res.stderr
    assert "fsi: error: run.slurm: Slurm refuses the workers' job" in res.stderr or "--executor: slurm" in res.stderr
    assert not (tmp_path / "out").exists()


def test_a_point_larger_than_a_slurm_workers_memory_is_refused_naming_it(tmp_path, slurm):
    case = make_case(tmp_path, **{"run.slurm": {"interface": "lo", "memory": "8MB"}})
    res = _fsi(["sweep-eps", str(case), "--eps", "1e-3", "--out", str(tmp_path / "out"), "--executor", "slurm", *LEAN])
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().splitlines()[-1].startswith("fsi: error: run.slurm.memory: 8MB per job"), res.stderr
    assert not (tmp_path / "out").exists()


def test_each_clone_has_its_own_slurm_folder():
    """Two clones testing at once must not share the single-node Slurm's state, ports or daemons."""
    env = {k: v for k, v in os.environ.items() if k != "FSI_SLURM_DIR"}
    here = subprocess.run(["bash", str(SLURM_SCRIPT), "env"], capture_output=True, text=True, env=env, check=True)
    assert str(ROOT) not in here.stdout  # a hash of the clone's path, not the path itself
    other = Path(f"/var/tmp/fsi-test-clone-{os.getpid()}")
    try:
        (other / ".ci").mkdir(parents=True)
        copy = other / ".ci" / "slurm-single-node"
        copy.write_bytes(SLURM_SCRIPT.read_bytes())
        there = subprocess.run(["bash", str(copy), "env"], capture_output=True, text=True, env=env, check=True)
    finally:
        subprocess.run(["rm", "-rf", str(other)], check=True)
    assert here.stdout != there.stdout, (here.stdout, there.stdout)


def test_another_clones_slurm_runs_beside_ours_and_its_stop_leaves_ours_running(slurm):
    other = Path(f"/var/tmp/fsi-slurm-other-{os.getpid()}")
    env = {**os.environ, "FSI_SLURM_DIR": str(other)}
    try:
        res = subprocess.run(["bash", str(SLURM_SCRIPT), "start"], capture_output=True, text=True, env=env, timeout=300)
        assert res.returncode == 0, res.stderr
        conf = res.stdout.strip().rsplit("=", 1)[-1]
        ports = lambda path: {line for line in Path(path).read_text().splitlines() if "Port=" in line}  # noqa: E731
        assert not ports(conf) & ports(slurm), (ports(conf), ports(slurm))
        for each in (conf, slurm):  # both controllers take a job
            test = subprocess.run(["sbatch", "--test-only", "--wrap", "true"], capture_output=True, text=True,
                                  env={**os.environ, "SLURM_CONF": each}, timeout=60)
            assert test.returncode == 0, (each, test.stderr)
    finally:
        subprocess.run(["bash", str(SLURM_SCRIPT), "stop"], capture_output=True, env=env, timeout=120)
        subprocess.run(["rm", "-rf", str(other)])
    # the other clone's teardown left ours alone
    ok, how = next((ok, how) for kind, ok, how in executors.report() if kind == "slurm")  # what fsi doctor says
    assert ok and "partitions: debug" in how, how


# ------------------------------------------------------------------ faults
# The stand-in kills the Dask worker that runs it (its parent) in the first fluid step of the
# point epsilon = 1e-4, read from the point's run.json.
KILL_WORKER = (
    "import json\n"
    "eps = json.loads(pathlib.Path('../run.json').read_text())['case']['penalization']['epsilon']\n"
    "if eps == 1e-4:\n"
    "    os.kill(os.getppid(), signal.SIGKILL)\n"
    "    time.sleep(30)"
)


def test_a_worker_lost_mid_point_leaves_it_failed_and_a_rerun_finishes_it(tmp_path):
    fake = make_fake_freefem(tmp_path, "fluid", 0, KILL_WORKER)
    case = make_case(tmp_path, **{"output.pictures": False, **PER_STEP})
    out = tmp_path / "out"
    args = ["sweep", str(case), "--vary", "penalization.epsilon=1e-3,1e-4", "--out", str(out), "--jobs", "2"]
    # no retry on another worker, so that the loss is what the index shows
    res = _fsi([*args, "--executor", "dask"], env={"FREEFEM": fake, "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"})
    assert res.returncode == 4, res.stderr
    points = {p["params"]["penalization.epsilon"]: p for p in json.loads((out / "manifest.json").read_text())["points"]}
    assert points[1e-3]["status"] == "converged"
    lost = points[1e-4]
    assert lost["status"] == "freefem_failed" and "worker" in lost["summary"]["error"], lost
    assert "not converged: penalization.epsilon=0.0001: freefem_failed" in res.stderr
    # the rerun (on threads: a point's executor is not part of it) runs the lost point, not the finished one
    res = _fsi(args)
    assert res.returncode == 0, res.stderr
    assert "2/2 points converged (1 already done)" in res.stdout
    with open(out / "sweep.csv", newline="") as f:
        assert [r["status"] for r in csv.DictReader(f)] == ["converged", "converged"]


SLEEP_UNLESS_FIRST = (
    "import json\n"
    "eps = json.loads(pathlib.Path('../run.json').read_text())['case']['penalization']['epsilon']\n"
    "if eps != 1e-3:\n"
    "    pathlib.Path('../hanging').write_text(str(os.getpid()))\n"
    "    time.sleep(120)"
)


def test_ctrl_c_on_a_dask_driver_stops_the_points_on_the_workers_and_indexes_the_finished_ones(tmp_path):
    fake = make_fake_freefem(tmp_path, "fluid", 0, SLEEP_UNLESS_FIRST)
    case = make_case(tmp_path, **{"output.pictures": False, **PER_STEP})
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "fsi_cli", "sweep-eps", str(case), "--eps", "1e-3,1e-4,5e-5",
                             "--out", str(out), "--jobs", "2", "--executor", "dask"], cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT), "FREEFEM": fake},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    hanging = []
    try:
        end = time.monotonic() + ENDED
        while len(hanging) < 2 or not (out / "eps_1.000e-03" / "summary.json").exists():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < end, "two points never hung"
            time.sleep(0.1)
            hanging = [int(p.read_text()) for p in out.glob("eps_*/hanging") if p.read_text()]
        # as a terminal's Ctrl-C does: to the driver's whole process group, the LocalCluster's workers too
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=ENDED)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err.decode()
    assert err.decode().rstrip().endswith("fsi: error: interrupted")
    assert hanging and not [pid for pid in hanging if _alive(pid)]  # the stand-ins on the workers were killed
    rows = json.loads((out / "sweep.json").read_text())["rows"]
    assert [(r["penalization.epsilon"], r["status"]) for r in rows] == [(1e-3, "converged"), (1e-4, "interrupted"),
                                                          (5e-5, "interrupted")]
    # the points caught mid-run wrote their own "interrupted" summaries on the workers
    for eps in ("1.000e-04", "5.000e-05"):
        assert json.loads((out / f"eps_{eps}" / "summary.json").read_text())["status"] == "interrupted"


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


# ------------------------------------------------------------------ a folder the workers do not see
class _BlindWorkers(executors.ThreadBackend):
    """Threads standing in for workers on another machine: the token is never there for them."""

    needs_token = True

    def submit(self, fn, point, skip_finished, force, threads, cache, token):
        return super().submit(fn, point, skip_finished, force, threads, cache, (token[0] + ".elsewhere", token[1]))


def test_a_worker_that_does_not_see_the_folder_stops_the_batch_with_the_reason(tmp_path, monkeypatch):
    monkeypatch.setattr(executors, "open_backend", lambda spec, jobs, folder: _BlindWorkers(jobs))
    case = load(make_case(tmp_path))
    points = [batch.Point(f"p{i}", case, tmp_path / "out" / f"p{i}") for i in range(3)]
    (tmp_path / "out").mkdir()
    with pytest.raises(executors.FolderNotShared) as caught:
        batch.run_points(points, jobs=2, spec=executors.Spec("dask"), folder=tmp_path / "out")
    message = str(caught.value)
    assert str(tmp_path / "out") in message and "does not see it" in message and "shared" in message
    assert caught.value.exit_code == 5
    assert not any((tmp_path / "out" / f"p{i}").exists() for i in range(3))  # nothing ran
    assert not list((tmp_path / "out").glob(".fsi-shared-*"))


def test_the_token_check_tells_a_missing_token_from_another_batchs(tmp_path):
    token = tmp_path / ".fsi-shared-x"
    assert "no " in executors.check_shared((str(token), "abc"))
    token.write_text("other\n")
    assert "another batch" in executors.check_shared((str(token), "abc"))
    token.write_text("abc\n")
    assert executors.check_shared((str(token), "abc")) is None


# ------------------------------------------------------------------ options, case table, doctor
@pytest.mark.parametrize("args, says", [
    (["--scheduler", "tcp://127.0.0.1:8786"], "--scheduler: is the address of a Dask scheduler"),
    (["--executor", "dask", "--scheduler", "127.0.0.1:8786"], "--scheduler: '127.0.0.1:8786' is not tcp://HOST:PORT"),
    (["--executor", "mpi"], "--executor"),
])
def test_a_bad_executor_option_is_one_line_naming_it(tmp_path, args, says):
    res = CliRunner().invoke(main, ["sweep", str(make_case(tmp_path)), "--vary", "penalization.epsilon=1e-3",
                                    "--out", str(tmp_path / "out"), *args])
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fsi: error: ") and says in lines[0], res.output
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("key, value", [("walltime", "1h"), ("memory", "lots"), ("queue", "a;b"),
                                        ("cores", 0), ("processes", 1.5), ("nodes", 2)])
def test_a_bad_slurm_table_is_refused_naming_the_key(tmp_path, key, value):
    with pytest.raises(CaseError) as caught:
        load(make_case(tmp_path, **{f"run.slurm.{key}": value}))
    assert f"run.slurm.{key}" in str(caught.value)


def test_the_slurm_table_is_not_part_of_a_points_identity(tmp_path):
    plain = load(make_case(tmp_path, name="plain.toml"))
    on_slurm = load(make_case(tmp_path, name="slurm.toml", **{"run.slurm": {"queue": "long", "walltime": "12:00:00"}}))
    folder = tmp_path / "point"
    folder.mkdir()
    (folder / "summary.json").write_text(json.dumps({"status": "converged"}))
    (folder / "run.json").write_text(json.dumps({"case": plain.model_dump(mode="json")}))
    assert batch.finished_summary(batch.Point("p", on_slurm, folder)) is not None
    other = load(make_case(tmp_path, name="other.toml", **{"penalization.epsilon": 1e-4}))
    assert batch.finished_summary(batch.Point("p", other, folder)) is None


def test_slurm_settings_take_the_case_over_dasks_configuration_over_the_defaults():
    got = executors.slurm_settings({"queue": "short", "cores": None}, {"queue": "long", "account": "proj", "cores": 4})
    assert got == {"queue": "short", "account": "proj", "cores": 4, "processes": 1, "memory": "4GB",
                   "walltime": "01:00:00"}
    with pytest.raises(CaseError, match="run.slurm.processes"):
        executors.slurm_settings({"cores": 1, "processes": 2}, {})


def test_doctor_lists_the_usable_executors(slurm):
    res = CliRunner().invoke(main, ["doctor"])
    assert res.exit_code == 0, res.output
    lines = {line.split()[0]: line for line in res.output.splitlines() if line.startswith("  ") and ":" in line}
    assert "usable" in lines["threads"] and "NOT" not in lines["threads"]
    assert "usable" in lines["dask"] and "NOT" not in lines["dask"]
    assert "NOT" not in lines["slurm"] and "partitions: debug" in lines["slurm"], lines["slurm"]


def test_doctor_says_when_the_scheduler_does_not_answer():
    res = CliRunner().invoke(main, ["doctor", "--scheduler", "tcp://127.0.0.1:9"])
    assert res.exit_code == 2
    assert "dask       NOT USABLE: scheduler tcp://127.0.0.1:9 does not answer" in res.output
    assert res.output.rstrip().endswith("fsi: error: --scheduler: no Dask scheduler answers at tcp://127.0.0.1:9")
