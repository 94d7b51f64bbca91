"""One run of a case: render, mesh, iterate Algorithm 1, write the results.

Layout of a run folder::

    summary.json  history.csv
    scripts/  mesh.edp fluid.edp structure.edp   (as rendered)
    logs/     mesh.log fluid_0001.log structure_0001.log ...
    work/     meshes and field files exchanged with FreeFem++
    vtk/      fluid_final.vtu structure_final.vtu, per-iteration files, *.pvd
    figures/  deformed_structure.png velocity.png
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from . import __version__, coupling, fields, freefem, norms, output, templates
from .case import Case
from .errors import CaseError, FsiError

RUN_ENTRIES = ("summary.json", "history.csv", "scripts", "logs", "work", "vtk", "figures")
HISTORY_COLUMNS = [
    "iteration", "displacement_change", "max_displacement", "v_structure_l2", "chi_area",
    "relaxation", "fluid_seconds", "structure_seconds", "elapsed_seconds",
]

Progress = Callable[[dict], None]


@dataclass
class RunResult:
    folder: Path
    summary: dict
    history: list[dict] = field(default_factory=list)

    @property
    def converged(self) -> bool:
        return bool(self.summary.get("converged"))

    @property
    def status(self) -> str:
        return self.summary["status"]


def holds_run(folder: Path) -> bool:
    return folder.is_dir() and any((folder / name).exists() for name in ("summary.json", "work", "scripts"))


def prepare_folder(folder: Path, force: bool) -> None:
    """Refuse to mix two runs in one folder; with force, clear our own entries only."""
    if folder.exists() and not folder.is_dir():
        raise CaseError("output.folder", f"{folder} exists and is not a folder")
    if holds_run(folder):
        if not force:
            raise CaseError("output.folder", f"{folder} holds another run; choose another folder or use --force")
        for name in RUN_ENTRIES:
            target = folder / name
            if target.is_dir():
                shutil.rmtree(target)
            elif target.exists():
                target.unlink()
    folder.mkdir(parents=True, exist_ok=True)


class _Run:
    def __init__(self, case: Case, folder: Path, ff: freefem.FreeFem, progress: Progress | None, threads: int | None):
        self.case, self.folder, self.ff, self.threads = case, folder, ff, threads
        self.progress = progress or (lambda event: None)
        self.scripts_dir, self.logs, self.work = folder / "scripts", folder / "logs", folder / "work"
        self.vtk, self.figures = folder / "vtk", folder / "figures"
        self.history: list[dict] = []
        self.vtk_series: dict[str, list[tuple[float, str]]] = {"fluid": [], "structure": []}
        self.start = time.perf_counter()
        self.state: dict = {}

    def step(self, name: str, iteration: int | None = None) -> float:
        suffix = "" if iteration is None else f"_{iteration:04d}"
        args = [] if iteration is None else ["-k", str(iteration - 1)]
        where = name if iteration is None else f"{name} step, iteration {iteration}"
        return freefem.run_script(
            self.ff, self.scripts_dir / f"{name}.edp", self.work, self.logs / f"{name}{suffix}.log",
            args=args, timeout=self.case.run.step_timeout, step=where, threads=self.threads,
        )

    def execute(self) -> dict:
        case = self.case
        for d in (self.scripts_dir, self.logs, self.work, self.vtk, self.figures):
            d.mkdir(parents=True, exist_ok=True)
        templates.write(templates.render(case), self.scripts_dir)
        self.progress({"event": "start", "case": case.name, "folder": str(self.folder)})

        self.step("mesh")
        fmesh = fields.read_mesh(self.work / "fluid.msh")
        smesh = fields.read_mesh(self.work / "structure.msh")
        self.state.update(fluid_mesh=fmesh, structure_mesh=smesh)
        mass = norms.p1_mass_matrix(smesh.points, smesh.triangles)
        n_u = 2 * smesh.n_vertices
        u = fields.read_array(self.work / "u_0.txt", expected=n_u)
        self.state["u"] = fields.split_vector(u)
        self.progress({"event": "meshes", "fluid_triangles": fmesh.n_triangles, "structure_triangles": smesh.n_triangles})

        updater = coupling.make("none")
        tol = case.coupling.tolerance
        status = "not_converged"
        for iteration in range(1, case.coupling.max_iterations + 1):
            k = iteration - 1
            t_fluid = self.step("fluid", iteration)
            fluid = fields.read_named_arrays(self.work / f"fluid_{k}.txt")
            scalars = fields.read_scalars(self.work / f"fluid_{k}.scalars")
            self._check_fluid(fluid, fmesh, k)
            t_struct = self.step("structure", iteration)
            proposed = fields.read_array(self.work / f"utilde_{k + 1}.txt", expected=n_u)
            change = norms.l2_norm(fields.split_vector(proposed) - fields.split_vector(u), mass)
            u_next = updater.update(u, proposed)
            fields.write_array(self.work / f"u_{k + 1}.txt", u_next)
            disp = fields.split_vector(u_next)
            max_disp = float(np.max(np.hypot(disp[:, 0], disp[:, 1])))
            row = {
                "iteration": iteration,
                "displacement_change": change,
                "max_displacement": max_disp,
                "v_structure_l2": scalars["v_structure_l2"],
                "chi_area": scalars["chi_area"],
                "relaxation": updater.info().get("relaxation"),
                "fluid_seconds": round(t_fluid, 4),
                "structure_seconds": round(t_struct, 4),
                "elapsed_seconds": round(time.perf_counter() - self.start, 4),
            }
            self.history.append(row)
            self.state.update(u=disp, fluid=fluid, scalars=scalars, change=change, iterations=iteration)
            if case.output.vtk_every_iteration:
                self._write_iteration_vtk(iteration, fmesh, smesh, fluid, disp)
            output.write_csv(self.folder / "history.csv", self.history, HISTORY_COLUMNS)
            self.progress({"event": "iteration", **row, "tolerance": tol})
            u = u_next
            if change <= tol:
                status = "converged"
                break
        self._write_final(status)
        return self.summary(status)

    def _check_fluid(self, fluid: dict, fmesh: fields.TriMesh, k: int) -> None:
        for name in ("velocity_x", "velocity_y", "pressure", "pressure_dynamic"):
            if name not in fluid or len(fluid[name]) != fmesh.n_vertices:
                raise fields.FieldFileError(f"fluid step {k + 1}: field {name!r} missing or of the wrong size in fluid_{k}.txt")
        if "chi" not in fluid or len(fluid["chi"]) != fmesh.n_triangles:
            raise fields.FieldFileError(f"fluid step {k + 1}: field 'chi' missing or of the wrong size in fluid_{k}.txt")

    def _write_iteration_vtk(self, iteration, fmesh, smesh, fluid, disp) -> None:
        fname, sname = f"fluid_{iteration:04d}.vtu", f"structure_{iteration:04d}.vtu"
        output.fluid_vtu(self.vtk / fname, fmesh, fluid)
        output.structure_vtu(self.vtk / sname, smesh, disp)
        self.vtk_series["fluid"].append((iteration, fname))
        self.vtk_series["structure"].append((iteration, sname))
        output.write_pvd(self.vtk / "fluid.pvd", self.vtk_series["fluid"])
        output.write_pvd(self.vtk / "structure.pvd", self.vtk_series["structure"])

    def _write_final(self, status: str) -> None:
        st = self.state
        if "fluid" not in st:
            return
        output.fluid_vtu(self.vtk / "fluid_final.vtu", st["fluid_mesh"], st["fluid"])
        output.structure_vtu(self.vtk / "structure_final.vtu", st["structure_mesh"], st["u"])
        if self.case.output.pictures:
            from . import pictures

            velocity = np.column_stack([st["fluid"]["velocity_x"], st["fluid"]["velocity_y"]])
            pictures.deformed_structure(self.figures / "deformed_structure.png", st["structure_mesh"], st["u"],
                                        self.case.output.magnification)
            pictures.velocity_around_structure(self.figures / "velocity.png", st["fluid_mesh"], velocity,
                                               st["structure_mesh"], st["u"])

    def summary(self, status: str, error: str | None = None) -> dict:
        case, st = self.case, self.state
        fmesh, smesh = st.get("fluid_mesh"), st.get("structure_mesh")
        scalars = st.get("scalars", {})
        u = st.get("u")
        chi_area, deformed_area = scalars.get("chi_area"), scalars.get("deformed_area")
        summary = {
            "status": status,
            "converged": status == "converged",
            "iterations": st.get("iterations", 0),
            "epsilon": case.penalization.epsilon,
            "tolerance": case.coupling.tolerance,
            "max_displacement": None if u is None else float(np.max(np.hypot(u[:, 0], u[:, 1]))),
            "v_structure_l2": scalars.get("v_structure_l2"),
            "v_structure_l2_over_epsilon": (
                None if "v_structure_l2" not in scalars else scalars["v_structure_l2"] / case.penalization.epsilon
            ),
            "displacement_change": st.get("change"),
            "chi_area_ratio": None if not chi_area or not deformed_area else chi_area / deformed_area,
            "seconds": round(time.perf_counter() - self.start, 3),
            "mesh": None if fmesh is None else {
                "fluid_triangles": fmesh.n_triangles,
                "fluid_vertices": fmesh.n_vertices,
                "fluid_unknowns": 2 * (fmesh.n_vertices + fmesh.n_triangles) + fmesh.n_vertices,
                "structure_triangles": smesh.n_triangles,
                "structure_vertices": smesh.n_vertices,
            },
            "warnings": case.warnings(),
            "error": error,
            "files": self._files(),
            "fsi_version": __version__,
            "freefem": {"executable": self.ff.executable, "plugin_dir": self.ff.plugin_dir},
            "case": case.model_dump(mode="json"),
        }
        return summary

    def _files(self) -> dict:
        names = {
            "history": "history.csv",
            "fluid_vtk": "vtk/fluid_final.vtu",
            "structure_vtk": "vtk/structure_final.vtu",
            "fluid_series": "vtk/fluid.pvd",
            "structure_series": "vtk/structure.pvd",
            "deformed_structure_png": "figures/deformed_structure.png",
            "velocity_png": "figures/velocity.png",
        }
        return {k: v for k, v in names.items() if (self.folder / v).exists()}


def run(case: Case, folder: Path | None = None, *, force: bool = False, progress: Progress | None = None,
        ff: freefem.FreeFem | None = None, threads: int | None = None) -> RunResult:
    """Run a validated case to convergence (or to its iteration cap) and write its results.

    FreeFEM failures are re-raised after a summary with the status
    ``freefem_failed`` has been written beside the results so far.
    """
    folder = Path(folder) if folder is not None else case.output_folder()
    ff = ff or freefem.locate()
    prepare_folder(folder, force)
    r = _Run(case, folder, ff, progress, threads)
    try:
        summary = r.execute()
    except FsiError as exc:
        output.write_json(folder / "summary.json", r.summary("freefem_failed", error=str(exc).splitlines()[0]))
        raise
    except KeyboardInterrupt:
        output.write_json(folder / "summary.json", r.summary("interrupted"))
        raise
    output.write_json(folder / "summary.json", summary)
    return RunResult(folder, summary, r.history)
