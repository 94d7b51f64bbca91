"""What a run records as it goes: the rows of history.csv, probe values, and where the time went."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .. import fields, geometry_checks, physics, protocol as p
from ..case import Case, probe_columns
from ..timing import Timer
from ..newton_figures import columns as newton_columns, structure_steps
from .loop import Iterate
from .state import FluidResult, RunState

# the effects' columns (fsi_cli/physics) go between these two parts
HISTORY_COLUMNS = [
    "iteration", "displacement_change", "convergence_measure", "max_displacement", "v_structure_l2",
    "drag", "lift", "chi_area", "relaxation", "iqn_columns", "fluid_residual", "structure_residual", "fluid_reused",
    "structure_newton_iterations", "structure_newton_residual", "structure_newton_update",
]
TIMING_COLUMNS = [
    "fluid_seconds", "structure_seconds", "fluid_assembly_seconds", "fluid_solve_seconds",
    "read_seconds", "write_seconds", "iteration_seconds", "elapsed_seconds", "note",
]


@dataclass
class StepsRecord:
    """What one iteration's fluid and structure steps gave beside the proposal."""

    fluid_seconds: float
    fluid: FluidResult
    structure_seconds: float
    structure_scalars: dict


def row_columns() -> list[str]:
    """The columns of every history row: the fixed ones, the effects', the timings, the note last."""
    return HISTORY_COLUMNS + physics.history_columns() + TIMING_COLUMNS


def columns(case: Case) -> list[str]:
    """history.csv's columns: a row's, the probes before the note."""
    probes = []
    for name, probe in case.probes.items():
        probes += probe_columns(name, probe.field)
    return row_columns()[:-1] + probes + ["note"]


def max_norm(u: np.ndarray) -> float:
    """The largest nodal displacement magnitude."""
    pairs = fields.split_vector(u)
    return float(np.max(np.hypot(pairs[:, 0], pairs[:, 1])))


def total_force(fscal: dict, holes: int) -> tuple[float | None, float | None]:
    """The fluid's force on every body of the scene (the structure and its `holes` holes) from a
    fluid step's scalars: the drag and lift a benchmark such as FSI1 reports, per iteration."""
    keys = [(p.FORCE_X, p.FORCE_Y)] + [p.hole_force(i) for i in range(holes)]
    present = [(fscal[kx], fscal[ky]) for kx, ky in keys if kx in fscal and ky in fscal]
    if not present:
        return None, None
    return sum(f[0] for f in present), sum(f[1] for f in present)


def fluid_columns(fscal: dict, holes: int) -> dict:
    """The history columns that come from a fluid step's scalars (of a scene with `holes` holes)."""
    return {
        "v_structure_l2": fscal.get(p.V_STRUCTURE_L2),
        **dict(zip(("drag", "lift"), total_force(fscal, holes))),
        "chi_area": fscal.get(p.CHI_AREA),
        "fluid_residual": fscal.get(p.RESIDUAL),
        "fluid_assembly_seconds": fscal.get(p.SECONDS + "assembly"),
        "fluid_solve_seconds": fscal.get(p.SECONDS + "solve"),
        "fluid_reused": bool(fscal.get(p.REUSED, 0)),
    }


def structure_columns(sscal: dict) -> dict:
    """The history columns of a structure step's Newton iterations (St. Venant-Kirchhoff)."""
    return newton_columns(structure_steps(sscal), "structure_newton")


def iteration_row(it: Iterate, holes: int) -> dict:
    """The history row of an iteration; its timings are filled once the iteration is written."""
    r: StepsRecord = it.record
    return {
        "iteration": it.iteration,
        "displacement_change": it.change,
        "convergence_measure": it.measure,
        "max_displacement": max_norm(it.next),
        **fluid_columns(r.fluid.scalars, holes),
        "relaxation": it.info.get("relaxation"),
        "iqn_columns": it.info.get("iqn_columns"),
        "structure_residual": r.structure_scalars.get(p.RESIDUAL),
        **structure_columns(r.structure_scalars),
        **physics.history(r.fluid.scalars, r.structure_scalars),
        "fluid_seconds": round(r.fluid_seconds, 4),
        "structure_seconds": round(r.structure_seconds, 4),
        "read_seconds": None,
        "write_seconds": None,
        "iteration_seconds": None,
        "elapsed_seconds": None,
        "note": "",
    }


def probe_values(case: Case, state: RunState) -> dict:
    """Probe values of the current state: fluid ones as FreeFEM evaluated them, displacements by
    interpolating the current iterate on the structure mesh."""
    out = {}
    scalars = state.scalars
    for i, (name, probe) in enumerate(case.probes.items()):
        key = p.probe(i)
        if probe.field == "pressure":
            value = scalars.get(key)
        elif probe.field == "velocity":
            value = [scalars.get(name) for name in p.probe_velocity(i)]
            value = None if value[0] is None else value
        else:
            u, g = state.u, state.geometry
            value = None if u is None else geometry_checks.interpolate(
                g.structure_mesh, g.vertex_displacement(u), probe.point).tolist()
        out[name] = {"field": probe.field, "point": list(probe.point), "value": value}
    return out


def probe_row(row: dict, probes: dict) -> None:
    """The probe values (probe_values) into a history row's probe columns."""
    for name, pv in probes.items():
        if pv["field"] == "pressure":
            row[f"probe_{name}"] = pv["value"]
        else:
            row[f"probe_{name}_x"], row[f"probe_{name}_y"] = pv["value"] if pv["value"] else (None, None)


def time_row(row: dict, timer: Timer, t_start: float, before: dict) -> None:
    """An iteration's seconds, from the timer's totals when it began (`before`)."""
    now = timer.snapshot()
    delta = {k: v - before.get(k, 0.0) for k, v in now.items()}
    row["read_seconds"] = round(delta.get("read_fields", 0.0), 4)
    row["write_seconds"] = round(sum(delta.get(k, 0.0) for k in ("write_fields", "write_vtk", "write_checkpoint")), 4)
    row["iteration_seconds"] = round(time.perf_counter() - t_start, 4)
    row["elapsed_seconds"] = round(timer.elapsed(), 4)


def timings(timer: Timer, inside: dict[str, float]) -> dict:
    """Seconds by category; `unaccounted` is the wall time no timer saw (a few per cent at most)."""
    t = timer.snapshot()
    wall = timer.elapsed()
    freefem_steps = {k.removeprefix("freefem_"): v for k, v in t.items() if k.startswith("freefem_")}
    measured = sum(t.values())
    inner_times = {k: round(v, 4) for k, v in sorted(inside.items())}
    for step in ("fluid", "structure"):
        if step in freefem_steps:
            inner = sum(v for k, v in inside.items() if k.startswith(step + "_"))
            inner_times[f"{step}_startup_and_io"] = round(max(freefem_steps[step] - inner, 0.0), 4)
    return {
        "wall": round(wall, 4),
        "render": round(t.get("render", 0.0), 4),
        "freefem": {"total": round(sum(freefem_steps.values()), 4),
                    **{k: round(v, 4) for k, v in freefem_steps.items()},
                    "inside": inner_times},
        "read_fields": round(t.get("read_fields", 0.0), 4),
        "write_fields": round(t.get("write_fields", 0.0) + t.get("write_checkpoint", 0.0), 4),
        "write_outputs": round(t.get("write_vtk", 0.0) + t.get("write_tables", 0.0), 4),
        "pictures": round(t.get("pictures", 0.0), 4),
        "python_coupling": round(t.get("coupling", 0.0), 4),
        "unaccounted": round(wall - measured, 4),
    }
