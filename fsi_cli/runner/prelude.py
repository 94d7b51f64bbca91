"""The start of a run, before its numerical modules are imported: the folders, the rendered
scripts, and the mesh step started. pipeline.run calls these first, so that numpy and the rest
of the run load while FreeFem++ meshes (the imports before FreeFem++ starts: 0.31 s -> 0.24 s).
Nothing here imports numpy."""

from __future__ import annotations

from pathlib import Path

from .. import freefem, protocol, templates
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
               threads: int | None = None) -> freefem.Started:
    script, log, args, where = step_files(folder, name, iteration)
    prepare_step(folder, name, iteration, log)
    try:
        return freefem.start_script(ff, script, folder / "work", log, args=args, timeout=case.run.step_timeout,
                                    step=where, threads=threads)
    except OSError as exc:  # FreeFEM's failures are FreeFemErrors; what is left is the log it writes
        raise IOFailure.from_os(exc, exc.filename or log) from None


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
        self._started: freefem.Started | None = None
        self._error: FsiError | None = None
        try:
            write_scripts(case, folder, self.timer, ff)
            self._started = start_step(case, ff, folder, "mesh", threads=threads)
        except FsiError as exc:
            self._error = exc

    def mesh_step(self) -> freefem.Started:
        if self._error is not None:
            raise self._error
        return self._started

    def cancel(self) -> None:
        """End the mesh step: the run will not wait for it."""
        if self._started is not None:
            self._started.kill()
