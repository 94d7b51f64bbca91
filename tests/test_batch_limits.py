"""Batch work under hostile or careless input (issue #19, the batch part): points at once beyond the
memory, sweeps too big to plan, two batches in one folder, schedulers that are not schedulers,
repeated signals, summaries that are FIFOs, and a full disk."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from conftest import make_case, make_fake_freefem, processes_running, PER_STEP
from fsi_cli import batch, executors
from fsi_cli.case import estimate, estimates, load
from fsi_cli.cli import main
from fsi_cli.errors import CaseError

ROOT = Path(__file__).resolve().parent.parent
ENDED = 120  # seconds: generous, only to tell "it ended" from "it hung"
LEAN = ["--set", "output.pictures=false", "--set", "output.vtk_every_iteration=false"]


def _fsi(args: list[str], env: dict | None = None, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fsi_cli", *args], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}, timeout=ENDED, **kwargs)


def _start(args: list[str], env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "fsi_cli", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})})


def _until(condition, proc: subprocess.Popen, what: str, seconds: float = ENDED) -> None:
    end = time.monotonic() + seconds
    while not condition():
        assert proc.poll() is None, (what, proc.communicate())
        assert time.monotonic() < end, f"{what} never happened"
        time.sleep(0.05)


def _end(proc: subprocess.Popen, marker: str) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    for pid in processes_running(marker):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _one_error_line(text: str, key: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.startswith("fsi: error: ")]
    assert len(lines) == 1 and lines[0].startswith(f"fsi: error: {key}: "), text
    return lines[0]


def _tree(folder: Path) -> dict[str, bytes | None]:
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None) for p in sorted(folder.rglob("*"))}


# ------------------------------------------------------------------ memory: one budget for the points at once
def test_points_at_once_beyond_the_available_memory_are_refused_naming_jobs(tmp_path, monkeypatch):
    case = make_case(tmp_path)
    point_mb = estimate(load(case))["memory_mb"]
    # a machine with room for one point and a half: two at once do not fit, one does
    monkeypatch.setattr(estimates, "available_memory_mb", lambda: 1.5 * point_mb)
    ran = []
    monkeypatch.setattr(batch.pipeline, "run", lambda *a, **k: ran.append(a) or pytest.fail("a point ran"))
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["sweep", str(case), "--vary", "penalization.epsilon=1e-3,1e-4", "--out", str(out),
                                    "--jobs", "2"])
    assert res.exit_code == 2, res.output
    line = _one_error_line(res.output, "--jobs")
    assert "2 points at once" in line and "available" in line and "use --jobs 1" in line, line
    assert not out.exists() and ran == []


def test_a_resident_run_is_estimated_with_what_its_process_keeps(tmp_path):
    """run.resident keeps matrices beside each step's own: the estimate a batch budgets and
    `fsi check` prints is larger by the factor measured (docs/performance.md)."""
    per_step = estimate(load(make_case(tmp_path, name="a.toml", **PER_STEP)))["memory_mb"]
    resident = estimate(load(make_case(tmp_path, name="b.toml", **{"run.resident": True})))["memory_mb"]
    assert resident == pytest.approx(per_step * estimates.RESIDENT_MEMORY_FACTOR, abs=1)
    assert resident > per_step


def test_jobs_beyond_the_points_do_not_count_against_the_memory(monkeypatch):
    monkeypatch.setattr(estimates, "available_memory_mb", lambda: 1000.0)
    backend = executors.ThreadBackend(64)
    backend.check_memory(400.0, 2)  # 64 slots, but only two points: 800 MB
    with pytest.raises(CaseError, match=r"--jobs: 3 points at once need about 3 x 400 MB = 1.2 GB .* than the 1,000 MB this machine has available; use --jobs 2 or fewer"):
        backend.check_memory(400.0, 3)


def test_the_papers_building_at_the_machines_limit_is_refused_with_many_jobs(tmp_path):
    """The attack as found: points each near this machine's memory (fsi check's own estimate), many at once."""
    available = estimates.available_memory_mb()
    # a fluid mesh whose fluid step needs 80 % of what is available now (estimates.py's model)
    triangles = (0.8 * available - estimates.MEMORY_BASE_MB) / (3.5 * estimates.MEMORY_PER_UNKNOWN_MB["P1b"])
    mesh_size = (750.0 * 540.0 / (3 ** 0.5 / 4 * triangles)) ** 0.5
    case = make_case(tmp_path, **{"geometry.fluid.mesh_size": mesh_size})
    out = tmp_path / "out"
    # a FreeFem++ that fails every mesh step: should the check let the batch through, nothing this large runs
    fake = make_fake_freefem(tmp_path, "mesh", None, "sys.exit(1)")
    res = _fsi(["sweep", str(case), "--vary", "penalization.epsilon=1e-3,1e-4,1e-5", "--out", str(out), "--jobs", "3",
                "--force"], env={"FREEFEM": fake})
    assert res.returncode == 2, res.stderr
    line = _one_error_line(res.stderr, "--jobs")
    assert "3 points at once" in line and "fsi check's estimate" in line, line
    assert not out.exists()


# ------------------------------------------------------------------ the size of a sweep, counted first
TEN_KEYS = {"fluid.viscosity": 0.0703, "fluid.density": 1.25, "structure.young_modulus": 2.3e8,
            "structure.density": 160.0, "penalization.epsilon": 1e-3, "coupling.tolerance": 1e-2,
            "coupling.relaxation": 0.5, "output.magnification": 50.0, "run.step_timeout": 600.0,
            "run.residual_warning": 1e-8}


def test_ten_keys_of_ten_values_are_refused_before_any_point_is_planned(tmp_path):
    varies = []
    for key, base in TEN_KEYS.items():
        varies += ["--vary", f"{key}=" + ",".join(repr(base * (1 + i / 20)) for i in range(10))]
    out = tmp_path / "out"
    res = _fsi(["sweep", str(make_case(tmp_path)), *varies, "--out", str(out)])
    assert res.returncode == 2, res.stderr
    line = _one_error_line(res.stderr, "--vary")
    assert "10,000,000,000 points" in line and "at most 10,000" in line, line
    assert not out.exists()


def test_the_point_cap_is_counted_from_the_value_counts():
    batch.check_count(batch.MAX_POINTS, "--vary")
    with pytest.raises(CaseError, match="--vary: 10,001 points"):
        batch.check_count(batch.MAX_POINTS + 1, "--vary")


def test_a_study_and_an_eps_sweep_have_the_same_cap(tmp_path):
    many = ",".join(str(i) for i in range(1, 10_002))  # 10 001 values, short: one argument is at most 128 kB
    # a FreeFem++ that fails every mesh step: should the cap let the batch through, nothing runs for long
    fake = {"FREEFEM": make_fake_freefem(tmp_path, "mesh", None, "sys.exit(1)")}
    res = _fsi(["sweep-eps", str(make_case(tmp_path)), "--eps", many, "--out", str(tmp_path / "a")], fake)
    assert res.returncode == 2 and "--eps: 10,001 points" in res.stderr, res.stderr[-2000:]
    res = _fsi(["study", str(make_case(tmp_path)), "--vary", f"penalization.epsilon={many}", "--out",
                str(tmp_path / "b")], fake)
    assert res.returncode == 2 and "--vary: 10,001 points" in res.stderr, res.stderr[-2000:]
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


# ------------------------------------------------------------------ two batches into one folder
HANG_UNLESS_FIRST = (
    "import json\n"
    "eps = json.loads(pathlib.Path('../run.json').read_text())['case']['penalization']['epsilon']\n"
    "if eps != 1e-3:\n"
    "    time.sleep(120)"
)


def test_a_second_sweep_into_a_busy_folder_is_refused_naming_the_holder_and_leaves_the_index_alone(tmp_path):
    fake = make_fake_freefem(tmp_path, "fluid", 0, HANG_UNLESS_FIRST)
    case = make_case(tmp_path, **PER_STEP)
    out = tmp_path / "out"
    args = ["sweep", str(case), "--vary", "penalization.epsilon=1e-3,1e-4", "--out", str(out), "--jobs", "2", *LEAN]
    first = _start(args, {"FREEFEM": fake})
    try:
        _until(lambda: processes_running(fake, "fluid.edp -k 0") and any(out.rglob("summary.json")), first,
               "the first sweep running, one point finished")
        # the same sweep again, and one with other values: neither may touch the folder the first one holds
        for again in (args, [*args[:3], "penalization.epsilon=1e-3,1e-5", *args[4:]]):
            res = _fsi(again, {"FREEFEM": fake})
            assert res.returncode == 2, res.stderr
            line = _one_error_line(res.stderr, "--out")
            assert f"held by pid {first.pid}" in line, line
        os.kill(first.pid, signal.SIGTERM)
        first.communicate(timeout=ENDED)
    finally:
        _end(first, str(tmp_path))
    assert first.returncode == 130
    points = {p["params"]["penalization.epsilon"]: p["status"]
              for p in json.loads((out / "manifest.json").read_text())["points"]}
    assert points == {1e-3: "converged", 1e-4: "interrupted"}  # the first sweep's index, whole and true


# ------------------------------------------------------------------ schedulers that are not schedulers
class _Listener:
    """A TCP listener on 127.0.0.1 that accepts and then misbehaves in one way."""

    def __init__(self, behaviour: str):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.port = self.sock.getsockname()[1]
        self.behaviour = behaviour
        self.conns: list[socket.socket] = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(conn)
            try:
                if self.behaviour == "http":
                    conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
                elif self.behaviour == "ssh":
                    conn.sendall(b"SSH-2.0-OpenSSH_9.2p1 Debian-2\r\n")
                elif self.behaviour == "huge":  # Dask's framing, announcing 8 GB
                    conn.sendall((8 << 30).to_bytes(8, "little"))
                elif self.behaviour == "closes":
                    conn.close()
            except OSError:
                pass

    def close(self) -> None:
        self.sock.close()
        for conn in self.conns:
            conn.close()


@pytest.mark.parametrize("behaviour, says", [
    ("silent", "sends no Dask handshake within"),  # a port that accepts and never answers
    ("http", "does not speak Dask's protocol (it began with b'HTTP/1.1')"),
    ("ssh", "does not speak Dask's protocol (it began with b'SSH-2.0-')"),
    ("huge", "does not speak Dask's protocol"),
    ("closes", "closed the connection without a Dask handshake"),
])
def test_a_scheduler_address_that_is_not_a_scheduler_is_exit_2_within_the_timeouts(tmp_path, behaviour, says):
    listener = _Listener(behaviour)
    out = tmp_path / "out"
    try:
        res = _fsi(["sweep", str(make_case(tmp_path)), "--vary", "penalization.epsilon=1e-3", "--out", str(out),
                    "--executor", "dask", "--scheduler", f"tcp://127.0.0.1:{listener.port}"])
    finally:
        listener.close()
    assert res.returncode == 2, res.stderr
    assert says in _one_error_line(res.stderr, "--scheduler")
    assert not out.exists()


@pytest.mark.parametrize("address, says", [
    ("tls://127.0.0.1:8786", "tls:// needs TLS certificates"),
    ("tcp://a..b:8786", "is not a host name"),
    ("tcp://[::::]:8786", "is not an IPv6 address"),
    ("tcp://127.0.0.1:0", "port 0 is not between 1 and 65535"),
    ("ws://127.0.0.1:8786", "ws:// is not a protocol"),
    ("tcp://127.0.0.1:8786\n", "is not tcp://HOST:PORT"),
])
def test_a_malformed_scheduler_address_is_exit_2_naming_it(tmp_path, address, says):
    res = CliRunner().invoke(main, ["sweep", str(make_case(tmp_path)), "--vary", "penalization.epsilon=1e-3",
                                    "--out", str(tmp_path / "out"), "--executor", "dask", "--scheduler", address])
    assert res.exit_code == 2, res.output
    assert says in _one_error_line(res.output, "--scheduler")
    assert not (tmp_path / "out").exists()


def test_doctor_names_a_scheduler_port_that_never_answers():
    listener = _Listener("silent")
    try:
        res = _fsi(["doctor", "--scheduler", f"tcp://127.0.0.1:{listener.port}"])
    finally:
        listener.close()
    assert res.returncode == 2, res.stdout + res.stderr
    assert "sends no Dask handshake" in res.stdout and "internal error" not in res.stderr


# ------------------------------------------------------------------ repeated signals, FIFOs
@pytest.mark.parametrize("signals", [(signal.SIGTERM, signal.SIGTERM), (signal.SIGTERM, signal.SIGINT),
                                     (signal.SIGINT, signal.SIGINT, signal.SIGTERM)],
                         ids=["term-term", "term-int", "int-int-term"])
def test_a_second_signal_hurries_the_shutdown_and_the_index_is_still_written(tmp_path, signals):
    fake = make_fake_freefem(tmp_path, "fluid", 0, HANG_UNLESS_FIRST)
    out = tmp_path / "out"
    proc = _start(["sweep", str(make_case(tmp_path, **PER_STEP)), "--vary", "penalization.epsilon=1e-3,1e-4,1e-5",
                   "--out", str(out), "--jobs", "2", *LEAN], {"FREEFEM": fake})
    try:
        _until(lambda: len(processes_running(fake, "fluid.edp -k 0")) >= 2
               and any(out.rglob("summary.json")), proc, "one point finished, two hanging")
        for sig in signals:  # back to back: the later ones land in the shutdown of the first
            os.kill(proc.pid, sig)
        _, err = proc.communicate(timeout=ENDED)
    finally:
        _end(proc, str(tmp_path))
    assert proc.returncode == 130, err.decode()
    assert err.decode().rstrip().endswith("fsi: error: interrupted")
    manifest = json.loads((out / "manifest.json").read_text())
    statuses = {p["params"]["penalization.epsilon"]: p["status"] for p in manifest["points"]}
    assert statuses == {1e-3: "converged", 1e-4: "interrupted", 1e-5: "interrupted"}, statuses
    assert (out / "sweep.csv").read_text().count("\n") == 4


def test_a_fifo_planted_as_a_points_summary_is_not_waited_on(tmp_path):
    """A sweep run again reads the summaries of its points: one that is a FIFO held the point's
    thread in open() for ever, and with it the interrupt that waited for that thread."""
    case = make_case(tmp_path)
    out = tmp_path / "out"
    args = ["sweep", str(case), "--vary", "penalization.epsilon=1e-3,1e-4", "--out", str(out), "--jobs", "2", *LEAN]
    assert _fsi(args).returncode == 0
    planted = next(out.glob("epsilon=0.001-*")) / "summary.json"
    planted.unlink()
    os.mkfifo(planted)
    res = _fsi(args)
    assert res.returncode == 0, res.stderr
    assert "2/2 points converged (1 already done)" in res.stdout  # the planted one ran again
    assert json.loads(planted.read_text())["status"] == "converged"


# ------------------------------------------------------------------ a full disk
# Run inside a user and mount namespace of its own (unshare), where the user may mount a small
# tmpfs whether it is root or not: the same test runs as root and as an unprivileged user.
FILL_LEVELS = r"""
import json, os, subprocess, sys
disk, case, python, root = sys.argv[1:5]
subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", disk], check=True)

def fill(leave):
    for entry in os.listdir(disk):
        subprocess.run(["rm", "-rf", os.path.join(disk, entry)], check=True)
    st = os.statvfs(disk)
    with open(os.path.join(disk, "filler"), "wb") as f:
        f.write(bytes(max(0, st.f_bavail * st.f_frsize - leave)))

def run():
    res = subprocess.run([python, "-m", "fsi_cli", "run", case, "--out", os.path.join(disk, "r"), "--quiet"],
                         capture_output=True, text=True, cwd=root, env={**os.environ, "PYTHONPATH": root})
    return res.returncode, (res.stderr.strip().splitlines() or [""])[-1]

fill(1 << 30)
code, line = run()
need = sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(os.path.join(disk, "r")) for f in fs)
levels = [[0, code, line]]
for level in range(15):  # from nothing free to more than the run writes
    fill(need * level // 10)
    levels.append([need * level // 10, *run()])
print(json.dumps(levels))
"""


def _as_user() -> list[str]:
    users = ["self"]
    if os.geteuid() == 0:
        users.append("nobody")  # an unprivileged user, where the test runs as root
    return users


@pytest.mark.parametrize("user", _as_user())
def test_a_full_disk_is_exit_5_naming_the_file_at_every_fill_level(user):
    """FreeFem++ does not check its writes: on a full disk its outputs are empty or short, which read
    as a FreeFEM failure (exit 4) until the free space is looked at."""
    import shutil
    import tempfile

    work = Path(tempfile.mkdtemp(prefix="fsi-full-disk-", dir="/var/tmp"))
    try:
        work.chmod(0o755)  # readable by the unprivileged user
        (work / "disk").mkdir()
        case = make_case(work, **{"output.pictures": False})
        case.chmod(0o644)
        helper = work / "fill_levels.py"
        helper.write_text(FILL_LEVELS)
        argv = ["unshare", "--user", "--map-root-user", "--mount", sys.executable, str(helper), str(work / "disk"),
                str(case), sys.executable, str(ROOT)]
        if user != "self":
            probe = subprocess.run(["runuser", "-u", user, "--", sys.executable, "-c", "pass"], capture_output=True,
                                   text=True, timeout=60)
            if probe.returncode != 0:
                pytest.skip(f"{user} cannot run this Python ({sys.executable}): {probe.stderr.strip()[-200:]}")
            argv = ["runuser", "-u", user, "--", *argv]
        res = subprocess.run(argv, capture_output=True, text=True, timeout=600, env={**os.environ, "HOME": str(work)})
        if res.returncode != 0 and "unshare" in res.stderr and "mount" not in res.stderr.lower():
            pytest.skip(f"cannot make a user and mount namespace here: {res.stderr.strip()[-300:]}")
        assert res.returncode == 0, res.stderr[-3000:]
        levels = json.loads(res.stdout)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    free, code, line = levels[0]
    assert code == 0, line  # with room, the run converges
    print("free bytes -> exit code:", {f: c for f, c, _ in levels[1:]})
    for free, code, line in levels[1:]:
        assert code in (0, 5), (free, code, line)
        if code == 5:
            assert line.startswith(f"fsi: error: cannot write {work}/disk/") and "No space left on device" in line, \
                (free, line)
    assert [c for _, c, _ in levels[1:]].count(5) >= 6, levels  # the fill levels did reach the FreeFEM steps
