"""Algorithm 1 in 3D: an elastic box structure in the flow of a box D, per-step FreeFem++
processes. gmsh meshes the fluid (finer in the structure's box) and the structure in one child
process; the set-up script writes the structure's mass matrix and u^0 = 0; then each iteration
runs the fluid step on u^k (the flow penalized on the deformed structure, and the load (37)) and
the structure step (linear elasticity), and runner/loop.fixed_point turns the proposal into
u^(k+1) with the coupling method of fsi_cli.coupling, the change measured in L2(Omega_S).

After each accepted iteration the checkpoint (runner/checkpoint.save) and u^(k+1) are written;
--resume continues from them with the same numbers as an uninterrupted run. A structure in a
fluid at rest (no face gives a velocity) is solved once, without a fluid step.
"""

from __future__ import annotations

import csv
import io
import os
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from . import coupling, fields, freefem, geometry_checks, norms, protocol, run3d, templates3d, validity
from .case.schema3d import Case3D
from .errors import CaseError, FsiError, IOFailure, NonFiniteFieldError
from .newton_figures import fluid_steps, listing, still_falling
from .files import atomic_write_text, write_json
from .results import INVALID, SCHEMA_VERSION
from .runner import checkpoint, newton
from .runner.folder import CHECKPOINT, RESULT_FOLDERS, prepare_folder, refuse_strangers, write_marker
from .runner.loop import DIVERGED, Iterate, Stop, fixed_point
from .verdicts import PASS
from .version import __version__

FILES = {"fluid_vtk": "vtk/fluid_final.vtu", "structure_vtk": "vtk/structure_final.vtu", "history": protocol.HISTORY,
         "fluid_series": "vtk/fluid.pvd", "structure_series": "vtk/structure.pvd",
         "mesh_log": "logs/mesh3d.log", "setup_log": "logs/structure3d_setup.log"}
PICTURES = (run3d.PICTURE, "deformed_structure")
COLUMNS = ["iteration", "displacement_change", "convergence_measure", "relaxation", "max_displacement",
           "force_x", "force_y", "force_z", "load_x", "load_y", "load_z", "chi_volume", "v_structure_l2",
           "fluid_residual", "structure_residual", "fluid_reused", "fluid_seconds", "structure_seconds", "note"]


def columns(case: Case3D) -> list[str]:
    """history.csv's columns: the fixed ones, the probes' before the note (as in 2D)."""
    from .case.schema3d import probe_columns3

    probes = [c for name, probe in case.probes.items() for c in probe_columns3(name, probe.field)]
    return COLUMNS[:-1] + probes + ["note"]


class Structure:
    """The structure's mesh and spaces as the set-up wrote them: the mass matrix of the
    displacement space, each vertex's unknowns (for the VTK), the number of unknowns."""

    def __init__(self, work: Path):
        self.mass = fields.read_binary_matrix(work / protocol.MASS)
        self.n_u = self.mass.shape[0]
        self.mesh = fields.read_mesh3(work / protocol.STRUCTURE3D_SAVED)
        vertices = fields.read_binary_array(work / protocol.STRUCTURE_VERTICES, expected=3 * self.mesh.n_vertices)
        nodes = fields.read_binary_array(work / protocol.DOFS, expected=self.n_u)
        self.vertices, self.nodes = vertices.reshape(-1, 3), nodes.reshape(-1, 3)
        # FreeFEM numbers a vector space of equal components node by node, x, y, z together, so
        # u.reshape(-1, 3) is per node
        try:
            self.vertex_dofs = geometry_checks.vertex_dofs(SimpleNamespace(points=self.vertices), self.nodes)
        except ValueError as exc:
            raise FsiError(f"{work / protocol.DOFS}: {exc}") from None

    def norm(self, u: np.ndarray) -> float:
        return norms.dof_norm(u, self.mass)

    def at_vertices(self, u: np.ndarray) -> np.ndarray:
        return u.reshape(-1, 3)[self.vertex_dofs]

    def value_at(self, u: np.ndarray, point) -> np.ndarray:
        """u at a point of the reference structure, as its element has it: P1's barycentric
        combination of the vertices, or P2's of the vertices and edge midpoints (exact for the
        element on straight tetrahedra). The tetrahedron is the one the point is deepest in."""
        p = np.asarray(point, dtype=float)
        verts, tets = self.vertices, self.mesh.tetrahedra
        a = verts[tets[:, 0]]
        edges = np.stack([verts[tets[:, j]] - a for j in (1, 2, 3)], axis=2)
        rest = np.linalg.solve(edges, (p - a)[..., None])[..., 0]
        lam = np.column_stack([1 - rest.sum(axis=1), rest])
        k = int(np.argmax(lam.min(axis=1)))
        scale = max(float(np.ptp(verts, axis=0).max()), 1e-300)
        if lam[k].min() < -1e-6:
            raise FsiError(f"({', '.join(f'{c:g}' for c in p)}) is in no tetrahedron of the structure")
        lam, ids, values = np.clip(lam[k], 0.0, None), tets[k], u.reshape(-1, 3)
        if len(self.nodes) == len(verts):  # P1: one node per vertex
            return lam @ values[self.vertex_dofs[ids]]
        out = (lam * (2 * lam - 1)) @ values[self.vertex_dofs[ids]]
        for i, j in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)):
            middle = (verts[ids[i]] + verts[ids[j]]) / 2
            gaps = np.linalg.norm(self.nodes - middle, axis=1)
            node = int(np.argmin(gaps))
            if gaps[node] > 1e-9 * scale:
                raise FsiError("the structure's P2 space has no node at the middle of an edge")
            out += 4 * lam[i] * lam[j] * values[node]
        return out


def run(case: Case3D, folder: Path | None = None, *, force: bool = False, progress=None,
        ff: freefem.FreeFem | None = None, threads: int | None = None) -> tuple[Path, dict]:
    """A coupled 3D run from the start in its folder (the 2D run's layout and lock): (folder, summary)."""
    ff = ff or freefem.locate()
    return run3d.in_new_folder(case, folder, force,
                               lambda f: execute(case, f, ff, progress or (lambda event: None), threads, resume=False))


def resume(folder: Path, case: Case3D, *, progress=None, ff: freefem.FreeFem | None = None,
           threads: int | None = None) -> tuple[Path, dict]:
    """Go on after the last checkpointed iteration (the caller holds the folder's lock), or start
    again when the run stopped before its first iteration was accepted."""
    ff = ff or freefem.locate()
    progress = progress or (lambda event: None)
    if (folder / "work" / CHECKPOINT).exists():
        return folder, execute(case, folder, ff, progress, threads, resume=True)
    prepare_folder(folder, force=True, key="--resume")
    write_marker(folder, case)
    return folder, execute(case, folder, ff, progress, threads, resume=False)


def execute(case: Case3D, folder: Path, ff: freefem.FreeFem, progress, threads: int | None, resume: bool) -> dict:
    """The coupled 3D run in a prepared, locked folder; its summary. Failures are raised after a
    summary with their status is written (as the fluid-only run3d does)."""
    start = time.perf_counter()
    timings = {"mesh": 0.0, "setup": 0.0, "fluid": 0.0, "structure": 0.0, "write_vtk": 0.0, "pictures": 0.0}
    state: dict = {"status": "running", "history": [], "iterations": 0, "vtk_series": {"fluid": [], "structure": []}}
    work = folder / "work"
    progress({"event": "start", "case": case.name, "folder": str(folder)})
    try:
        for name in RESULT_FOLDERS:
            (folder / name).mkdir(exist_ok=True)
        scripts = templates3d.render(case, ff.plugin_dir or "")
        for name, text in scripts.items():
            atomic_write_text(folder / "scripts" / f"{name}.edp", text)
        if not resume:
            write_json(work / protocol.MESH3D_SPEC, templates3d.mesh_spec(case, threads=1))
            t = time.perf_counter()
            state["mesh"] = run3d.mesh(case, folder)
            timings["mesh"] = time.perf_counter() - t
            t = time.perf_counter()
            _step(ff, folder, case, protocol.STRUCTURE3D_SETUP_SCRIPT, "structure3d_setup", None)
            timings["setup"] = time.perf_counter() - t
        else:
            state["mesh"] = _mesh_counts(case, work)
        progress({"event": "meshes", "fluid_tetrahedra": state["mesh"]["tetrahedra"]})
        structure = Structure(work)
        state["structure_mesh"] = {"tetrahedra": structure.mesh.n_tetrahedra, "vertices": structure.mesh.n_vertices,
                                   "unknowns": structure.n_u, "element": case.structure.element}
        _iterate(case, folder, ff, structure, state, timings, progress, resume, start)
        if state.get("u") is not None:  # a resumed run that had nothing left to do, too
            state["probes"] = run3d.probe_values(case, state.get("fluid") or {},
                                                 lambda point: structure.value_at(state["u"], point))
        _write_outputs(case, folder, structure, state, timings)
        _judge(case, folder, structure, state)
    except (FsiError, KeyboardInterrupt) as exc:
        run3d.record_failure(state, exc, lambda: _write_summary(case, folder, state, timings, start))
        raise
    return _write_summary(case, folder, state, timings, start)


def _mesh_counts(case: Case3D, work: Path) -> dict:
    """The fluid mesh of the run being resumed, read back and checked as after gmsh."""
    from .case.geometry3d import FACE_LABELS, hole_label
    from .meshfiles import MeshFileError, read_tetra_msh

    labels = sorted(FACE_LABELS.values()) + [hole_label(i) for i in range(len(case.geometry.holes))]
    try:
        got = read_tetra_msh(work / protocol.MESH3D, labels)
    except MeshFileError as exc:
        raise CaseError("--resume", f"the run's fluid mesh: {exc}") from None
    return {"tetrahedra": got.tetrahedra, "vertices": got.vertices}


def _step(ff, folder: Path, case: Case3D, script: str, log: str, k: int | None, progress=None) -> float:
    """One FreeFem++ step; a fluid or structure step given `progress` reports its Newton lines
    while it runs."""
    work = folder / "work"
    refuse_strangers(work, "output.folder")
    log_file = folder / "logs" / f"{log}.log"
    step = "fluid" if script == protocol.FLUID3D_SCRIPT else "structure"
    with run3d.newton_lines(case, log_file, (k or 0) + 1, progress, step):
        return freefem.run_script(ff, folder / "scripts" / script, work, log_file,
                                  args=[] if k is None else ["-k", str(k)], timeout=case.run.step_timeout,
                                  step=log.replace("3d", " 3D").replace("_", " "), threads=None)


def _iterate(case, folder, ff, structure: Structure, state, timings, progress, resume: bool, start: float) -> None:
    work = folder / "work"
    flow = templates3d.fluid_flow(case)
    settings = case.coupling
    updater = coupling.make(settings.settings()) if flow else coupling.make("none")

    def propose(iteration: int, u: np.ndarray):
        k = iteration - 1
        fscal, fluid_seconds = {}, 0.0
        if flow:
            for name in (protocol.load(k), protocol.fluid_scalars(k)):
                (work / name).unlink(missing_ok=True)
            fluid_seconds = _step(ff, folder, case, protocol.FLUID3D_SCRIPT, f"fluid3d_{k}", k, progress)
            timings["fluid"] += fluid_seconds
            fscal = fields.read_scalars(work / protocol.fluid_scalars(k))
            # not "> tolerance": a NaN change is not a converged Newton either
            if case.effects.convection and not fscal.get(protocol.NEWTON_CHANGE, 0.0) <= case.fluid.newton_tolerance:
                raise Stop("newton_not_converged", iteration, _fluid_newton_diagnosis(case, fscal))
            pen = case.penalization
            if (case.effects.penalty_law == "power"
                    and not fscal.get(protocol.PICARD_CHANGE, 0.0) <= pen.picard_tolerance):
                raise Stop("picard_not_converged", iteration,
                           f"the Picard iterations of the power-law penalization stopped after "
                           f"{int(fscal.get(protocol.PICARD_ITERATIONS, 0))} with a relative change "
                           f"{fscal.get(protocol.PICARD_CHANGE, float('nan')):.2e} above penalization.picard_tolerance "
                           f"{pen.picard_tolerance:.0e}: a larger penalization.picard_max_iterations, or alpha nearer 2")
        for name in (protocol.proposal(iteration), protocol.structure_scalars(iteration)):
            (work / name).unlink(missing_ok=True)
        structure_seconds = _step(ff, folder, case, protocol.STRUCTURE3D_SCRIPT, f"structure3d_{k}", k, progress)
        timings["structure"] += structure_seconds
        sscal = fields.read_scalars(work / protocol.structure_scalars(iteration))
        if (case.structure.law == "saint_venant_kirchhoff"
                and not sscal.get(protocol.SVK_CHANGE, 0.0) <= case.structure.newton_tolerance):
            raise Stop("structure_newton_not_converged", iteration, newton.structure_diagnosis(case, sscal))
        try:
            proposed = fields.read_array(work / protocol.proposal(iteration), expected=structure.n_u)
        except NonFiniteFieldError as exc:
            raise Stop("diverged_nan", iteration, f"the structure step produced NaN or infinite values: {exc}") from None
        return proposed, {"fluid": fscal, "structure": sscal, "fluid_seconds": fluid_seconds,
                          "structure_seconds": structure_seconds}

    def accept(it: Iterate) -> None:
        fields.write_array(work / protocol.displacement(it.iteration), it.next)
        f, s = it.record["fluid"], it.record["structure"]
        row = {"iteration": it.iteration, "displacement_change": it.change, "convergence_measure": it.measure,
               "relaxation": it.info.get("relaxation"), "max_displacement": _max_norm(it.next),
               **{c: f.get(c) for c in ("force_x", "force_y", "force_z", "chi_volume", "v_structure_l2")},
               **{c: s.get(c) for c in ("load_x", "load_y", "load_z")},
               "fluid_residual": f.get(protocol.RESIDUAL), "structure_residual": s.get(protocol.RESIDUAL),
               "fluid_reused": bool(f.get(protocol.REUSED, 0)) if f else None,
               "fluid_seconds": it.record["fluid_seconds"], "structure_seconds": it.record["structure_seconds"],
               "note": ""}
        # the fluid probes of the iteration's fluid step, the displacement ones of its accepted u
        state["probes"] = run3d.probe_values(case, f, lambda point: structure.value_at(it.next, point))
        row.update(run3d.probe_row(state["probes"]))
        state["history"].append(row)
        state["iterations"] = it.iteration
        state["u"], state["fluid"] = it.next, f
        if case.output.vtk_every_iteration:
            t = time.perf_counter()
            _iteration_vtk(folder, structure, it.iteration, it.next, flow, state)
            timings["write_vtk"] += time.perf_counter() - t
        _write_history(folder, state["history"], columns(case))
        checkpoint.save(work, it.iteration, list(it.changes), updater, state["history"], state["vtk_series"], [])
        progress({"event": "iteration", **row, "measure": settings.measure, "tolerance": settings.tolerance,
                  "elapsed_seconds": time.perf_counter() - start})

    def reject(it: Iterate, stop: Stop) -> None:
        state["diagnosis"] = stop.diagnosis

    first, changes, u = 1, None, None
    iterates = None
    if resume and (work / CHECKPOINT).exists():
        meta = checkpoint.restore_records(work, structure.n_u, updater, settings.method)
        n = meta["iteration"]
        iterates = [fields.read_array(work / protocol.displacement(i), expected=structure.n_u) for i in range(n + 1)]
        first, changes, u = n + 1, list(meta["changes"]), iterates[-1]
        state["history"], state["iterations"], state["u"] = meta["history"], n, u
        state["vtk_series"] = {k: [tuple(e) for e in v] for k, v in meta["vtk_series"].items()}
        last_fluid = work / protocol.fluid_scalars(n - 1)
        state["fluid"] = fields.read_scalars(last_fluid) if flow else {}
        progress({"event": "resumed", "iteration": n})
    else:
        u = fields.read_array(work / protocol.displacement(0), expected=structure.n_u)
    if not flow:
        # no flow: the map is constant, S(u) = S(0), and one structure step is the answer
        class Once:
            tolerance, measure, method, min_iterations, max_iterations, divergence_window = (
                float("inf"), "absolute", "none", 1, 1, 1)
        settings_loop = Once
    else:
        settings_loop = settings
    try:
        state["status"] = fixed_point(propose, u, structure.norm, updater, settings_loop, accept=accept,
                                      reject=reject, check=lambda it: _check_deformed(case, structure, it),
                                      first=first, changes=changes, iterates=iterates)
    except Stop as stop:
        state["status"], state["diagnosis"] = stop.status, stop.diagnosis
        state["stopped_at_iteration"] = stop.iteration
        progress({"event": "stopped", "iteration": stop.iteration, "status": stop.status, "diagnosis": stop.diagnosis})
    state["single_pass"] = not flow


def _judge(case: Case3D, folder: Path, structure: Structure, state: dict) -> None:
    """The validity checks of 2D (fsi_cli/validity.py) on a converged run, the force balance of the
    last fluid step's scalars among them: a failed one makes it converged_invalid."""
    state["checks"] = []
    state["force_balance"] = validity.action_reaction(state.get("fluid") or {}, 3)
    u = state.get("u")
    if state["status"] != "converged" or u is None:
        return
    flow = templates3d.fluid_flow(case)
    last = folder / "work" / protocol.structure_scalars(state["iterations"])
    outcome = validity.Outcome(case, SimpleNamespace(structure_solve=True, fluid_solve=flow, iterate=flow),
                               state.get("fluid") or {}, structure_points=structure.mesh.points,
                               force_balance=state.get("force_balance"),
                               structure_triangles=structure.mesh.tetrahedra,
                               vertex_displacement=structure.at_vertices(u),
                               structure_scalars=fields.read_scalars(last) if last.is_file() else None)
    change, size = (state["history"][-1]["displacement_change"] if state["history"] else None), structure.norm(u)
    if flow and change is not None:
        outcome.relative_change = change / size if size > 0 else 0.0
    state["checks"] = validity.evaluate(outcome)
    if validity.failed(state["checks"]):
        state["status"] = INVALID


def _check_deformed(case: Case3D, structure: Structure, it: Iterate) -> None:
    """The deformed structure must stay a mesh (no inverted tetrahedron) inside D, as in 2D."""
    what = f"the displacement of iteration {it.iteration}"
    moved = structure.at_vertices(it.next)
    flipped = geometry_checks.inverted_tetrahedra(structure.mesh.points, structure.mesh.tetrahedra, moved)
    if flipped:
        raise Stop("inverted_elements", it.iteration,
                   f"{what} inverts {flipped} of {structure.mesh.n_tetrahedra} structure tetrahedra")
    outside = geometry_checks.outside_bounds(structure.mesh.points + moved, case.geometry.fluid.bounds)
    if outside:
        raise Stop("left_domain", it.iteration, f"{what} moves {outside} structure vertices outside the fluid box D")


def _fluid_newton_diagnosis(case: Case3D, scalars: dict) -> str:
    steps = fluid_steps(scalars)
    text = (f"Newton's method for the Navier-Stokes step stopped after {len(steps)} iterations with a relative "
            f"update {scalars.get(protocol.NEWTON_CHANGE, float('nan')):.2e} above fluid.newton_tolerance "
            f"{case.fluid.newton_tolerance:.0e}")
    if steps:
        text += f"; its last steps (residual |r| / |r0|, update |dv| / |v|): {listing(steps)}"
    if still_falling(steps):
        return text + f"; the residual was still falling: try a larger fluid.newton_max_iterations ({case.fluid.newton_max_iterations} now)"
    return text + "; the flow is too fast for Newton from the Stokes solution on this mesh: a finer mesh or a smaller inflow"


def _max_norm(u: np.ndarray) -> float:
    return float(np.max(np.linalg.norm(u.reshape(-1, 3), axis=1)))


def _write_history(folder: Path, rows: list[dict], names: list[str]) -> None:
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=names, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if v is None else repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    atomic_write_text(folder / protocol.HISTORY, out.getvalue())


def _fluid_fields(folder: Path, state: dict):
    """The fluid mesh (the same at every step: read once) and the last fluid step's flow at its vertices."""
    work = folder / "work"
    if "fluid_mesh" not in state:
        state["fluid_mesh"] = fields.read_mesh3(work / protocol.MESH3D_SAVED)
    mesh = state["fluid_mesh"]
    return mesh, fields.read_flow3(work / protocol.FLOW3D, mesh.n_vertices)


def _iteration_vtk(folder: Path, structure: Structure, iteration: int, u: np.ndarray, flow: bool, state: dict) -> None:
    """vtk/fluid_NNNN.vtu (the flow of the iteration's fluid step) and structure_NNNN.vtu (its
    accepted displacement), and the .pvd series listing them: what output.vtk_every_iteration
    writes in 2D. The series goes into the checkpoint, so a resumed run extends it."""
    from . import output

    vtk = folder / "vtk"
    written = [("structure", lambda path: _structure_vtu(path, structure, u))]
    if flow:
        mesh, fluid = _fluid_fields(folder, state)
        written.append(("fluid", lambda path: run3d.write_vtu(path, mesh, fluid)))
    for which, write in written:
        name = f"{which}_{iteration:04d}.vtu"
        write(vtk / name)
        series = state["vtk_series"][which]
        series[:] = [e for e in series if e[0] < iteration] + [(iteration, name)]
        output.write_pvd(vtk / f"{which}.pvd", series)


def _structure_vtu(path: Path, structure: Structure, u: np.ndarray) -> None:
    import meshio

    from .files import replacing

    m = meshio.Mesh(structure.mesh.points, [("tetra", structure.mesh.tetrahedra)],
                    point_data={"displacement": structure.at_vertices(u)})
    try:
        with replacing(path) as tmp:
            meshio.write(str(tmp), m, file_format="vtu")
    except OSError as exc:
        raise IOFailure.from_os(exc, path) from None


def _final_vtu(folder: Path, which: str, iteration: int, series: list, write) -> None:
    """X_final.vtu: a hard link to the last iteration's file when that holds the final state (as
    2D does), else written."""
    final = folder / "vtk" / f"{which}_final.vtu"
    if series and series[-1][0] == iteration and (folder / "vtk" / series[-1][1]).is_file():
        final.unlink(missing_ok=True)
        try:
            os.link(folder / "vtk" / series[-1][1], final)
            return
        except OSError:  # a file system without hard links
            pass
    write(final)


def _write_outputs(case: Case3D, folder: Path, structure: Structure, state: dict, timings: dict) -> None:
    u = state.get("u")
    if u is None:
        return
    flow = templates3d.fluid_flow(case)
    t = time.perf_counter()
    n, series = state["iterations"], state["vtk_series"]
    _final_vtu(folder, "structure", n, series["structure"], lambda path: _structure_vtu(path, structure, u))
    if flow:
        mesh, fluid = _fluid_fields(folder, state)
        _final_vtu(folder, "fluid", n, series["fluid"], lambda path: run3d.write_vtu(path, mesh, fluid))
    timings["write_vtk"] += time.perf_counter() - t
    if not case.output.pictures:
        return
    from . import pictures3d

    t = time.perf_counter()
    displacement = structure.at_vertices(u)
    fmt = case.output.picture_format
    try:
        if flow:
            run3d.flow_picture(case, folder, mesh, fluid, (structure.mesh.points, structure.mesh.tetrahedra, displacement))
        pictures3d.deformed_structure(structure.mesh.points, structure.mesh.tetrahedra, displacement,
                                      folder / "figures" / f"deformed_structure.{fmt}",
                                      magnification=case.output.magnification, dpi=case.output.dpi)
    except IOFailure:
        raise
    except Exception as exc:  # noqa: BLE001  (a renderer that fails, e.g. no EGL: the results stand, the picture is said missing)
        state.setdefault("output_warnings", []).append(
            f"output.pictures: a picture could not be drawn ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); "
            "the VTK files hold the same fields")
    timings["pictures"] += time.perf_counter() - t


def _files(case: Case3D, folder: Path) -> dict:
    """summary.json's `files`: those the run wrote, the pictures in the case's format (`velocity_slice_png`)."""
    fmt = case.output.picture_format
    named = {**FILES, **{f"{name}_{fmt}": f"figures/{name}.{fmt}" for name in PICTURES}}
    return {k: v for k, v in named.items() if (folder / v).exists()}


def _write_summary(case: Case3D, folder: Path, state: dict, timings: dict, start: float) -> dict:
    history, f = state["history"], state.get("fluid") or {}
    last = history[-1] if history else {}
    flow = templates3d.fluid_flow(case)
    forces = {}
    if flow and f:
        forces["structure"] = {"drag": f.get(protocol.FORCE_X), "lift": f.get(protocol.FORCE_Y),
                               "side": f.get(protocol.FORCE_Z),
                               "method": "penalization force (1/eps) chi v over D"}
        forces.update(run3d.forces(case, f))
    status, checks = state["status"], state.get("checks", [])
    summary = {
        "schema_version": SCHEMA_VERSION,
        "status": status,
        "converged": status == "converged",
        "dimension": 3,
        "iterations": state["iterations"],
        "stopped_at_iteration": state.get("stopped_at_iteration"),
        "diagnosis": state.get("diagnosis"),
        "diverged": status in DIVERGED,
        "max_displacement": last.get("max_displacement"),
        "displacement_change": last.get("displacement_change"),
        "convergence_measure": last.get("convergence_measure"),
        "v_structure_l2": last.get("v_structure_l2"),
        "scene": {"effects": case.effects.named(),
                  "steps": {"mesh": "run", "fluid": "run" if flow else "skipped", "structure": "run",
                            "coupling": "run" if flow else "skipped"}},
        "coupling": {"method": case.coupling.method if flow else "none", "measure": case.coupling.measure,
                     "tolerance": case.coupling.tolerance, "max_iterations": case.coupling.max_iterations,
                     "norm": "L2(Omega_S), the structure's mass matrix"},
        "epsilon": case.epsilon() if flow else None,
        "forces": forces,
        "loads": {k: last.get(k) for k in ("load_x", "load_y", "load_z")},
        "force_balance": state.get("force_balance"),
        "probes": state.get("probes") or run3d.probe_values(case, {}),
        "indicator": {"chi_volume": f.get(protocol.CHI_VOLUME), "deformed_volume": f.get(protocol.DEFORMED_VOLUME),
                      "structure_volume": f.get(protocol.STRUCTURE_VOLUME)} if f else None,
        "newton_iterations": int(f[protocol.NEWTON_ITERATIONS]) if case.effects.convection and f else None,
        "max_linear_residual": {"fluid": max((r["fluid_residual"] for r in history if r.get("fluid_residual") is not None),
                                             default=None),
                                "structure": max((r["structure_residual"] for r in history
                                                  if r.get("structure_residual") is not None), default=None)},
        "mesh": None if state.get("mesh") is None else {
            **state["mesh"], "unknowns": int(f[protocol.UNKNOWNS]) if protocol.UNKNOWNS in f else None,
            "element": case.fluid.element, "structure": state.get("structure_mesh")},
        "seconds": time.perf_counter() - start,
        "timings": {k: round(v, 3) for k, v in timings.items()},
        "valid": None if not checks and status != "converged" else not validity.failed(checks),
        "validity": [c.as_dict() for c in checks],
        "choices": [c.as_dict() for c in case.choices],
        "warnings": [c.line() for c in checks if c.verdict != PASS] + state.get("output_warnings", []),
        "error": state.get("error"),
        "files": _files(case, folder),
        "fsi_version": __version__,
        "case": case.model_dump(mode="json"),
    }
    write_json(folder / protocol.SUMMARY, summary)
    return summary
