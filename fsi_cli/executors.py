"""Where a batch's points run (`--executor`): three backends behind one abstract interface
(Backend), with the shared-folder check they all need.

threads  threads of this process, the default: a point's work is in its FreeFem++ children.
dask     the workers of a Dask cluster: the one at --scheduler tcp://HOST:PORT, or a LocalCluster
         of --jobs worker processes started for the batch and closed after it.
slurm    Dask workers that Slurm runs as batch jobs (dask-jobqueue's SLURMCluster), asked for with
         the case's [run.slurm] table over Dask's own jobqueue configuration (~/.config/dask).

Every backend hands out concurrent.futures futures, so that batch.run_points drives all three
alike. A point's inputs and outputs live in the batch's folder, which a worker must see at the same
path (a shared filesystem): the first point each worker process takes checks a token the driver
wrote there. Dask and dask-jobqueue are the optional extra `cluster`, imported only when asked for.
"""

from __future__ import annotations

import abc
import concurrent.futures as cf
import ipaddress
import logging
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path

from . import files, freefem
from .errors import CaseError, IOFailure

KINDS = ("threads", "dask", "slurm")
CONNECT_SECONDS = 5        # an existing scheduler that has not answered by then is not there
# Dask's own timeout bounds the TCP connect, not the handshake after it: a port that accepts and
# never answers (an HTTP server) held the Client for minutes, and one that answers with anything but
# Dask's framing (SSH's banner) had it allocate what the first 8 bytes announced. fsi reads the
# scheduler's first frame itself, bounded, before Dask does, and bounds the whole Client start too.
HANDSHAKE_BYTES = 1 << 20  # a scheduler's handshake is a few hundred bytes
CLIENT_SECONDS = 20        # the Client's whole start (connect, handshake, first exchange)
STOP_SECONDS = 30          # after an interrupt, how long the driver waits for points on workers to end
SLURM_DEFAULTS = {"cores": 1, "processes": 1, "memory": "4GB", "walltime": "01:00:00"}
_SCHEDULER = re.compile(r"([a-z]{2,10})://(.{1,255}):([0-9]{1,5})")
_HOST_LABEL = re.compile(r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?")
_EXTRA_HINT = "pip install 'fsi-cli[cluster]'"


@dataclass(frozen=True)
class Spec:
    """What the command line asked for; `slurm` is the case's [run.slurm] table (None: not given)."""

    kind: str = "threads"
    scheduler: str | None = None
    slurm: dict | None = field(default=None, hash=False)


def parse_spec(kind: str, scheduler: str | None, slurm: dict | None = None) -> Spec:
    if kind not in KINDS:
        raise CaseError("--executor", f"{kind!r}: choose one of {', '.join(KINDS)}")
    if scheduler is not None:
        if kind != "dask":
            raise CaseError("--scheduler", "is the address of a Dask scheduler: give it with --executor dask")
        scheduler_address(scheduler)
    return Spec(kind, scheduler, slurm)


def scheduler_address(text: str) -> tuple[str, int]:
    """(host, port) of a --scheduler tcp://HOST:PORT, checked before Dask sees it: Dask turns a
    malformed host into an encoding error and tls:// without certificates into a TypeError."""
    found = _SCHEDULER.fullmatch(text)
    if not found:
        raise CaseError("--scheduler", f"{text[:80]!r} is not tcp://HOST:PORT")
    scheme, host, port = found[1], found[2], int(found[3])
    if scheme != "tcp":
        why = ("needs TLS certificates, which fsi does not configure" if scheme == "tls"
               else "is not a protocol fsi talks to a scheduler with")
        raise CaseError("--scheduler", f"{text[:80]!r}: {scheme}:// {why}; give tcp://HOST:PORT")
    if not 0 < port < 65536:
        raise CaseError("--scheduler", f"{text[:80]!r}: port {port} is not between 1 and 65535")
    if host.startswith("["):
        try:
            ip = ipaddress.IPv6Address(host[1:-1] if host.endswith("]") else "")
        except ValueError:
            raise CaseError("--scheduler", f"{text[:80]!r}: {host[:60]!r} is not an IPv6 address") from None
        return str(ip), port
    if len(host) > 253 or not all(_HOST_LABEL.fullmatch(label) for label in host.split(".")):
        raise CaseError("--scheduler", f"{text[:80]!r}: {host[:60]!r} is not a host name or an IPv4 address")
    return host, port


def _probe_scheduler(address: str) -> None:
    """Refuse what is not a Dask scheduler before Dask's Client talks to it. A scheduler sends its
    handshake as soon as a connection opens, led by the 8-byte length of the frames that follow."""
    host, port = scheduler_address(address)
    try:
        with socket.create_connection((host, port), timeout=CONNECT_SECONDS) as sock:
            sock.settimeout(CONNECT_SECONDS)
            head = b""
            while len(head) < 8:
                chunk = sock.recv(8 - len(head))
                if not chunk:
                    raise CaseError("--scheduler", f"{address} closed the connection without a Dask handshake; "
                                                   "is it a Dask scheduler's port?")
                head += chunk
    except socket.timeout:
        raise CaseError("--scheduler", f"{address} accepts connections but sends no Dask handshake within "
                                       f"{CONNECT_SECONDS} s; is it a Dask scheduler's port?") from None
    except OSError as exc:
        raise CaseError("--scheduler", f"cannot reach a Dask scheduler at {address}: "
                                       f"{exc.strerror or type(exc).__name__}") from None
    announced = int.from_bytes(head, "little")
    if not 8 <= announced <= HANDSHAKE_BYTES:
        raise CaseError("--scheduler", f"{address} does not speak Dask's protocol (it began with {head[:8]!r}); "
                                       "is it a Dask scheduler's port?")


def _bounded(call, seconds: float):
    """call() in a daemon thread, waited for at most `seconds`: a Dask call has no timeout of its
    own, and one a stalled scheduler never answers must not hold the driver. TimeoutError if late."""
    result: list = []

    def run() -> None:
        try:
            result.append((True, call()))
        except BaseException as exc:  # noqa: BLE001 - handed to the waiting thread
            result.append((False, exc))

    worker = threading.Thread(target=run, name="fsi-dask-call", daemon=True)
    worker.start()
    worker.join(seconds)
    if not result:
        raise TimeoutError(f"no answer within {seconds:g} s")
    ok, value = result[0]
    if not ok:
        raise value
    return value


def connect(address: str):
    """A distributed.Client of the scheduler at `address`, or a CaseError under --scheduler with
    the reason, within CONNECT_SECONDS for the probe and CLIENT_SECONDS for the Client."""
    distributed = _import_distributed()
    _quiet_dask()
    _probe_scheduler(address)
    try:
        # a Client that hangs after the handshake is left behind in its thread, not waited for
        return _bounded(lambda: distributed.Client(address, timeout=CONNECT_SECONDS), CLIENT_SECONDS)
    except TimeoutError:
        raise CaseError("--scheduler", f"the Dask scheduler at {address} did not finish connecting within "
                                       f"{CLIENT_SECONDS} s") from None
    except Exception as exc:  # noqa: BLE001 - whatever the peer made Dask raise: the address is not usable
        reason = f"{type(exc).__name__}: {exc}".splitlines()[0][:200]
        raise CaseError("--scheduler", f"cannot use the Dask scheduler at {address}: {reason}") from None


class FolderNotShared(IOFailure):
    """A worker does not see the batch's folder at the driver's path."""

    def __init__(self, folder, host: str, reason: str):
        super().__init__(folder, f"the worker on {host} does not see it ({reason}); every worker must see the "
                                 "batch folder at the same path, on a filesystem shared with the driver (docs/cluster.md)",
                         action="share")


# ------------------------------------------------------------------ on the worker
# Module state of the process a point runs in: the driver's for threads, a worker's for Dask.
_stop = threading.Event()
_seen_tokens: set[str] = set()
_seen_lock = threading.Lock()


def stop_here() -> None:
    """Refuse new points and end the FreeFem++ children of the running ones (they then write
    their "interrupted" summaries)."""
    _stop.set()
    freefem.stop_children()


def allow_here() -> None:
    _stop.clear()
    freefem.allow_children()


def dask_setup(worker) -> None:
    """Run by Dask in each LocalCluster worker process (preload): a terminal's Ctrl-C reaches the
    driver's whole process group, workers too, and a worker it killed would lose its point instead
    of letting the driver stop it and index it as interrupted."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def stopping() -> bool:
    return _stop.is_set()


def check_shared(token: tuple[str, str] | None) -> str | None:
    """None when this process sees the driver's token (path, value); else why not. Checked once
    per token and process: the folder does not come and go between two points."""
    if token is None:
        return None
    path, value = token
    with _seen_lock:
        if value in _seen_tokens:
            return None
    try:
        found = files.read_text(Path(path), 4096, encoding="ascii")
    except FileNotFoundError:
        return f"no {path}"
    except (OSError, UnicodeError) as exc:
        return f"cannot read {path}: {getattr(exc, 'strerror', None) or exc}"
    if found.strip() != value:
        return f"{path} holds another batch's token: the same path names another folder there"
    with _seen_lock:
        _seen_tokens.add(value)
    return None


def host() -> str:
    return socket.gethostname()


# ------------------------------------------------------------------ backends
class Backend(abc.ABC):
    """What batch.run_points needs of a place where points run. A backend is made in two steps:
    the constructor checks what it can without writing anything (a scheduler's answer, Slurm's
    verdict on the job), and `start` then starts what writes (a cluster, Slurm jobs and their
    logs), once the batch folder is made and locked. Its attributes: `kind` (its --executor
    name), `needs_token` (do its workers check the shared-folder token), `slots` (points at
    once) and `threads` (FreeFem++'s BLAS threads per point, None for the default)."""

    kind: str
    needs_token: bool = False
    slots: int = 1
    threads: int | None = None

    @abc.abstractmethod
    def start(self) -> None:
        """Start what writes: called once the batch folder exists and is locked."""

    @abc.abstractmethod
    def check_memory(self, point_mb: float, points: int) -> None:
        """Refuse (CaseError naming the option or key) points at once that the workers' memory cannot hold."""

    @abc.abstractmethod
    def submit(self, fn, *args, **kwargs) -> cf.Future:
        """Run fn(*args, **kwargs) on a worker: a concurrent.futures future of its result."""

    @abc.abstractmethod
    def stop_running(self) -> None:
        """After an interrupt: make every worker's running points stop (their FreeFem++ children killed)."""

    @abc.abstractmethod
    def allow(self) -> None:
        """Let the workers take points again (after stop_running)."""

    @property
    @abc.abstractmethod
    def stop_seconds(self) -> float | None:
        """How long the driver waits for stopped points to end (None: without limit)."""

    @abc.abstractmethod
    def abandon(self, futures) -> None:
        """Give up futures that have not finished."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the workers and what start made; safe after a failed start."""


def _check_machine_memory(slots: int, point_mb: float, points: int) -> None:
    from .case.estimates import available_memory_mb

    at_once = min(slots, points)
    have = available_memory_mb()
    if at_once * point_mb > have:
        fits = int(have // point_mb) if point_mb > 0 else at_once
        raise CaseError("--jobs", f"{at_once} points at once need about {at_once} x {_mb(point_mb)} = "
                                  f"{_mb(at_once * point_mb)} (fsi check's estimate per point), more than the "
                                  f"{_mb(have)} this machine has available; "
                                  + (f"use --jobs {fits} or fewer" if fits >= 1 else "no point fits"))


class ThreadBackend(Backend):
    """Threads of this process: a point's work is in its FreeFem++ children."""

    kind = "threads"

    def __init__(self, jobs: int):
        self.slots = max(1, jobs)
        self.threads = 1 if jobs > 1 else None  # FreeFem++'s BLAS threads per point: one core each when sharing
        self._pool = None

    def start(self) -> None:
        self._pool = cf.ThreadPoolExecutor(max_workers=self.slots)

    def check_memory(self, point_mb: float, points: int) -> None:
        _check_machine_memory(self.slots, point_mb, points)

    def submit(self, fn, *args, **kwargs) -> cf.Future:
        return self._pool.submit(fn, *args, **kwargs)

    def stop_running(self) -> None:
        stop_here()

    def allow(self) -> None:
        allow_here()

    @property
    def stop_seconds(self) -> float | None:
        return STOP_SECONDS  # a point's thread ends once its child is dead; one that does not is left

    def abandon(self, futures) -> None:
        for fut in futures:
            fut.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)


def _mb(mb: float) -> str:
    return f"{mb / 1024:,.1f} GB" if mb >= 1024 else f"{mb:,.0f} MB"


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise CaseError("--executor", f"dask is not installed: {_EXTRA_HINT}") from None
    return distributed


def _quiet_dask() -> None:
    # a worker lost on purpose (a test, a preempted job) is reported by the batch, once
    for name in ("distributed", "distributed.nanny", "distributed.scheduler", "distributed.worker", "dask_jobqueue"):
        logging.getLogger(name).setLevel(logging.CRITICAL if name != "dask_jobqueue" else logging.ERROR)


class DaskBackend(Backend):
    kind = "dask"
    needs_token = True

    def __init__(self, jobs: int, scheduler: str | None = None):
        _import_distributed()
        _quiet_dask()
        self.cluster = None
        self.client = None
        self._executor = None
        self.scheduler = scheduler
        self.slots = jobs
        if scheduler:
            self.client = connect(scheduler)
            # an existing cluster runs as many points at once as it has worker threads
            try:
                self.slots = max(jobs, sum(_bounded(self.client.nthreads, CLIENT_SECONDS).values()))
            except Exception as exc:  # noqa: BLE001 - a scheduler that answered the handshake and then not
                self.close()
                raise CaseError("--scheduler", f"the Dask scheduler at {scheduler} does not list its workers: "
                                               f"{type(exc).__name__}: {exc}".splitlines()[0][:300]) from None
        self.threads = 1 if self.slots > 1 or scheduler else None

    def check_memory(self, point_mb: float, points: int) -> None:
        if self.scheduler is None:  # a LocalCluster: its workers share this machine's memory
            return _check_machine_memory(self.slots, point_mb, points)
        try:
            workers = _bounded(lambda: self.client.scheduler_info(n_workers=-1), CLIENT_SECONDS).get("workers", {})
        except Exception:  # noqa: BLE001 - the limits are a courtesy check; the points will tell
            return
        for info in workers.values():
            limit, threads = info.get("memory_limit") or 0, info.get("nthreads") or 1
            if limit and threads * point_mb * 2**20 > limit:
                raise CaseError("--scheduler", f"the worker {str(info.get('id', '?'))[:80]} runs {threads} points at "
                                               f"once in a memory limit of {_mb(limit / 2**20)}, and a point needs "
                                               f"about {_mb(point_mb)} (fsi check's estimate)")

    def start(self) -> None:
        if self.client is None:
            import distributed

            self.cluster = distributed.LocalCluster(n_workers=self.slots, threads_per_worker=1, processes=True,
                                                    host="127.0.0.1", dashboard_address=None,
                                                    silence_logs=logging.CRITICAL, preload=["fsi_cli.executors"])
            self.client = distributed.Client(self.cluster)
        self._executor = self.client.get_executor(pure=False)

    def submit(self, fn, *args, **kwargs) -> cf.Future:
        return self._executor.submit(fn, *args, **kwargs)

    def _everywhere(self, fn) -> None:
        try:
            _bounded(lambda: self.client.run(fn, on_error="ignore"), STOP_SECONDS)
        except Exception:  # noqa: BLE001 - a worker lost meanwhile (or a stalled scheduler): its points end with it
            pass

    def stop_running(self) -> None:
        self._everywhere(stop_here)

    @property
    def stop_seconds(self) -> float | None:
        return STOP_SECONDS

    def allow(self) -> None:
        # an existing cluster outlives the batch: its workers must take the next one's points
        self._everywhere(allow_here)

    def abandon(self, futures) -> None:
        for fut in futures:
            fut.cancel()  # cancels the Dask task too

    def close(self) -> None:
        for closing in (self.client, self.cluster):
            if closing is not None:
                try:
                    closing.close(timeout=STOP_SECONDS)
                except Exception:  # noqa: BLE001 - closing after a lost worker may complain; nothing is left to save
                    pass


class SlurmBackend(DaskBackend):
    kind = "slurm"

    def __init__(self, jobs: int, settings: dict | None, log_dir: Path):
        _import_distributed()
        _quiet_dask()
        try:
            import dask
            from dask_jobqueue import SLURMCluster  # noqa: F401
        except ImportError:
            raise CaseError("--executor", f"slurm needs dask-jobqueue: {_EXTRA_HINT}") from None
        if shutil.which("sbatch") is None:
            raise CaseError("--executor", "slurm: sbatch is not on the PATH (run the batch on a Slurm login node)")
        self.cluster = self.client = self._executor = None
        self.scheduler = None
        self.slots = jobs
        self.threads = 1
        self.log_dir = log_dir
        self.kwargs = slurm_settings(settings, dask.config.get("jobqueue.slurm", default={}) or {})
        self.kwargs.update(python=sys.executable, job_script_prologue=_same_fsi_prologue())
        # asked before the batch folder exists: a refused job leaves nothing behind
        _test_submission(_job_script(self.kwargs), self.kwargs)

    def check_memory(self, point_mb: float, points: int) -> None:
        from dask.utils import parse_bytes

        per_worker = parse_bytes(str(self.kwargs["memory"])) / self.kwargs["processes"] / 2**20
        if point_mb > per_worker:
            raise CaseError("run.slurm.memory", f"{self.kwargs['memory']} per job for {self.kwargs['processes']} "
                                                f"worker(s) leaves {_mb(per_worker)} to a point, which needs about "
                                                f"{_mb(point_mb)} (fsi check's estimate)")

    def start(self) -> None:
        from dask_jobqueue import SLURMCluster

        try:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise IOFailure.from_os(exc, self.log_dir) from None
        self.cluster = SLURMCluster(**self.kwargs, log_directory=str(self.log_dir),
                                    scheduler_options={"dashboard_address": None})
        # --jobs is the number of points at once: workers, packed `processes` to a Slurm job
        self.cluster.scale(self.slots)
        self.client = __import__("distributed").Client(self.cluster)
        self._executor = self.client.get_executor(pure=False)


def _job_script(kwargs: dict) -> str:
    """The workers' job script as SLURMCluster will write it, made without starting a scheduler
    or creating its log folder."""
    from dask_jobqueue.slurm import SLURMJob

    return SLURMJob("tcp://127.0.0.1:8786", name="fsi-test", log_directory=None, **kwargs).job_script()


def _test_submission(script: str, kwargs: dict) -> None:
    """Ask Slurm whether it would take the workers' job (partition, account, walltime, memory,
    cores) without submitting it: a job it refuses would otherwise leave the batch waiting for
    workers that never come. The script goes to a temporary folder, not the batch's."""
    asked = ", ".join(f"{k} {kwargs[k]}" for k in ("queue", "account", "cores", "memory", "walltime") if k in kwargs)
    with tempfile.TemporaryDirectory(prefix="fsi-slurm-test-") as tmp:
        path = Path(tmp) / "worker-job.sh"
        try:
            path.write_text(script)
            res = subprocess.run(["sbatch", "--test-only", str(path)], capture_output=True, text=True, timeout=60)
        except OSError as exc:
            raise IOFailure.from_os(exc, path) from None
        except subprocess.TimeoutExpired:
            raise CaseError("--executor", "slurm: sbatch did not answer within 60 s (is the controller up? "
                                          "sinfo)") from None
    if res.returncode != 0:
        errors = [line for line in res.stderr.splitlines() if line.strip()] or [f"sbatch exited {res.returncode}"]
        raise CaseError("run.slurm", f"Slurm refuses the workers' job ({errors[0].strip()[:200]}); it asks for {asked}")


def slurm_settings(case_table: dict | None, config: dict) -> dict:
    """SLURMCluster's arguments: the case's [run.slurm] over Dask's jobqueue.slurm configuration
    over fsi's defaults (one core and one point per job)."""
    names = ("queue", "account", "walltime", "memory", "interface", "cores", "processes")
    out = {}
    for name in names:
        value = (case_table or {}).get(name)
        if value is None:
            value = config.get(name)
        if value is None:
            value = SLURM_DEFAULTS.get(name)
        if value is not None:
            out[name] = value
    if out["processes"] > out["cores"]:
        raise CaseError("run.slurm.processes", f"{out['processes']} workers per job need at least as many cores "
                                               f"(cores is {out['cores']})")
    return out


def _same_fsi_prologue() -> list[str]:
    """A job's worker imports the driver's fsi_cli: a checkout that is not installed (a developer's)
    goes on PYTHONPATH; an installed one is found by the same Python anyway."""
    root = Path(__file__).resolve().parent.parent
    if "site-packages" in root.parts or "dist-packages" in root.parts:
        return []
    quoted = "'" + str(root).replace("'", "'\\''") + "'"
    return [f"export PYTHONPATH={quoted}${{PYTHONPATH:+:$PYTHONPATH}}"]


def open_backend(spec: Spec, jobs: int, folder: Path) -> Backend:
    """The backend of `spec`, checked but not started (see Backend)."""
    if spec.kind == "dask":
        return DaskBackend(jobs, spec.scheduler)
    if spec.kind == "slurm":
        return SlurmBackend(jobs, spec.slurm, Path(folder) / ".slurm")
    return ThreadBackend(jobs)


def write_token(folder: Path) -> tuple[Path, str]:
    value = secrets.token_hex(16)
    path = Path(folder) / f".fsi-shared-{value[:12]}"
    try:
        path.write_text(value + "\n", encoding="ascii")
    except OSError as exc:
        raise IOFailure.from_os(exc, path) from None
    return path, value


# ------------------------------------------------------------------ fsi doctor
def report(scheduler: str | None = None) -> list[tuple[str, bool, str]]:
    """(executor, usable, why) for each executor on this machine."""
    rows = [("threads", True, f"{os.cpu_count()} cores here")]
    try:
        import distributed
    except ImportError:
        distributed = None
        rows.append(("dask", False, f"not installed: {_EXTRA_HINT}"))
    if distributed is not None:
        if scheduler is None:
            rows.append(("dask", True, f"distributed {distributed.__version__}: a LocalCluster, or --scheduler"))
        else:
            _quiet_dask()
            try:
                client = connect(scheduler)
                try:
                    n = len(client.nthreads())
                finally:
                    client.close()
                rows.append(("dask", True, f"scheduler {scheduler} answers, {n} workers"))
            except CaseError as exc:
                rows.append(("dask", False, f"scheduler {scheduler} does not answer: {exc.reason}"))
            except Exception as exc:  # noqa: BLE001 - a scheduler that connected, then failed: not usable
                rows.append(("dask", False, f"scheduler {scheduler} does not answer: {type(exc).__name__}"))
    try:
        import dask_jobqueue
    except ImportError:
        dask_jobqueue = None
    sbatch = shutil.which("sbatch")
    if dask_jobqueue is None:
        rows.append(("slurm", False, f"dask-jobqueue not installed: {_EXTRA_HINT}"))
    elif sbatch is None:
        rows.append(("slurm", False, "sbatch is not on the PATH"))
    else:
        ok, how = _slurm_controller()
        rows.append(("slurm", ok, f"{sbatch}; {how}"))
    return rows


def _slurm_controller() -> tuple[bool, str]:
    try:
        res = subprocess.run(["sinfo", "-h", "-o", "%P %a %D %T"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError) as exc:
        return False, f"sinfo failed: {exc}"
    if res.returncode != 0:
        return False, "the controller does not answer: " + (res.stderr.strip().splitlines() or ["sinfo failed"])[-1][:160]
    parts = res.stdout.strip().splitlines()
    return bool(parts), ("partitions: " + "; ".join(parts[:4])) if parts else "the controller has no partition"
