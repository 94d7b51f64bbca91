"""Running many points (case, folder) at once, for sweeps and studies.

Each point runs in its own folder; a point that fails records its status and
error instead of stopping the others. Where the points run is an executor
(fsi_cli/executors.py): threads of this process by default (the work is in the
FreeFem++ child processes), or the workers of a Dask cluster, local or on Slurm.
Whatever runs them, only this process (the driver) sees their outcomes and
indexes them; a worker writes nothing but its point's folder.
"""

from __future__ import annotations

import contextlib
import contextvars
import csv
import json
import math
import os
import queue as queues
import stat
import threading
import time
from concurrent.futures import wait as wait_futures
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from . import executors, files, pipeline, protocol, runlock
from .runner import folder as run_folder
from .case import Case
from .errors import EXIT_FREEFEM, CaseError, FsiError, IOFailure
from .results import INVALID, status_exit_code, worst_exit_code
from .runner.loop import DIVERGED

FINISHED = ("converged", INVALID, "not_converged") + DIVERGED
MESH_CACHE = ".meshes"  # in a sweep's or a study's folder: the mesh steps its points share
EXIT_INTERRUPTED = 130  # what a shell reports for a command ended by SIGINT
BATCH_LOCK = "batch.lock"  # in a batch's folder: held by the one fsi process running a batch there
MAX_POINTS = 10_000  # points of one batch: a sweep's index and its planning grow with them
SUMMARY_BYTES = 16 << 20  # a summary.json or run.json read back; fsi's own are a few kB


@dataclass
class Point:
    label: str
    case: Case
    folder: Path
    params: dict = field(default_factory=dict)


@dataclass
class Outcome:
    point: Point
    summary: dict
    skipped: bool = False

    @property
    def status(self) -> str:
        return self.summary.get("status", "freefem_failed")

    def exit_code(self, accept_invalid: bool = False) -> int:
        return status_exit_code(self.status, accept_invalid)


class Interrupted(KeyboardInterrupt):
    """The batch was interrupted (Ctrl-C, SIGTERM): `outcomes` holds every point, in order, the
    finished ones as they ended and the others with the status "interrupted", so that the caller
    can still index what finished before it lets the interrupt end the command."""

    def __init__(self, outcomes: list[Outcome]):
        super().__init__()
        self.outcomes = outcomes


def check_count(count: int, key: str) -> None:
    """Refuse a batch of more than MAX_POINTS points, from its count alone: before any is planned."""
    if count > MAX_POINTS:
        raise CaseError(key, f"{count:,} points (the product of the value counts); a batch has at most "
                             f"{MAX_POINTS:,}: split it into several")


def read_json_file(path: Path):
    """A JSON file of a point's folder, or None: never waits on a FIFO or a device planted at its
    name (opened without blocking, and only a regular file is read), never reads more than
    SUMMARY_BYTES. A shared folder is input like any other."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW | os.O_CLOEXEC)
    except (OSError, ValueError):
        return None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode) or info.st_size > SUMMARY_BYTES:
            return None
        data = os.read(fd, SUMMARY_BYTES + 1)
    except OSError:
        return None
    finally:
        os.close(fd)
    try:
        return json.loads(data.decode("utf-8"))
    except (ValueError, RecursionError):
        return None


def finished_summary(point: Point) -> dict | None:
    """The summary of a previous run of this very point (same case), if it ran to an end."""
    summary = read_json_file(point.folder / protocol.SUMMARY)
    started = read_json_file(point.folder / protocol.RUN_MARK)
    if not isinstance(summary, dict) or not isinstance(started, dict) or "case" not in started:
        return None
    started = started["case"]
    if summary.get("status") in FINISHED and _identity(started) == _identity(point.case.model_dump(mode="json")):
        return summary
    return None


def _identity(dump) -> object:
    """A case as far as its results go: where it runs ([run.slurm]) is not part of it, so that a
    sweep begun on threads finishes on Slurm, and folders run before the table existed count."""
    if isinstance(dump, dict) and isinstance(dump.get("run"), dict) and "slurm" in dump["run"]:
        dump = {**dump, "run": {k: v for k, v in dump["run"].items() if k != "slurm"}}
    return dump


_executor: contextvars.ContextVar[executors.Spec] = contextvars.ContextVar("executor", default=executors.Spec())


@contextlib.contextmanager
def executor(spec: executors.Spec):
    """Run the batches started in the block on `spec`'s executor (the command line's --executor),
    without every batch command passing it through."""
    token = _executor.set(spec)
    try:
        yield
    finally:
        _executor.reset(token)


def run_point(point: Point, skip_finished: bool, force: bool, threads: int | None, mesh_cache_dir: Path | None,
              token: tuple[str, str] | None):
    """One point, wherever it runs; what it sends back to the driver is small and plain:
    ("done", summary, skipped), ("interrupted", summary), ("not_started",) or ("not_shared", host, why)."""
    why = executors.check_shared(token)
    if why is not None:
        return ("not_shared", executors.host(), why)
    if executors.stopping():
        return ("not_started",)
    try:
        check_point_folder(point)  # again where it runs: the folder may have been replaced since
    except FsiError as exc:
        return ("done", {"status": "freefem_failed", "converged": False, "error": str(exc).splitlines()[0],
                         "exit_code": exc.exit_code}, False)
    if skip_finished:
        previous = finished_summary(point)
        if previous is not None:
            return ("done", previous, True)
    try:
        # a point of a sweep owns its folder: rerunning it replaces what was there
        result = pipeline.run(point.case, point.folder, force=force or skip_finished, threads=threads,
                              mesh_cache_dir=mesh_cache_dir)
        return ("done", result.summary, False)
    except FsiError as exc:
        status = "io_failed" if isinstance(exc, IOFailure) else "freefem_failed"
        return ("done", {"status": status, "converged": False, "error": str(exc).splitlines()[0],
                         "exit_code": exc.exit_code}, False)
    except KeyboardInterrupt:
        return ("interrupted", _interrupted_summary(point))


def _interrupted_summary(point: Point) -> dict:
    """What a point the interrupt caught mid-run wrote: its summary.json says so and keeps its iterations."""
    written = read_json_file(point.folder / protocol.SUMMARY)
    if isinstance(written, dict) and written.get("status") == "interrupted":
        return written
    return {"status": "interrupted", "converged": False}


@contextlib.contextmanager
def session(points: list[Point], folder: Path, jobs: int):
    """Where a batch runs, checked before anything is written, then the batch folder, made and
    locked for the whole batch. The executor's checks (a scheduler that does not answer, a job
    Slurm refuses, points at once that the memory cannot hold) refuse the batch with the folder as
    it was; a second batch into the same folder is refused naming the holder of its lock, before
    any point runs. Yields the started backend, for run_points."""
    folder = Path(folder)
    backend = executors.open_backend(_executor.get(), jobs, folder)
    try:
        if points:
            from .case import estimate

            backend.check_memory(max(estimate(p.case)["memory_mb"] for p in points), len(points))
        run_folder.make_folder(folder)
        with runlock.hold(folder / BATCH_LOCK, "--out"):
            backend.start()
            yield backend
    finally:
        backend.close()


# ------------------------------------------------------------------ what a display shows of a batch
# Wall time of a run grows as the fluid unknowns to this power (docs/performance.md, measured with
# the single FreeFem++ process over 17 000 to 68 000 triangles): a point's share of the batch.
WORK_EXPONENT = 1.1


def point_work(case: Case) -> float:
    """What a point costs, in units of one fluid unknown (the ETA's weight of it), before it runs."""
    from .case import estimate

    return float(estimate(case)["fluid_unknowns"]) ** WORK_EXPONENT


def watch(point: Point) -> dict:
    """What a display needs to tell how far a point is: its folder, its estimated work, and the
    stopping test its history is judged by."""
    c = getattr(point.case, "coupling", None)  # a 3D fluid scene has none: one step
    return {"label": point.label, "folder": str(point.folder), "work": point_work(point.case),
            "tolerance": c.tolerance if c else None, "min_iterations": c.min_iterations if c else 1,
            "max_iterations": c.max_iterations if c else 1}


def _mtime(path: Path) -> float | None:
    try:
        return os.stat(path, follow_symlinks=False).st_mtime
    except OSError:
        return None


def point_state(w: dict, since: float) -> dict | None:
    """Where a submitted point stands, read from its folder (so for every executor): None while it
    has not started in this batch (queued, or a finished point a rerun skips: its run.json is older
    than `since`, the batch's start in wall time); else its iterations done and its phase: "meshing",
    "iterating" (iteration `iterations` + 1 runs), or "finishing" (its history meets the stopping
    test, or a stop, or the cap: the results are being written)."""
    folder = Path(w["folder"])
    started = _mtime(folder / protocol.RUN_MARK)
    if started is None or started < since:
        return None
    try:
        lines = files.read_bytes(folder / protocol.HISTORY, files.JSON_LIMIT).decode("utf-8", "replace").splitlines()
    except OSError:
        lines = []
    rows = list(csv.DictReader(lines))
    n = len(rows)
    ended = _mtime(folder / protocol.SUMMARY)
    if ended is not None and ended >= started:
        return {"iterations": n, "phase": "finishing"}
    if n == 0:
        return {"iterations": 0, "phase": "meshing"}
    last = rows[-1]
    try:
        measure = float(last.get("convergence_measure") or "nan")
    except ValueError:
        measure = math.nan
    tol = w.get("tolerance")
    done = ((tol is not None and measure <= tol and n >= w.get("min_iterations", 1))
            or n >= w.get("max_iterations", n + 1) or (last.get("note") or "").startswith(("rejected", "single")))
    return {"iterations": n, "phase": "finishing" if done else "iterating",
            "newton_iterations": last.get("newton_iterations") or None}


def eta_seconds(rate: float | None, remaining: list[float], slots: int) -> float | None:
    """Seconds left: each unfinished point's estimated seconds (`remaining`: the measured rate times
    its work, less what it has run), spread over `slots` parallel slots, but never less than the
    longest of them (one big point left runs alone). None before any point has been measured."""
    if rate is None:
        return None
    if not remaining:
        return 0.0
    return max(sum(remaining) / max(slots, 1), max(remaining))


WINDOW = 4  # points handed out per slot at once: enough to keep workers busy, few to drain on an interrupt


def check_point_folder(point: Point) -> None:
    """A point's folder is missing, empty, or one fsi made for a run: never a link (to another run
    it would clear and rewrite), a file, or a folder without fsi's mark (CaseError under --out)."""
    folder = Path(point.folder)
    if folder.is_symlink():
        raise CaseError("--out", f"{folder} is a symbolic link (to {os.readlink(folder)}); a point writes only "
                                 "in a folder fsi made for it: remove the link")
    run_folder.inspect_folder(folder, "--out")
    if (folder.parent / MESH_CACHE).is_symlink():
        raise CaseError("--out", f"{folder.parent / MESH_CACHE} is a symbolic link; fsi keeps its mesh cache "
                                 "only in a folder of its own: remove it")


def run_points(points: list[Point], *, jobs: int = 1, skip_finished: bool = False, force: bool = False,
               progress: Callable[[dict], None] | None = None, mesh_cache_dir: Path | None = None,
               spec: executors.Spec | None = None, folder: Path | None = None,
               on_outcome: Callable[[list[Outcome]], None] | None = None,
               backend: executors.Backend | None = None) -> list[Outcome]:
    """Run every point (in order of the list in the result), `jobs` at a time, on `backend` (a
    started one, which its caller closes: see session) or else on the executor of `spec` (default:
    the one `executor()` set, else threads); points with the same mesh share one
    mesh step through `mesh_cache_dir`. `folder` (default: the mesh cache's) is the batch's folder,
    which every worker must see. `on_outcome` gets the finished outcomes each time one arrives."""
    progress = progress or (lambda event: None)
    total = len(points)
    if not points:
        return []
    for point in points:  # before any point runs: a refused folder leaves the batch unstarted
        check_point_folder(point)
    folder = Path(folder or (mesh_cache_dir.parent if mesh_cache_dir else points[0].folder.parent))
    owned = backend is None
    _hurry.clear()
    _interrupted.clear()
    if owned:
        backend = executors.open_backend(spec or _executor.get(), jobs, folder)
        try:
            backend.start()
        except BaseException:
            backend.close()
            raise
    token_file = None
    outcomes: dict[int, Outcome] = {}
    inflight: dict = {}
    queue = iter(enumerate(points))
    # each future reports itself here when done: the driver blocks on one queue, not on a
    # concurrent.futures.wait over every future each time, which an interrupt landing mid-call can
    # leave holding their locks (a point's thread then hangs on setting its result)
    arrived: queues.SimpleQueue = queues.SimpleQueue()
    try:
        token = None
        if backend.needs_token:
            token_file, value = executors.write_token(folder)
            token = (str(token_file.resolve()), value)

        def fill() -> None:
            # a bounded window rather than every point at once: the scheduler holds few tasks, and an
            # interrupt has few to drain, however long the sweep
            while len(inflight) < WINDOW * backend.slots:
                nxt = next(queue, None)
                if nxt is None:
                    return
                i, p = nxt
                fut = backend.submit(run_point, p, skip_finished, force, backend.threads, mesh_cache_dir, token)
                inflight[fut] = i
                progress({"event": "point_submitted", **watch(p)})
                fut.add_done_callback(arrived.put)

        try:
            progress({"event": "batch_start", "total": total, "slots": backend.slots})
            fill()
            while inflight:
                try:
                    fut = arrived.get(timeout=0.5)
                except queues.Empty:
                    # an interrupt whose KeyboardInterrupt was lost (signals that land together can
                    # leave this thread blocked here with the shutdown never begun) still stops it
                    if _interrupted.is_set():
                        raise KeyboardInterrupt from None
                    continue
                i = inflight.pop(fut)
                out = _outcome(points[i], fut, folder)
                outcomes[i] = out
                progress({"event": "point", "done": len(outcomes), "total": total, "label": out.point.label,
                          "status": out.status, "converged": out.status == "converged", "skipped": out.skipped,
                          "seconds": out.summary.get("seconds")})
                if on_outcome is not None:  # the driver's index, as results arrive (the caller throttles it)
                    on_outcome([outcomes[j] for j in sorted(outcomes)])
                fill()
        except executors.FolderNotShared:
            _drain(backend, inflight, outcomes, points, folder)
            raise
        except KeyboardInterrupt:
            # the signal reaches only this thread; the points are blocked on their FreeFem++ children,
            # here or on workers: end those, hand out nothing more, and let the running points write
            # their "interrupted" summaries (quick once their child is dead) before indexing them
            _drain(backend, inflight, outcomes, points, folder)
            raise Interrupted([outcomes.get(i) or Outcome(p, {"status": "interrupted", "converged": False})
                               for i, p in enumerate(points)]) from None
    finally:
        if owned:
            backend.close()
        if token_file is not None:
            token_file.unlink(missing_ok=True)
    return [outcomes[i] for i in range(total)]


def _outcome(point: Point, fut, folder: Path) -> Outcome:
    try:
        answer = fut.result()
    except Exception as exc:  # noqa: BLE001 - the task's worker died (Dask gave up retrying it), or it was cancelled
        # its folder may hold half a run, which the index never takes for finished: a rerun retries it
        reason = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
        return Outcome(point, {"status": "freefem_failed", "converged": False, "exit_code": EXIT_FREEFEM,
                               "error": f"the worker running this point was lost ({reason})"})
    kind = answer[0]
    if kind == "not_shared":
        raise executors.FolderNotShared(folder, answer[1], answer[2])
    if kind == "done":
        return Outcome(point, answer[1], skipped=answer[2])
    if kind == "interrupted":
        return Outcome(point, answer[1])
    return Outcome(point, {"status": "interrupted", "converged": False})


_hurry = threading.Event()  # a second interrupt: stop waiting for the running points
_interrupted = threading.Event()  # a first interrupt arrived (set by the CLI's signal handler)


def interrupt() -> None:
    """What a first Ctrl-C or SIGTERM records, beside the KeyboardInterrupt it raises."""
    _interrupted.set()


def hurry() -> None:
    """What a second Ctrl-C or SIGTERM does: kill the FreeFem++ children again and stop waiting
    for running points; the index of what finished is still written."""
    _hurry.set()
    executors.stop_here()


def _drain(backend, inflight: dict, outcomes: dict, points: list[Point], folder: Path) -> None:
    """Stop every running point and gather what the handed-out ones came to."""
    backend.stop_running()
    try:
        end = time.monotonic() + (backend.stop_seconds or 0)
        left = set(inflight)
        done: set = set()
        # in short waits, so that a second interrupt (hurry) ends the wait at once
        while left and not _hurry.is_set() and time.monotonic() < end:
            finished, left = wait_futures(left, timeout=min(0.2, max(0.0, end - time.monotonic())))
            done |= finished
        done |= {fut for fut in left if fut.done()}
        left = {fut for fut in left if fut not in done}
        for fut in done:
            i = inflight[fut]
            try:
                outcomes[i] = _outcome(points[i], fut, folder)
            except executors.FolderNotShared:
                pass
        # a point on a worker that no longer answers: never indexed as finished, a rerun retries it
        backend.abandon(left)
    finally:
        backend.allow()


def exit_code(outcomes: list[Outcome], accept_invalid: bool = False) -> int:
    return worst_exit_code(o.exit_code(accept_invalid) for o in outcomes)
