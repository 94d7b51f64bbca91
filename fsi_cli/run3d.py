"""One run of a 3D fluid scene: gmsh meshes the box minus its holes in a child process, one
FreeFem++ step solves the flow (Stokes, or Navier-Stokes by Newton), and fsi writes summary.json,
the VTK of tetrahedra and the mid-plane picture. The folder is the 2D run's (runner/folder.py):
run.json first, the lock, scripts/, logs/, work/, vtk/, figures/.

A 3D fluid scene is one step: --resume runs it again from the start. A scene with a structure is
Algorithm 1 (fsi_cli/coupled3d.py), which meshes with mesh() here."""

from __future__ import annotations

import contextlib
import importlib.util
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from . import freefem, protocol, templates3d
from .mesh3d import child_environment
from .case.geometry3d import FACE_LABELS, hole_label
from .case.schema3d import Case3D
from .errors import FsiError, IOFailure, MesherError
from .files import atomic_write_text, write_json
from .freefem import tail
from .results import SCHEMA_VERSION
from .runner.folder import RESULT_FOLDERS, inspect_folder, locked, make_folder, prepare_folder, refuse_strangers, write_marker
from .version import __version__

MESHER_MODULE = "fsi_cli.mesh3d"
PICTURE = "velocity_slice"
FILES = {"fluid_vtk": "vtk/fluid_final.vtu", "history": protocol.HISTORY, "mesh_log": "logs/mesh3d.log",
         "fluid_log": "logs/fluid3d.log"}
# a fluid scene's one row, as a 2D single pass writes it: the total force on the holes, the probes
HISTORY_COLUMNS = ["iteration", "force_x", "force_y", "force_z", "newton_iterations", "fluid_residual", "fluid_seconds"]


def gmsh_available() -> bool:
    return importlib.util.find_spec("gmsh") is not None


def run(case: Case3D, folder: Path | None = None, *, force: bool = False, progress=None,
        ff: freefem.FreeFem | None = None, threads: int | None = None) -> tuple[Path, dict]:
    """Mesh and solve a 3D fluid scene, and write its results: (folder, summary). FreeFEM's and
    gmsh's failures are raised after a summary with the status ``freefem_failed`` (the status of
    a failed external step, which --resume takes and the exit codes know; its `error` names
    gmsh or FreeFem++) is written."""
    ff = ff or freefem.locate()
    return in_new_folder(case, folder, force, lambda f: _execute(case, f, ff, progress or (lambda event: None), threads))


def in_new_folder(case: Case3D, folder: Path | None, force: bool, execute) -> tuple[Path, dict]:
    """execute(folder) in the run's folder made ready as the 2D run makes it (checked, locked,
    emptied of an earlier run's results with --force, run.json first): (folder, summary)."""
    folder = Path(folder) if folder is not None else case.output_folder()
    inspect_folder(folder)
    make_folder(folder)
    with locked(folder, "output.folder"):
        prepare_folder(folder, force)
        write_marker(folder, case)
        return folder, execute(folder)


def _execute(case: Case3D, folder: Path, ff: freefem.FreeFem, progress, threads: int | None) -> dict:
    start = time.perf_counter()
    timings: dict[str, float] = {}
    state: dict = {"status": "running"}
    progress({"event": "start", "case": case.name, "folder": str(folder)})
    try:
        for name in RESULT_FOLDERS:
            make_folder(folder / name)
        work = folder / "work"
        scripts = templates3d.render(case, ff.plugin_dir or "")
        for name, text in scripts.items():
            atomic_write_text(folder / "scripts" / f"{name}.edp", text)
        write_json(work / protocol.MESH3D_SPEC, templates3d.mesh_spec(case, threads=1))
        t = time.perf_counter()
        state["mesh"] = mesh(case, folder)
        timings["mesh"] = time.perf_counter() - t
        progress({"event": "meshes", "fluid_tetrahedra": state["mesh"]["tetrahedra"]})
        t = time.perf_counter()
        refuse_strangers(work, "output.folder")
        log = folder / "logs" / "fluid3d.log"
        with newton_lines(case, log, 1, progress):
            freefem.run_script(ff, folder / "scripts" / f"{protocol.FLUID3D_SCRIPT}", work, log,
                               timeout=case.run.step_timeout, step="3D fluid step", threads=threads)
        timings["fluid"] = time.perf_counter() - t
        from . import fields

        scalars = fields.read_scalars(work / protocol.FLUID3D_SCALARS)
        state["scalars"] = scalars
        _write_history(case, folder, scalars, timings["fluid"])
        _write_outputs(case, folder, state, timings)
        state["status"] = _status(case, scalars)
    except (FsiError, KeyboardInterrupt) as exc:
        record_failure(state, exc, lambda: _write_summary(case, folder, state, timings, start))
        raise
    return _write_summary(case, folder, state, timings, start)


def record_failure(state: dict, exc: BaseException, write_summary) -> None:
    """A failed or interrupted 3D run's status in its summary, written before the exception goes on:
    gmsh's and FreeFEM's failures (and a case the step found wrong) are freefem_failed, the
    file system's io_failed, an interrupt interrupted (its summary must be written: --resume reads it)."""
    if isinstance(exc, KeyboardInterrupt):
        state["status"] = "interrupted"
        write_summary()
        return
    state["status"] = "io_failed" if isinstance(exc, IOFailure) else "freefem_failed"
    state["error"] = str(exc).splitlines()[0]
    try:
        write_summary()
    except IOFailure:
        pass


def newton_lines(case: Case3D, log: Path, iteration: int, progress, step: str = "fluid"):
    """While a 3D step that runs Newton works (Navier-Stokes in the fluid step, St. Venant-Kirchhoff
    in the structure step: a P2 step of minutes), its log's Newton lines as progress events, as
    2D's steps give them."""
    newton_runs = (case.effects.convection if step == "fluid" else
                   case.has_structure and case.structure.law == "saint_venant_kirchhoff")
    if progress is None or not newton_runs:
        return contextlib.nullcontext()
    from .runner import newton

    return newton.LogWatch(log, step, iteration, progress, quiet=newton.QUIET_SECONDS)


def _status(case: Case3D, scalars: dict) -> str:
    if case.effects.convection and not scalars.get(protocol.NEWTON_CHANGE, 1.0) < case.fluid.newton_tolerance:
        return "not_converged"
    return "converged"


def mesh(case: Case3D, folder: Path) -> dict:
    """gmsh in a child process, in work/, its messages in logs/mesh3d.log; the mesh checked (and
    the structure's, for a scene with one: fsi_cli/coupled3d.py)."""
    if not gmsh_available():
        raise MesherError("a 3D scene is meshed by gmsh, which is not installed: pip install gmsh "
                          "(on Debian it needs libglu1-mesa, libgl1, libgomp1, libxcursor1, libxft2, libxinerama1: ./dev.sh installs them)")
    work, log_file = folder / "work", folder / "logs" / "mesh3d.log"
    # -P: the working directory (work/) is not put on the child's import path, so no file there
    # could stand in for gmsh or fsi_cli; work/ is checked to hold only fsi's files besides
    argv = [sys.executable, "-P", "-m", MESHER_MODULE, protocol.MESH3D_SPEC, protocol.MESH3D, protocol.MESH3D_REPORT]
    if case.has_structure:
        argv.append(protocol.STRUCTURE3D_MESH)
    refuse_strangers(work, "output.folder")
    env = child_environment()
    log_file.unlink(missing_ok=True)
    for name in (protocol.MESH3D, protocol.MESH3D_REPORT, protocol.STRUCTURE3D_MESH):
        (work / name).unlink(missing_ok=True)
    for i, hole in enumerate(case.geometry.holes):
        if hole.shape == "step":  # the child reads it under a name of fsi's
            target = work / protocol.cad_hole(i)
            target.unlink(missing_ok=True)
            shutil.copyfile(hole.file, target)
    with open(os.open(log_file, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644), "wb") as log:
        log.write(("$ " + " ".join(argv) + "\n").encode())
        log.flush()
        proc = subprocess.Popen(argv, cwd=work, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                start_new_session=True, preexec_fn=freefem.die_with_parent(os.getpid()))
    freefem.register_child(proc)
    try:
        timeout = case.run.step_timeout
        try:
            code = proc.wait(timeout=timeout if timeout <= freefem.MAX_TIMER_SECONDS else None)
        except subprocess.TimeoutExpired:
            freefem.kill_child(proc)
            raise MesherError(f"gmsh did not mesh the 3D scene within run.step_timeout = {timeout:g} s", log_file,
                              tail(log_file)) from None
        except BaseException:
            freefem.kill_child(proc)
            raise
    finally:
        freefem.unregister_child(proc)
    if code != 0:
        raise MesherError(f"gmsh failed to mesh the 3D scene (exit {code})", log_file, tail(log_file))
    from .meshfiles import MeshFileError, read_tetra_msh

    sb = case.geometry.structure
    if sb is not None and sb.shape == "mesh":
        from .meshfiles3d import write_freefem

        write_freefem(work / protocol.STRUCTURE3D_MESH, sb.mesh())

    labels = sorted(FACE_LABELS.values()) + [hole_label(i) for i in range(len(case.geometry.holes))]
    try:
        got = read_tetra_msh(work / protocol.MESH3D, labels)
    except MeshFileError as exc:
        raise MesherError(f"the 3D mesh gmsh wrote is not the scene: {exc}", log_file) from None
    out = {"tetrahedra": got.tetrahedra, "vertices": got.vertices,
           "boundary_triangles": {_label_name(case, k): v for k, v in got.triangles_by_label.items()}}
    if case.has_structure:
        try:
            own = read_tetra_msh(work / protocol.STRUCTURE3D_MESH, case.geometry.structure.labels())
        except MeshFileError as exc:
            raise MesherError(f"the structure's 3D mesh gmsh wrote is not its {case.geometry.structure.shape}: {exc}",
                              log_file) from None
        out["structure"] = {"tetrahedra": own.tetrahedra, "vertices": own.vertices}
    return out


def _label_name(case: Case3D, label: int) -> str:
    for face, value in FACE_LABELS.items():
        if value == label:
            return face
    return case.geometry.holes[label - hole_label(0)].name


def _write_outputs(case: Case3D, folder: Path, state: dict, timings: dict) -> None:
    from . import fields

    t = time.perf_counter()
    work = folder / "work"
    mesh = fields.read_mesh3(work / protocol.MESH3D_SAVED)
    flow = fields.read_flow3(work / protocol.FLOW3D, mesh.n_vertices)
    state["vertices"] = mesh.n_vertices
    write_vtu(folder / FILES["fluid_vtk"], mesh, flow)
    timings["outputs"] = time.perf_counter() - t
    if case.output.pictures:
        t = time.perf_counter()
        state["picture"] = flow_picture(case, folder, mesh, flow)
        timings["pictures"] = time.perf_counter() - t


def flow_picture(case: Case3D, folder: Path, mesh, flow: dict, structure: tuple | None = None) -> Path:
    """figures/velocity_slice.<fmt>: the speed on the case's slice plane (Case3D.slice_plane)."""
    from . import pictures3d

    axis, at = case.slice_plane()
    return pictures3d.flow_slice(mesh, flow, case.geometry.fluid.bounds, axis, at,
                                 folder / "figures" / f"{PICTURE}.{case.output.picture_format}",
                                 dpi=case.output.dpi, structure=structure)


def _write_history(case: Case3D, folder: Path, scalars: dict, seconds: float) -> None:
    from . import output
    from .case.schema3d import probe_columns3

    holes = forces(case, scalars).values()
    row = {"iteration": 1, **{f"force_{c}": sum(f[k] for f in holes) if holes else None
                              for c, k in (("x", "drag"), ("y", "lift"), ("z", "side"))},
           "newton_iterations": int(scalars[protocol.NEWTON_ITERATIONS]) if case.effects.convection else None,
           "fluid_residual": scalars.get(protocol.RESIDUAL), "fluid_seconds": round(seconds, 4),
           **probe_row(probe_values(case, scalars)), "note": "single pass: fluid"}
    probes = [c for name, probe in case.probes.items() for c in probe_columns3(name, probe.field)]
    output.write_csv(folder / protocol.HISTORY, [row], HISTORY_COLUMNS + probes + ["note"])


def write_vtu(path: Path, mesh, flow: dict) -> None:
    import meshio

    from .files import replacing

    m = meshio.Mesh(mesh.points, [("tetra", mesh.tetrahedra)],
                    point_data={"velocity": flow["velocity"], "pressure": flow["pressure"]})
    try:
        with replacing(path) as tmp:
            meshio.write(str(tmp), m, file_format="vtu")
    except OSError as exc:
        raise IOFailure.from_os(exc, path) from None


def forces(case: Case3D, scalars: dict) -> dict:
    out = {}
    for i, hole in enumerate(case.geometry.holes):
        kx, ky, kz = protocol.hole_force3(i)
        if kx in scalars:
            out[hole.name] = {"drag": scalars[kx], "lift": scalars[ky], "side": scalars[kz],
                              "method": "stress on the hole (volume form of the momentum residual)"}
    return out


def probe_values(case: Case3D, scalars: dict, displacement=None) -> dict:
    """summary.json's probes: the flow's as the fluid step's FreeFEM evaluated it at each point
    (exact for the element), a displacement as `displacement(point)` gives it (the structure's
    own element, fsi_cli/coupled3d.py); None where no step computed it."""
    out = {}
    for i, (name, probe) in enumerate(case.probes.items()):
        if probe.field == "pressure":
            value = scalars.get(protocol.probe(i))
        elif probe.field == "velocity":
            value = [scalars.get(k) for k in protocol.probe_velocity3(i)]
            value = None if value[0] is None else value
        else:
            value = None if displacement is None else [float(v) for v in displacement(probe.point)]
        out[name] = {"field": probe.field, "point": list(probe.point), "value": value}
    return out


def probe_row(probes: dict) -> dict:
    """The probe values (probe_values) as history columns (schema3d.probe_columns3)."""
    from .case.schema3d import probe_columns3

    row = {}
    for name, pv in probes.items():
        columns = probe_columns3(name, pv["field"])
        value = pv["value"]
        values = [value] if pv["field"] == "pressure" else (value or [None] * 3)
        row.update(zip(columns, values))
    return row


def _reynolds(case: Case3D, scalars: dict) -> dict | None:
    if protocol.INFLOW_MEAN_SPEED not in scalars:
        return None
    length, what = case.reference_length()
    speed = scalars[protocol.INFLOW_MEAN_SPEED]
    return {"value": case.fluid.density * speed * length / case.fluid.viscosity, "speed": speed,
            "speed_is": "mean normal inflow speed", "length": length, "length_is": what}


def _write_summary(case: Case3D, folder: Path, state: dict, timings: dict, start: float) -> dict:
    scalars = state.get("scalars", {})
    mesh = state.get("mesh")
    seconds = {k: v for k, v in scalars.items() if k.startswith(protocol.SECONDS)}
    summary = {
        "schema_version": SCHEMA_VERSION,
        "status": state["status"],
        "converged": state["status"] == "converged",
        "dimension": 3,
        "iterations": 1 if scalars else 0,
        "scene": {"effects": case.effects.named(),
                  "steps": {"mesh": "run", "fluid": "run", "structure": "skipped", "coupling": "skipped"}},
        "forces": forces(case, scalars),
        "reynolds": _reynolds(case, scalars),
        "newton_iterations": int(scalars[protocol.NEWTON_ITERATIONS]) if case.effects.convection and scalars else None,
        "newton_change": scalars.get(protocol.NEWTON_CHANGE) if case.effects.convection else None,
        "flux": {"in": scalars.get(protocol.FLUX_IN), "out": scalars.get(protocol.FLUX_OUT)},
        "probes": probe_values(case, scalars),
        "max_linear_residual": {"fluid": scalars.get(protocol.RESIDUAL)},
        "mesh": None if mesh is None else {**mesh, "tetrahedra": int(scalars.get(protocol.TETRAHEDRA, mesh["tetrahedra"])),
                                             "element": case.fluid.element,
                                             "unknowns": int(scalars[protocol.UNKNOWNS]) if protocol.UNKNOWNS in scalars else None},
        "seconds": time.perf_counter() - start,
        "timings": {**{k: round(v, 3) for k, v in timings.items()},
                    **{f"freefem_{k.removeprefix(protocol.SECONDS)}": v for k, v in seconds.items()}},
        "warnings": [],
        "error": state.get("error"),
        "files": {**{k: v for k, v in FILES.items() if (folder / v).exists()},
                  **({f"{PICTURE}_{case.output.picture_format}": str(state["picture"].relative_to(folder))}
                     if state.get("picture") else {})},
        "fsi_version": __version__,
        "case": case.model_dump(mode="json"),
    }
    write_json(folder / protocol.SUMMARY, summary)
    return summary


def resume(folder: Path, case: Case3D, *, progress=None, ff: freefem.FreeFem | None = None,
           threads: int | None = None) -> tuple[Path, dict]:
    """A 3D fluid scene is one step: its resume runs it again in the same folder (whose lock the
    caller holds)."""
    ff = ff or freefem.locate()
    prepare_folder(folder, force=True, key="--resume")
    write_marker(folder, case)
    return folder, _execute(case, folder, ff, progress or (lambda event: None), threads)
