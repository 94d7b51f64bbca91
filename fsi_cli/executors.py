"""Where a batch's points run (`--executor`). (About 380 lines: three backends behind one small
interface, with the shared-folder check they all need.)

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

import concurrent.futures as cf
import logging
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

from . import files, freefem
from .errors import CaseError, IOFailure

KINDS = ("threads", "dask", "slurm")
CONNECT_SECONDS = 5        # an existing scheduler that has not answered by then is not there
STOP_SECONDS = 30          # after an interrupt, how long the driver waits for points on workers to end
SLURM_DEFAULTS = {"cores": 1, "processes": 1, "memory": "4GB", "walltime": "01:00:00"}
_SCHEDULER = re.compile(r"(tcp|tls)://([A-Za-z0-9.-]{1,253}|\[[0-9A-Fa-f:.]{2,45}\]):([0-9]{1,5})")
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
        found = _SCHEDULER.fullmatch(scheduler)
        if not found or not 0 < int(found[3]) < 65536:
            raise CaseError("--scheduler", f"{scheduler[:80]!r} is not tcp://HOST:PORT")
    return Spec(kind, scheduler, slurm)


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
class Backend:
    """Threads of this process."""

    kind = "threads"
    needs_token = False

    def __init__(self, jobs: int):
        self.slots = max(1, jobs)
        self.threads = 1 if jobs > 1 else None  # FreeFem++'s BLAS threads per point: one core each when sharing
        self._pool = cf.ThreadPoolExecutor(max_workers=self.slots)

    def submit(self, fn, *args, **kwargs) -> cf.Future:
        return self._pool.submit(fn, *args, **kwargs)

    def stop_running(self) -> None:
        stop_here()

    def allow(self) -> None:
        allow_here()

    @property
    def stop_seconds(self) -> float | None:
        return None  # the points are ours: their threads end once their children are dead

    def abandon(self, futures) -> None:
        for fut in futures:
            fut.cancel()

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)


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
        distributed = _import_distributed()
        _quiet_dask()
        self.cluster = None
        if scheduler:
            try:
                self.client = distributed.Client(scheduler, timeout=CONNECT_SECONDS)
            except (OSError, TimeoutError) as exc:
                raise CaseError("--scheduler", f"cannot reach a Dask scheduler at {scheduler}: {exc}") from None
            # an existing cluster runs as many points at once as it has worker threads
            self.slots = max(jobs, sum(self.client.nthreads().values()))
        else:
            self.cluster = distributed.LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                                    host="127.0.0.1", dashboard_address=None,
                                                    silence_logs=logging.CRITICAL, preload=["fsi_cli.executors"])
            self.client = distributed.Client(self.cluster)
            self.slots = jobs
        self.threads = 1 if self.slots > 1 or scheduler else None
        self._executor = self.client.get_executor(pure=False)

    def submit(self, fn, *args, **kwargs) -> cf.Future:
        return self._executor.submit(fn, *args, **kwargs)

    def _everywhere(self, fn) -> None:
        try:
            self.client.run(fn, on_error="ignore")
        except Exception:  # noqa: BLE001 - a worker lost meanwhile: its points end with it
            pass

    def stop_running(self) -> None:
        self._everywhere(stop_here)

    def allow(self) -> None:
        # an existing cluster outlives the batch: its workers must take the next one's points
        self._everywhere(allow_here)

    @property
    def stop_seconds(self) -> float | None:
        return STOP_SECONDS

    def abandon(self, futures) -> None:
        for fut in futures:
            fut.cancel()  # cancels the Dask task too

    def close(self) -> None:
        for closing in (self.client, self.cluster):
            if closing is not None:
                try:
                    closing.close()
                except Exception:  # noqa: BLE001 - closing after a lost worker may complain; nothing is left to save
                    pass


class SlurmBackend(DaskBackend):
    kind = "slurm"

    def __init__(self, jobs: int, settings: dict | None, log_dir: Path):
        _import_distributed()
        _quiet_dask()
        try:
            import dask
            from dask_jobqueue import SLURMCluster
        except ImportError:
            raise CaseError("--executor", f"slurm needs dask-jobqueue: {_EXTRA_HINT}") from None
        if shutil.which("sbatch") is None:
            raise CaseError("--executor", "slurm: sbatch is not on the PATH (run the batch on a Slurm login node)")
        kwargs = slurm_settings(settings, dask.config.get("jobqueue.slurm", default={}) or {})
        try:
            log_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise IOFailure.from_os(exc, log_dir) from None
        self.cluster = SLURMCluster(**kwargs, python=sys.executable, log_directory=str(log_dir),
                                    job_script_prologue=_same_fsi_prologue(),
                                    scheduler_options={"dashboard_address": None})
        try:
            _test_submission(self.cluster.job_script(), log_dir)
        except CaseError:
            self.cluster.close()
            raise
        # --jobs is the number of points at once: workers, packed `processes` to a Slurm job
        self.cluster.scale(jobs)
        self.client = __import__("distributed").Client(self.cluster)
        self.slots = jobs
        self.threads = 1
        self._executor = self.client.get_executor(pure=False)


def _test_submission(script: str, log_dir: Path) -> None:
    """Ask Slurm whether it would take the workers' job (partition, account, walltime, memory)
    without submitting it: a job it refuses would otherwise leave the batch waiting for workers
    that never come."""
    path = log_dir / "worker-job.sh"
    try:
        path.write_text(script)
        res = subprocess.run(["sbatch", "--test-only", str(path)], capture_output=True, text=True, timeout=60)
    except OSError as exc:
        raise IOFailure.from_os(exc, path) from None
    except subprocess.TimeoutExpired:
        raise CaseError("--executor", "slurm: sbatch did not answer within 60 s (is the controller up? sinfo)") from None
    if res.returncode != 0:
        errors = [line for line in res.stderr.splitlines() if line.strip()] or [f"sbatch exited {res.returncode}"]
        raise CaseError("run.slurm", f"Slurm refuses the workers' job ({errors[0].strip()[:200]}); "
                                     f"the job script is {path}")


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
    import fsi_cli

    root = Path(fsi_cli.__file__).resolve().parent.parent
    if "site-packages" in root.parts or "dist-packages" in root.parts:
        return []
    quoted = "'" + str(root).replace("'", "'\\''") + "'"
    return [f"export PYTHONPATH={quoted}${{PYTHONPATH:+:$PYTHONPATH}}"]


def open_backend(spec: Spec, jobs: int, folder: Path) -> Backend:
    if spec.kind == "dask":
        return DaskBackend(jobs, spec.scheduler)
    if spec.kind == "slurm":
        return SlurmBackend(jobs, spec.slurm, Path(folder) / ".slurm")
    return Backend(jobs)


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
                with distributed.Client(scheduler, timeout=CONNECT_SECONDS) as client:
                    n = len(client.nthreads())
                rows.append(("dask", True, f"scheduler {scheduler} answers, {n} workers"))
            except (OSError, TimeoutError) as exc:
                rows.append(("dask", False, f"scheduler {scheduler} does not answer: {exc}"))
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
