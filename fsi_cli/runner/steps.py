"""The FreeFEM steps of a run and what Python reads of them.

Every output a step wrote is read as untrusted input: a NaN in it stops the iteration
(diverged_nan), a missing or broken file is a failure of that step (FreeFemError naming its
log), and, while a --resume reads back what an earlier process wrote, a CaseError under
--resume (the folder is damaged).
"""

from __future__ import annotations

import contextlib

from pathlib import Path

import numpy as np

from .. import fields, files, freefem, geometry_checks, mesh_cache, physics, protocol as p, resident
from ..case import Case
from ..errors import CaseError, FreeFemError, IOFailure, NonFiniteFieldError
from ..timing import Timer
from . import newton
from .loop import Stop
from .prelude import prepare_step, resident_process, start_step, step_files
from .state import FluidResult, Geometry, RunState

# fluid-step scalars that describe the step itself, not its solution: never carried over to a reusing step
STEP_OWN = (p.REUSED, p.UNKNOWNS, p.SECONDS, p.EPSILON, p.STRUCTURE_AREA, p.DEFORMED_AREA, p.RESIDUAL, "newton_", "picard_")


class Steps:
    def __init__(self, case: Case, ff: freefem.FreeFem, folder: Path, timer: Timer, threads: int | None = None,
                 mesh_cache_dir: Path | None = None, process: resident.Resident | None = None):
        self.case, self.ff, self.timer, self.threads = case, ff, timer, threads
        self.scripts, self.logs, self.work = folder / "scripts", folder / "logs", folder / "work"
        self.mesh_cache_dir, self.shared_mesh = mesh_cache_dir, False
        self.inside: dict[str, float] = {}  # seconds measured inside FreeFEM, by step and phase
        self.last_step: tuple[str, Path] = ("setup", self.logs / "mesh.log")  # what a broken output is blamed on
        self.resuming = False
        self.progress = None  # a run's progress callback: Newton steps while a step runs (newton.LogWatch)
        self.found: list[str] = []  # the effects' warnings after the steps, not yet taken
        # run.resident: every step in one FreeFem++ process, started at the first (`process`, when
        # runner/prelude.py started it with the mesh step)
        self.resident = process if process is not None else (
            resident_process(case, ff, folder, threads) if case.run.resident else None)

    # -------------------------------------------------------------- running
    def run(self, name: str, iteration: int | None = None) -> float:
        """Run one FreeFEM step (its own log): in the resident process, or its own script; its seconds."""
        _, log, _, where = step_files(self.scripts.parent, name, iteration)
        self.last_step = (where, log)
        if self.resident is not None and name in resident.STEPS:
            prepare_step(self.scripts.parent, name, iteration, log)
            with self._watch(name, log, iteration):
                try:
                    seconds = self.resident.step(name, 0 if iteration is None else iteration - 1, log, where)
                except OSError as exc:
                    raise IOFailure.from_os(exc, exc.filename or log) from None
            self.timer.add(f"freefem_{name}", seconds)
            return seconds
        started = start_step(self.case, self.ff, self.scripts.parent, name, iteration, self.threads)
        with self._watch(name, log, iteration):
            return self.finish(name, started)

    def _watch(self, name: str, log: Path, iteration: int | None):
        """While a step that iterates Newton's method runs, its log's Newton lines as progress."""
        if self.progress is None or not self._newton(name):
            return contextlib.nullcontext()
        return newton.LogWatch(log, name, iteration or 0, self.progress)

    def _newton(self, name: str) -> bool:
        """Whether the step `name` iterates Newton's method (and logs a line per step)."""
        if name == "fluid":
            return bool(self.case.effects.convection)
        return name == "structure" and self.case.has_structure and self.case.structure.law == "saint_venant_kirchhoff"

    def close(self) -> None:
        """End the resident process, if the run has one."""
        if self.resident is not None:
            self.resident.close()

    def finish(self, name: str, started: freefem.Started | resident.Pending) -> float:
        """Wait for a step start_step started; its seconds."""
        self.last_step = (started.label, started.log_file)
        try:
            seconds = started.wait()
        except OSError as exc:  # FreeFEM's failures are FreeFemErrors; what is left is the log it writes
            raise IOFailure.from_os(exc, exc.filename or started.log_file) from None
        self.timer.add(f"freefem_{name}", seconds)
        return seconds

    def mesh(self, started: freefem.Started | resident.Pending | None = None) -> None:
        """The mesh step (`started` already, see runner/prelude.py), or, in a sweep, the outputs of
        the same mesh step run by another point."""
        log = self.logs / "mesh.log"
        if started is not None:
            self.finish("mesh", started)
            return
        if self.mesh_cache_dir is None:
            self.run("mesh")
            return
        mesh_key = mesh_cache.key(self.scripts / "mesh.edp", self.work)
        with self.timer.measure("read_fields"):
            if mesh_cache.restore(self.mesh_cache_dir, mesh_key, self.work, log):
                self.last_step = ("mesh", log)
                self.shared_mesh = True
                return
        self.run("mesh")
        with self.timer.measure("write_fields"):
            mesh_cache.store(self.mesh_cache_dir, mesh_key, self.work, log)

    def _inside(self, step: str, scalars: dict) -> None:
        for phase in p.PHASES:
            key = f"{step}_{phase}"
            self.inside[key] = self.inside.get(key, 0.0) + scalars.get(p.SECONDS + phase, 0.0)

    # -------------------------------------------------------------- reading
    def read(self, reader, name: str, iteration: int, what: str, **kw):
        """reader(work/name, **kw), its failures mapped to what they mean for the run."""
        path = self.work / name
        try:
            with self.timer.measure("read_fields"):
                return reader(path, **kw)
        except fields.FieldFileError as exc:
            if self.resuming:
                raise CaseError("--resume", f"{exc} (the run folder is damaged)") from None
            if isinstance(exc, NonFiniteFieldError):
                raise Stop("diverged_nan", iteration, f"{what} produced NaN or infinite values: {exc}") from None
            where, log = self.last_step
            # a short output on a full disk is the disk's failure, not FreeFEM's: FreeFem++ does not check its writes
            if freefem.disk_full(path.parent):
                raise freefem.full_disk_error(path, f"{where}: FreeFem++'s output there is short") from None
            # FreeFem++ exited 0 but its output is missing or broken: a FreeFEM failure of that step
            raise FreeFemError(f"{where}: {exc}", log, freefem.tail(log)) from None

    def geometry(self, state: RunState) -> Geometry:
        """The mesh step's outputs, into state.geometry as they are read."""
        what = "the mesh step"
        fmesh = self.read(fields.read_mesh, p.FLUID_MESH, 0, what)
        g = state.geometry = Geometry(fmesh)
        nv = fmesh.n_vertices
        dofs = self.read(fields.read_binary_arrays, p.FLUID_VERTEX_DOFS, 0, what,
                         sizes={name: nv for name in p.FLUID_VERTEX_ARRAYS},
                         indices=(p.VELOCITY_X, p.VELOCITY_Y, p.PRESSURE))
        g.hydrostatic_vertices = dofs.pop(p.PRESSURE_HYDROSTATIC)
        g.fluid_dofs = dofs
        if not self.case.has_structure:
            return g
        smesh = self.read(fields.read_mesh, p.STRUCTURE_MESH, 0, what)
        exact = self.read(fields.read_binary_array, p.STRUCTURE_VERTICES, 0, what, expected=2 * smesh.n_vertices)
        smesh = fields.TriMesh(fields.split_vector(exact), smesh.triangles, smesh.triangle_labels,
                               smesh.edges, smesh.edge_labels)
        mass = self.read(fields.read_binary_matrix, p.MASS, 0, what)
        nodes = fields.split_vector(self.read(fields.read_binary_array, p.DOFS, 0, what, expected=mass.shape[0]))
        vertex_dofs = geometry_checks.vertex_dofs(smesh, nodes)
        # all at once: a structure is either complete or absent
        g.structure_mesh, g.mass, g.nodes, g.vertex_dofs = smesh, mass, nodes, vertex_dofs
        return g

    def initial_displacement(self, g: Geometry) -> np.ndarray:
        what = "the initial displacement"
        u = self.read(fields.read_array, p.displacement(0), 0, what, expected=g.n_u)
        self.check_displacement(g, u, 0, what)
        return u

    def fluid(self, iteration: int, g: Geometry, previous: FluidResult | None) -> tuple[float, FluidResult]:
        """Run and read the fluid step on u^(iteration-1): its seconds and result."""
        k = iteration - 1
        seconds = self.run("fluid", iteration)
        fscal = self.read(fields.read_scalars, p.fluid_scalars(k), iteration, "the fluid step")
        if fscal.get(p.REUSED) and previous is not None:
            # chi did not change, so neither did the solution nor what depends on it alone: FreeFEM
            # wrote neither again. The step's files are completed here, so that they stand alone.
            carried = {name: value for name, value in previous.scalars.items() if not name.startswith(STEP_OWN)}
            fscal = {**carried, **fscal}
            with self.timer.measure("write_fields"):
                files.link_or_copy(self.work / p.flow(k - 1), self.work / p.flow(k))
                fields.write_scalars(self.work / p.fluid_scalars(k), fscal)
            flow = previous.flow
        else:
            flow = self.read(fields.read_binary_array, p.flow(k), iteration, "the fluid step",
                             expected=int(fscal[p.UNKNOWNS]) if p.UNKNOWNS in fscal else None)
        vertices = self.vertex_fields(g, flow, k, iteration)
        self._inside("fluid", fscal)
        # the effects' checks of it are made by the caller (after_step), once it holds the result:
        # a Newton that failed still leaves its last iterate for the summary, the VTK and the pictures
        return seconds, FluidResult(flow, vertices, fscal)

    def structure(self, iteration: int, g: Geometry) -> tuple[float, np.ndarray, dict]:
        """Run and read the structure step: its seconds, the proposed displacement, its scalars."""
        seconds = self.run("structure", iteration)
        proposed = self.read(fields.read_array, p.proposal(iteration), iteration, "the structure step",
                             expected=g.n_u)
        sscal = self.read(fields.read_scalars, p.structure_scalars(iteration), iteration, "the structure step")
        self._inside("structure", sscal)
        return seconds, proposed, sscal

    def check_structure(self, sscal: dict, iteration: int) -> None:
        """The effects' checks of the structure step, and a St. Venant-Kirchhoff structure's Newton,
        which must have converged inside it."""
        self.after_step("structure", sscal, iteration)
        st = self.case.structure
        if st.law == "saint_venant_kirchhoff" and sscal.get(p.SVK_CHANGE, 0.0) > st.newton_tolerance:
            raise Stop("structure_newton_not_converged", iteration, newton.structure_diagnosis(self.case, sscal))

    def vertex_fields(self, g: Geometry, flow: np.ndarray, k: int, iteration: int = 0) -> dict:
        """The fluid's vertex fields and the indicator of fluid step k, from its solution vector."""
        dofs, fmesh = g.fluid_dofs, g.fluid_mesh
        if self.case.has_structure:
            chi = self.read(fields.read_binary_array, p.indicator(k), iteration, "the fluid step",
                            expected=fmesh.n_triangles)
        else:
            chi = np.zeros(fmesh.n_triangles)
        if max(int(d.max(initial=0)) for d in dofs.values()) >= len(flow):
            where, log = self.last_step
            raise FreeFemError(f"{where}: {p.flow(k)} has {len(flow)} values, fewer than {p.FLUID_VERTEX_DOFS} "
                               "refers to", log, freefem.tail(log))
        pressure = flow[dofs[p.PRESSURE]]
        return {"velocity_x": flow[dofs[p.VELOCITY_X]], "velocity_y": flow[dofs[p.VELOCITY_Y]],
                "pressure": pressure + g.hydrostatic_vertices, "pressure_dynamic": pressure, "chi": chi}

    # -------------------------------------------------------------- checks
    def after_step(self, step: str, scalars: dict, iteration: int) -> None:
        """The effects' checks of a step that solved: a stop ends the run there, a warning is kept
        (taken by the driver with take_warnings)."""
        if scalars.get(p.REUSED):
            return
        for finding in physics.after_step(self.case, step, scalars, iteration):
            if finding.stop:
                raise Stop(finding.stop, iteration, finding.message)
            self.found.append(finding.message)

    def take_warnings(self) -> list[str]:
        found, self.found = self.found, []
        return found

    def check_displacement(self, g: Geometry, u: np.ndarray, iteration: int, what: str) -> None:
        """The deformed structure must stay a mesh (no inverted triangle) inside D."""
        flipped = geometry_checks.inverted_triangles(g.structure_mesh, g.vertex_displacement(u))
        if flipped:
            raise Stop("inverted_elements", iteration,
                       f"{what} inverts {flipped} of {g.structure_mesh.n_triangles} structure triangles")
        moved = g.nodes + fields.split_vector(u)
        outside = geometry_checks.outside_box(moved, self.case.geometry.fluid.bounds)
        if outside:
            raise Stop("left_domain", iteration, f"{what} moves {outside} structure nodes outside the fluid box D")
