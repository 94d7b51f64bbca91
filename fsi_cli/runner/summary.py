"""summary.json: what a run ended with, as a typed object and its one serializer."""

from __future__ import annotations

from dataclasses import dataclass, fields as dataclass_fields
from pathlib import Path

import numpy as np

from ..results import INVALID, SCHEMA_VERSION
from .. import fields, freefem, norms, physics, protocol as p, scene, validity, verdicts
from ..version import __version__
from ..case import Case
from .loop import DIVERGED, Stop
from .records import max_norm, probe_values
from .state import RunState

FILES = {
    "history": p.HISTORY,
    "fluid_vtk": "vtk/fluid_final.vtu",
    "structure_vtk": "vtk/structure_final.vtu",
    "fluid_series": "vtk/fluid.pvd",
    "structure_series": "vtk/structure.pvd",
    "fields_text": "vtk/fields.json",
}
PICTURES = ("deformed_structure", "velocity", "convergence")


def result_files(case: Case) -> dict[str, str]:
    """summary.json's `files`, by key: the pictures in the case's format (`velocity_png`, `velocity_pdf`)."""
    fmt = case.output.picture_format
    return {**FILES, **{f"{name}_{fmt}": f"figures/{name}.{fmt}" for name in PICTURES}}


@dataclass
class Summary:
    """The fields are summary.json's keys, in its order."""

    status: str
    converged: bool
    diverged: bool
    iterations: int
    diagnosis: str | None
    stopped_at_iteration: int | None
    epsilon: float | None
    tolerance: float | None
    convergence_measure: str | None  # the kind of measure; its last value is last_measure
    coupling_method: str | None
    scene: dict
    forces: dict
    force_balance: dict | None
    effect_fields: dict  # the effects' fields (fsi_cli/physics), written here among the others
    probes: dict
    max_displacement: float | None
    v_structure_l2: float | None
    v_structure_l2_over_epsilon: float | None
    displacement_change: float | None
    last_measure: float | None
    chi_area_ratio: float | None
    max_linear_residual: dict
    seconds: float
    timings: dict
    mesh: dict | None
    valid: bool | None  # None: the run did not converge, so nothing was checked
    validity: list[dict]
    choices: list[dict]
    warnings: list[str]
    error: str | None
    files: dict
    fsi_version: str
    freefem: dict
    case: dict

    def to_dict(self) -> dict:
        # the layout's version first: a script reading summary.json checks it (docs/runs.md)
        out = {"schema_version": SCHEMA_VERSION}
        for f in dataclass_fields(self):
            out.update(self.effect_fields if f.name == "effect_fields" else {f.name: getattr(self, f.name)})
        return out


def build(case: Case, plan: scene.Plan, st: RunState, history: list[dict], *, status: str, error: str | None,
          stop: Stop | None, warnings: list[str], timings: dict, seconds: float, shared_mesh: bool, folder: Path,
          ff: freefem.FreeFem) -> Summary:
    scalars = st.scalars
    u = st.u
    chi_area, deformed_area = scalars.get(p.CHI_AREA), scalars.get(p.DEFORMED_AREA)
    # the epsilon the fluid step penalized with (none when no fluid step solved)
    v, epsilon = scalars.get(p.V_STRUCTURE_L2), scalars.get(p.EPSILON)
    balance = validity.action_reaction(scalars)
    checks = validity.evaluate(outcome(case, plan, st, balance, folder)) if status == "converged" else []
    if validity.failed(checks):
        status = INVALID
    residuals = {
        step: max((r[f"{step}_residual"] for r in history if r.get(f"{step}_residual") is not None), default=None)
        for step in ("fluid", "structure")
    }
    return Summary(
        status=status,
        converged=status == "converged",
        diverged=status in DIVERGED,
        iterations=st.iterations,
        diagnosis=None if stop is None else stop.diagnosis,
        stopped_at_iteration=None if stop is None else stop.iteration,
        epsilon=epsilon,
        tolerance=case.coupling.tolerance if plan.iterate else None,
        convergence_measure=case.coupling.measure if plan.iterate else None,
        coupling_method=case.coupling.method if plan.iterate else None,
        scene=plan.as_dict(),
        forces=forces(case, scalars),
        force_balance=balance,
        effect_fields=physics.summary(case, scalars, history),
        probes=probe_values(case, st),
        max_displacement=None if u is None else max_norm(u),
        v_structure_l2=v,
        v_structure_l2_over_epsilon=None if v is None or not epsilon else v / epsilon,
        displacement_change=st.change,
        last_measure=st.measure,
        chi_area_ratio=None if not chi_area or not deformed_area else chi_area / deformed_area,
        max_linear_residual=residuals,
        seconds=seconds,
        timings=timings,
        mesh=_mesh(case, st, shared_mesh),
        valid=None if not checks and status != "converged" else not validity.failed(checks),
        validity=[c.as_dict() for c in checks],
        choices=[c.as_dict() for c in case.choices],
        warnings=warnings + residual_warnings(case, history) + [c.line() for c in checks if c.verdict != verdicts.PASS],
        error=error,
        files={k: v for k, v in result_files(case).items() if (folder / v).exists()},
        fsi_version=__version__,
        freefem={"executable": ff.executable, "plugin_dir": ff.plugin_dir,
                 "sparse_solver": freefem.sparse_solver(case.run.solver),
                 # one process for the whole run (run.resident), or a process per step
                 "resident": bool(case.run.resident)},
        case=case.model_dump(mode="json"),
    )


def _mesh(case: Case, st: RunState, shared_mesh: bool) -> dict | None:
    g = st.geometry
    if g is None:
        return None
    fmesh, smesh = g.fluid_mesh, g.structure_mesh
    return {
        "fluid_triangles": fmesh.n_triangles,
        "fluid_vertices": fmesh.n_vertices,
        "mesh_step": "shared with an earlier point of the sweep" if shared_mesh else "run",
        "fluid_unknowns": int(st.scalars.get(p.UNKNOWNS, 2 * (fmesh.n_vertices + fmesh.n_triangles) + fmesh.n_vertices)),
        "structure_triangles": smesh.n_triangles if smesh else 0,
        "structure_vertices": smesh.n_vertices if smesh else 0,
        "structure_unknowns": int(g.n_u) if smesh else 0,
        "structure_element": case.structure.element if case.has_structure else None,
        **band_counts(case, fmesh),
    }


def band_counts(case: Case, fmesh: fields.TriMesh) -> dict:
    """Fluid triangles inside the refinement band (its region holds the structure's centre) and outside."""
    if case.geometry.fluid.refinement is None:
        return {}
    x0, x1, y0, y1 = case.geometry.structure.bounds
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    bary = fmesh.points[fmesh.triangles].mean(axis=1)
    region = fmesh.triangle_labels[int(np.argmin(np.linalg.norm(bary - centre, axis=1)))]
    inside = int(np.count_nonzero(fmesh.triangle_labels == region))
    return {"fluid_triangles_in_band": inside, "fluid_triangles_outside_band": fmesh.n_triangles - inside}


def forces(case: Case, scalars: dict) -> dict:
    out = {}
    if case.has_structure and p.FORCE_X in scalars:
        out["structure"] = {"drag": scalars[p.FORCE_X], "lift": scalars[p.FORCE_Y],
                            "method": "penalization volume integral (1/eps) int chi v"}
    for i, hole in enumerate(case.geometry.holes):
        key_x, key_y = p.hole_force(i)
        if key_x in scalars:
            out[hole.name] = {"drag": scalars[key_x], "lift": scalars[key_y],
                              "method": "stress on the hole (volume form of the momentum residual)"}
    return out


def outcome(case: Case, plan: scene.Plan, st: RunState, balance: dict | None, folder: Path) -> validity.Outcome:
    g = st.geometry
    o = validity.Outcome(case, plan, st.scalars, force_balance=balance)
    last = folder / "work" / p.structure_scalars(st.iterations)
    if plan.structure_solve and last.is_file():
        o.structure_scalars = fields.read_scalars(last)
    if g is not None and g.structure_mesh is not None and st.u is not None:
        o.structure_points, o.structure_triangles = g.structure_mesh.points, g.structure_mesh.triangles
        o.vertex_displacement = g.vertex_displacement(st.u)
        if st.change is not None:
            size = norms.dof_norm(st.u, g.mass)
            o.relative_change = st.change / size if size > 0 else 0.0
    return o


def residual_warnings(case: Case, history: list[dict]) -> list[str]:
    out = []
    limit = case.run.residual_warning
    for step in ("fluid", "structure"):
        values = [(r[f"{step}_residual"], r["iteration"]) for r in history if r.get(f"{step}_residual") is not None]
        if values:
            worst, it = max(values)
            if worst > limit:
                out.append(f"linear solver: the {step} system's relative residual |Ax-b|/|b| reached {worst:.1e} "
                           f"at iteration {it} (threshold {limit:.0e}): the system is ill-conditioned")
    return out
