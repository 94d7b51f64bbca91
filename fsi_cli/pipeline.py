"""One run of a case: render, mesh, iterate Algorithm 1, write the results.

The run's parts are the modules of fsi_cli.runner (the folder, the steps, the loop, the records,
the checkpoint, the summary, the writers); this module starts a run or a resume in a locked
folder and turns how it ended into summary.json. The folder's layout is in runner/folder.py.

A run stops at once, with a named status, when a field holds NaN or infinity,
when the change grows for `coupling.divergence_window` iterations, or when the
next displacement would invert structure triangles or leave D. The last good
iterate is then the final state; the rejected one is kept only as
``work/rejected_u_<k>.txt``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from typing import TYPE_CHECKING, Callable

from . import freefem, protocol
from .case import Case
from .errors import CaseError, FsiError, IOFailure
from .files import write_json
from .runner.folder import (
    CHECKPOINT, RESUMABLE, inspect_folder, is_marker, locked, make_folder, prepare_folder, read_json, refuse_links,
    write_marker,
)
from .runner.prelude import Prelude
from .results import SummaryView

# The run's numerical modules (numpy and all that reads fields) are imported only once the mesh
# step is running (see run): they load while FreeFem++ meshes.
if TYPE_CHECKING:
    from .runner.driver import Run

Progress = Callable[[dict], None]


@dataclass
class RunResult(SummaryView):
    folder: Path
    summary: dict
    history: list[dict] = field(default_factory=list)


def run(case: Case, folder: Path | None = None, *, force: bool = False, progress: Progress | None = None,
        ff: freefem.FreeFem | None = None, threads: int | None = None, mesh_cache_dir: Path | None = None) -> RunResult:
    """Run a validated case to convergence, its iteration cap, or a diagnosed stop, and write its results.

    FreeFEM failures are re-raised after a summary with the status
    ``freefem_failed`` has been written beside the results so far. With
    `mesh_cache_dir` (a folder the points of a sweep share), a mesh step another
    point already ran with the same script and inputs is not run again. The
    folder is locked for the whole run: a second process gets a CaseError.
    """
    if getattr(case, "dimension", 2) == 3:
        from . import coupled3d, run3d

        return RunResult(*(coupled3d if case.has_structure else run3d).run(case, folder, force=force, progress=progress,
                                                                          ff=ff, threads=threads))
    folder = Path(folder) if folder is not None else case.output_folder()
    ff = ff or freefem.locate()
    inspect_folder(folder)  # before the lock file is made: a folder that is not fsi's gets nothing written
    make_folder(folder)
    with locked(folder, "output.folder"):
        prepare_folder(folder, force)
        write_marker(folder, case)
        early = Prelude(case, folder, ff, threads) if mesh_cache_dir is None else None
        return _execute(_new_run(case, folder, ff, progress, threads, mesh_cache_dir, early), resume=False)


def resume(folder: Path, *, progress: Progress | None = None, ff: freefem.FreeFem | None = None,
           threads: int | None = None) -> RunResult:
    """Continue an interrupted or failed run from its last complete iteration.

    The case is the one the run started with (run.json); the result is the one an
    uninterrupted run gives: same iterations, same numbers. Every file read back is
    checked like input: a damaged one is a CaseError under --resume naming it.
    """
    folder = Path(folder)
    meta_file = folder / protocol.RUN_MARK
    if not meta_file.is_file():
        raise CaseError("--resume", f"{folder} is not an fsi run folder (no run.json)")
    if not is_marker(read_json(meta_file, "--resume")):
        raise CaseError("--resume", f"{folder} is not an fsi run folder ({meta_file} was not written by fsi)")
    with locked(folder, "--resume"):
        # read again under the lock: the run that held it may have just replaced them
        meta = read_json(meta_file, "--resume")
        if not is_marker(meta) or not isinstance(meta.get("case"), dict):
            raise CaseError("--resume", f"{meta_file} has no case written by fsi")
        refuse_links(folder, "--resume")
        summary_file = folder / protocol.SUMMARY
        if summary_file.exists():
            summary = read_json(summary_file, "--resume")
            status = summary.get("status") if isinstance(summary, dict) else None
            if not isinstance(status, str):
                raise CaseError("--resume", f"{summary_file} is not a run summary (no status)")
            if status not in RESUMABLE:
                raise CaseError("--resume", f"the run in {folder} ended with status {status!r}: nothing to resume")
        from .case import validate

        try:
            case = validate(meta["case"], source=str(meta_file))
        except CaseError as exc:
            raise CaseError("--resume", str(exc)) from None
        ff = ff or freefem.locate()
        if getattr(case, "dimension", 2) == 3:
            from . import coupled3d, run3d

            return RunResult(*(coupled3d if case.has_structure else run3d).resume(folder, case, progress=progress, ff=ff,
                                                                                 threads=threads))
        checkpoint = folder / "work" / CHECKPOINT
        if not (checkpoint.exists() or checkpoint.is_symlink()):  # anything else there is read, and refused
            prepare_folder(folder, force=True, key="--resume")  # stopped before the first iteration ended: start again
            write_marker(folder, case)
            return _execute(_new_run(case, folder, ff, progress, threads, early=Prelude(case, folder, ff, threads)),
                            resume=False)
        return _execute(_new_run(case, folder, ff, progress, threads), resume=True)


def _new_run(case: Case, folder: Path, ff: freefem.FreeFem, progress: Progress | None, threads: int | None,
             mesh_cache_dir: Path | None = None, early: Prelude | None = None) -> Run:
    try:
        from .runner.driver import Run  # numpy and the run's modules: they load while the mesh step runs

        return Run(case, folder, ff, progress, threads, mesh_cache_dir, early)
    except BaseException:
        if early is not None:
            early.cancel()
        raise


def _warm_up(case: Case) -> None:
    """What only the end of a run needs: meshio for VTK, the picture workers (or matplotlib here)."""
    import meshio  # noqa: F401

    if case.output.pictures:
        from . import picture_pool

        picture_pool.start()
        if not picture_pool.drawn_by_helper():  # drawn here: matplotlib loads while the steps run
            from . import pictures

            pictures.preload()


def _execute(r: Run, resume: bool) -> RunResult:
    from . import output

    with output.in_background(lambda: _warm_up(r.case)):
        return _execute_and_report(r, resume)


def _execute_and_report(r: Run, resume: bool) -> RunResult:
    from .runner.loop import Stop

    folder = r.folder
    try:
        try:
            status = r.execute(resume=resume)
        except Stop as stop:
            r.stop = stop
            status = stop.status
            r.progress({"event": "stopped", "status": stop.status, "iteration": stop.iteration, "diagnosis": stop.diagnosis})
        finally:
            r.close()  # the resident FreeFem++ process ends with the loop: the outputs do not need it
        r.write_final()
    except CaseError as exc:
        if exc.key != "--resume":  # a --resume folder refused while read back keeps what it holds, summary too
            _best_effort_summary(r, "freefem_failed", error=str(exc).splitlines()[0])
        raise
    except FsiError as exc:
        status = "io_failed" if isinstance(exc, IOFailure) else "freefem_failed"
        _best_effort_summary(r, status, error=str(exc).splitlines()[0])
        raise
    except KeyboardInterrupt:
        _best_effort_summary(r, "interrupted")
        raise
    summary = r.summary(status)
    write_json(folder / protocol.SUMMARY, summary)
    return RunResult(folder, summary, r.history)


def _best_effort_summary(r: Run, status: str, error: str | None = None) -> None:
    # the failure being reported is the one that matters: a full disk refuses the summary too
    try:
        write_json(r.folder / protocol.SUMMARY, r.summary(status, error=error))
    except IOFailure:
        pass
