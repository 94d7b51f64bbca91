"""One run, its steps in order: render and mesh, read the geometry, then the fixed-point loop
(or a single pass for a scene that needs no coupling), writing as it goes what a resume needs.

The loop (run.loop) sees only a map and callbacks; this module gives it the fluid and structure
steps as the map, and records, writes and checkpoints each iterate it accepts.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import numpy as np

from .. import coupling, fields, freefem, norms, output, physics, protocol as p, scene
from ..case import Case
from ..timing import Timer
from . import checkpoint, prelude, records, summary
from .loop import Iterate, Stop, fixed_point
from .state import FluidResult, RunState
from .steps import Steps
from .writers import Writers

Progress = Callable[[dict], None]


class Run:
    def __init__(self, case: Case, folder: Path, ff: freefem.FreeFem, progress: Progress | None, threads: int | None,
                 mesh_cache_dir: Path | None = None, early: prelude.Prelude | None = None):
        self.case, self.folder, self.ff = case, folder, ff
        self.progress = progress or (lambda event: None)
        self.early = early  # the scripts written and the mesh step started before this module loaded
        self.timer = early.timer if early is not None else Timer()
        self.start = self.timer.start
        self.state = RunState()
        self.history: list[dict] = []
        self.warnings: list[str] = list(case.warnings())
        self.stop: Stop | None = None
        self.updater = coupling.make(case.coupling.settings() if case.coupling else "none")
        self.plan = scene.plan(case)
        self.steps = Steps(case, ff, folder, self.timer, threads, mesh_cache_dir,
                           early.resident if early is not None else None)
        self.steps.progress = progress  # None in a batch point: nobody watches its steps live
        self.writers = Writers(case, folder, self.timer)
        self.columns = records.columns(case)
        self._clock: tuple[float, dict] = (0.0, {})  # when the current iteration began: (perf_counter, timer totals)

    @property
    def work(self) -> Path:
        return self.steps.work

    # -------------------------------------------------------------- start
    def _start_files(self) -> None:
        if self.early is None:
            prelude.write_scripts(self.case, self.folder, self.timer, self.ff)

    def _geometry(self) -> None:
        g = self.steps.geometry(self.state)
        self.progress({"event": "meshes", "fluid_triangles": g.fluid_mesh.n_triangles,
                       "structure_triangles": g.structure_mesh.n_triangles if self.case.has_structure else 0})

    def _setup(self) -> np.ndarray | None:
        self._start_files()
        self.progress({"event": "start", "case": self.case.name, "folder": str(self.folder)})
        self.steps.mesh(self.early.mesh_step() if self.early is not None else None)
        self._geometry()
        if not self.case.has_structure:
            return None
        self.state.u = self.steps.initial_displacement(self.state.geometry)
        return self.state.u

    def _restore(self) -> tuple[np.ndarray, int, list[float], list[np.ndarray]]:
        """(u, next iteration, changes, iterates) after the last checkpointed iteration."""
        r = checkpoint.restore(self.steps, self.state.geometry, self.updater, self.case.coupling.method)
        self.history, self.writers.vtk_series, self.warnings = r.history, r.vtk_series, r.warnings
        last = r.history[-1]
        st = self.state
        st.u, st.iterations, st.fluid = r.iterates[-1], r.iteration, r.fluid
        st.change, st.measure = last["displacement_change"], last["convergence_measure"]
        self.progress({"event": "resumed", "iteration": r.iteration})
        return r.iterates[-1], r.iteration + 1, r.changes, r.iterates

    # -------------------------------------------------------------- the loop
    def execute(self, resume: bool = False) -> str:
        cfg = self.case.coupling
        if resume:
            self._start_files()
            self.progress({"event": "start", "case": self.case.name, "folder": str(self.folder)})
            self.steps.resuming = True  # what is read now, an earlier process wrote
            self._geometry()
            u, first, changes, iterates = self._restore()
            self.steps.resuming = False
            if self.state.measure <= cfg.tolerance and first - 1 >= cfg.min_iterations:
                return "converged"
        else:
            u = self._setup()
            first, changes, iterates = 1, [], [u]
            if not self.plan.iterate:
                return self._single_pass(u)
        mass = self.state.geometry.mass
        return fixed_point(self._propose, u, lambda v: norms.dof_norm(v, mass), self.updater, cfg,
                           accept=self._accept, reject=self._reject_iterate, check=self._check,
                           first=first, changes=changes, iterates=iterates, timer=self.timer)

    def _fluid(self, iteration: int) -> tuple[float, FluidResult]:
        seconds, fluid = self.steps.fluid(iteration, self.state.geometry, self.state.fluid)
        # the fluid state belongs with the current iterate u^k: both are valid from here on (after
        # a failed Newton, its last iterate: what the summary, the VTK and the pictures show)
        self.state.fluid = fluid
        try:
            self.steps.after_step("fluid", fluid.scalars, iteration)
        except Stop as stop:
            self._stopped_row(iteration, stop, {"fluid_seconds": round(seconds, 4),
                                                **records.fluid_columns(fluid.scalars, len(self.case.geometry.holes)),
                                                **physics.history(fluid.scalars, {})})
            raise
        self.warnings += self.steps.take_warnings()
        return seconds, fluid

    def _propose(self, iteration: int, u: np.ndarray) -> tuple[np.ndarray, records.StepsRecord]:
        """The map of Algorithm 1: a fluid step on u^k, then a structure step under its load."""
        self._clock = (time.perf_counter(), self.timer.snapshot())
        t_fluid, fluid = self._fluid(iteration)
        t_struct, proposed, sscal = self.steps.structure(iteration, self.state.geometry)
        try:
            self.steps.check_structure(sscal, iteration)
        except Stop as stop:
            self._stopped_row(iteration, stop, {
                "fluid_seconds": round(t_fluid, 4), **records.fluid_columns(fluid.scalars, len(self.case.geometry.holes)),
                "structure_seconds": round(t_struct, 4), "structure_residual": sscal.get(p.RESIDUAL),
                **records.structure_columns(sscal), **physics.history(fluid.scalars, sscal)})
            raise
        self.warnings += self.steps.take_warnings()
        return proposed, records.StepsRecord(t_fluid, fluid, t_struct, sscal)

    def _stopped_row(self, iteration: int, stop: Stop, columns: dict) -> None:
        """The history row of an iteration an inner solver stopped: what its steps reported (the
        Newton iterations and residuals), no iterate; the progress line shows it."""
        row = {c: None for c in records.HISTORY_COLUMNS}
        row.update(iteration=iteration, note=f"stopped: {stop.status}", **columns)
        records.time_row(row, self.timer, *self._clock)
        self.history.append(row)
        output.write_csv(self.folder / "history.csv", self.history, self.columns)
        self.progress({"event": "iteration", **row, "tolerance": self.case.coupling.tolerance if self.case.coupling
                       else None, "measure": self.case.coupling.measure if self.case.coupling else "absolute"})

    def _check(self, it: Iterate) -> None:
        self.steps.check_displacement(self.state.geometry, it.next, it.iteration,
                                      f"the displacement of iteration {it.iteration}")

    def _accept(self, it: Iterate) -> None:
        row = records.iteration_row(it, len(self.case.geometry.holes))
        st = self.state
        st.change, st.measure = it.change, it.measure
        with self.timer.measure("write_fields"):
            fields.write_array(self.work / p.displacement(it.iteration), it.next)
        self.history.append(row)
        st.u, st.iterations = it.next, it.iteration
        if self.case.output.vtk_every_iteration:
            with self.timer.measure("write_vtk"):
                self.writers.iteration_vtk(it.iteration, st.geometry, it.record.fluid.vertices, it.next)
        records.probe_row(row, records.probe_values(self.case, st))
        records.time_row(row, self.timer, *self._clock)
        with self.timer.measure("write_tables"):
            output.write_csv(self.folder / p.HISTORY, self.history, self.columns)
        with self.timer.measure("write_checkpoint"):
            checkpoint.save(self.work, it.iteration, it.changes, self.updater, self.history,
                            self.writers.vtk_series, self.warnings)
        self.progress({"event": "iteration", **row, "tolerance": self.case.coupling.tolerance,
                       "measure": self.case.coupling.measure})

    def _reject_iterate(self, it: Iterate, stop: Stop) -> None:
        row = records.iteration_row(it, len(self.case.geometry.holes))
        # the summary reports how far the rejected iterate went, though u stays the last good one
        self.state.change, self.state.measure = it.change, it.measure
        self._reject(row, it.next, it.iteration, stop)
        self.progress({"event": "iteration", **row, "tolerance": self.case.coupling.tolerance,
                       "measure": self.case.coupling.measure})

    def _reject(self, row: dict, rejected: np.ndarray, iteration: int, stop: Stop) -> None:
        """Record an iterate that failed its checks; keep it only under a name nobody takes for valid."""
        row["note"] = f"rejected: {stop.status}"
        self.history.append(row)
        if np.all(np.isfinite(rejected)):
            fields.write_array(self.work / p.rejected(iteration), rejected)
        output.write_csv(self.folder / p.HISTORY, self.history, self.columns)

    def _single_pass(self, u: np.ndarray | None) -> str:
        """A scene that needs no coupling: at most one fluid solve and one structure solve."""
        t_start, before = time.perf_counter(), self.timer.snapshot()
        self._clock = (t_start, before)
        st, g = self.state, self.state.geometry
        row = {c: None for c in records.row_columns()}
        row.update(iteration=1, note="single pass: " + ", ".join(f"{k} {v}" for k, v in self.plan.as_dict()["steps"].items()))
        if self.plan.fluid_solve:
            t_fluid, fluid = self._fluid(1)
            row.update(fluid_seconds=round(t_fluid, 4),
                       **records.fluid_columns(fluid.scalars, len(self.case.geometry.holes)),
                       **physics.history(fluid.scalars, {}))
        if self.plan.structure_solve:
            t_struct, proposed, sscal = self.steps.structure(1, g)
            self.steps.check_structure(sscal, 1)
            self.warnings += self.steps.take_warnings()
            change = norms.dof_norm(proposed - u, g.mass)
            row.update(displacement_change=change, convergence_measure=0.0, max_displacement=records.max_norm(proposed),
                       structure_residual=sscal.get(p.RESIDUAL), structure_seconds=round(t_struct, 4),
                       **records.structure_columns(sscal), **physics.history(st.scalars, sscal))
            st.change = change
            try:
                self.steps.check_displacement(g, proposed, 1, "the displacement")
            except Stop as stop:
                self._reject(row, proposed, 1, stop)
                raise
            fields.write_array(self.work / p.displacement(1), proposed)
            st.u = proposed
        st.iterations = 1
        records.probe_row(row, records.probe_values(self.case, st))
        self.history.append(row)
        records.time_row(row, self.timer, t_start, before)
        output.write_csv(self.folder / p.HISTORY, self.history, self.columns)
        self.progress({"event": "single", **row})
        return "converged"

    # -------------------------------------------------------------- the end
    def close(self) -> None:
        self.steps.close()

    def write_final(self) -> None:
        note = None
        solver = {"newton_not_converged": "Newton", "picard_not_converged": "Picard"}.get(self.stop.status if self.stop else "")
        if solver is not None:
            note = f"{solver}'s last iterate at iteration {self.stop.iteration}, not a solution ({self.stop.status})"
        self.writers.final(self.state, self.history, fluid_note=note)

    def summary(self, status: str, error: str | None = None) -> dict:
        return summary.build(
            self.case, self.plan, self.state, self.history, status=status, error=error, stop=self.stop,
            warnings=self.warnings, timings=records.timings(self.timer, self.steps.inside),
            seconds=round(time.perf_counter() - self.start, 3), shared_mesh=self.steps.shared_mesh,
            folder=self.folder, ff=self.ff,
        ).to_dict()
