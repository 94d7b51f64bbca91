"""The start of a run, before its numerical modules are imported: the folders, the rendered
scripts, and the mesh step started (in its own FreeFem++ process, or as the resident process's
first step). pipeline.run calls these first, so that numpy and the rest of the run load while
FreeFem++ meshes (the imports before FreeFem++ starts: 0.31 s -> 0.24 s).
Nothing here imports numpy."""

from __future__ import annotations

from pathlib import Path

from .. import freefem, protocol, resident, templates
from ..case import Case
from ..errors import FsiError, IOFailure
from ..timing import Timer
from .folder import RESULT_FOLDERS, make_folder, refuse_strangers


def write_scripts(case: Case, folder: Path, timer: Timer, ff: freefem.FreeFem) -> None:
    """The run folder's subfolders, the rendered scripts and the case's input meshes."""
    for name in RESULT_FOLDERS:
        make_folder(folder / name)
    with timer.measure("render"):
        templates.write(templates.render(case, ff.plugin_dir or ""), folder / "scripts")
        templates.write_input_meshes(case, folder / "work")


def step_files(folder: Path, name: str, iteration: int | None) -> tuple[Path, Path, list[str], str]:
    """(script, log, arguments, what an error calls it) of one step: iteration k runs with -k k-1."""
    suffix = "" if iteration is None else f"_{iteration:04d}"
    args = [] if iteration is None else ["-k", str(iteration - 1)]
    where = name if iteration is None else f"{name} step, iteration {iteration}"
    return folder / "scripts" / f"{name}.edp", folder / "logs" / f"{name}{suffix}.log", args, where


def start_step(case: Case, ff: freefem.FreeFem, folder: Path, name: str, iteration: int | None = None,
               threads: int | None = None,
               process: resident.Resident | None = None) -> freefem.Started | resident.Pending:
    """Start one step, in its own FreeFem++ process or handed to the resident `process`; waited
    for with .wait()."""
    script, log, args, where = step_files(folder, name, iteration)
    prepare_step(folder, name, iteration, log)
    try:
        if process is not None:
            return process.begin(name, 0 if iteration is None else iteration - 1, log, where)
        return freefem.start_script(ff, script, folder / "work", log, args=args, timeout=case.run.step_timeout,
                                    step=where, threads=threads)
    except OSError as exc:  # FreeFEM's failures are FreeFemErrors; what is left is the log it writes
        raise IOFailure.from_os(exc, exc.filename or log) from None


def resident_process(case: Case, ff: freefem.FreeFem, folder: Path, threads: int | None = None) -> resident.Resident:
    """The resident FreeFem++ process of a run (run.resident), not started yet."""
    return resident.Resident(ff, folder / "scripts" / "resident.edp", folder / "work", case.run.step_timeout, threads)


def prepare_step(folder: Path, name: str, iteration: int | None, log: Path) -> None:
    """What every step needs before FreeFEM runs it, in its own process or the resident one."""
    work = folder / "work"
    # checked before every step, not once: FreeFem++ looks in its working directory first
    refuse_strangers(work, "output.folder")
    try:
        for output in protocol.step_outputs(name, None if iteration is None else iteration - 1):
            # FreeFEM opens its outputs in place: a new file each time, never one linked elsewhere
            (work / output).unlink(missing_ok=True)
    except OSError as exc:
        raise IOFailure.from_os(exc, exc.filename or log) from None


class Prelude:
    """What pipeline.run does before the run's modules load: the run's timer, its scripts written
    and its mesh step started. A failure here is kept and raised where the mesh step is waited
    for, so that the run records it in its summary as it records a failed mesh step."""

    def __init__(self, case: Case, folder: Path, ff: freefem.FreeFem, threads: int | None = None):
        self.timer = Timer()
        self._started: freefem.Started | resident.Pending | None = None
        self._error: FsiError | None = None
        # run.resident: the mesh step is the resident process's first, so no process of its own
        self.resident = resident_process(case, ff, folder, threads) if case.run.resident else None
        try:
            write_scripts(case, folder, self.timer, ff)
            self._started = start_step(case, ff, folder, "mesh", threads=threads, process=self.resident)
        except FsiError as exc:
            self._error = exc

    def mesh_step(self) -> freefem.Started | resident.Pending:
        if self._error is not None:
            raise self._error
        return self._started

    def cancel(self) -> None:
        """End the mesh step: the run will not wait for it."""
        if self._started is not None:
            self._started.kill()
        if self.resident is not None:
            self.resident.kill()
