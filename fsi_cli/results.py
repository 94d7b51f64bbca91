"""One layout for result tables: every CSV and report row of fsi has the varied keys first, then
RESULT_COLUMNS, taken from a run's summary by `result_row`. Numbers stay numbers, booleans are
true/false (output.write_csv), and no column mixes prose with numbers."""

from __future__ import annotations

from .errors import EXIT_FREEFEM, EXIT_INTERRUPTED, EXIT_INVALID, EXIT_IO, EXIT_NOT_CONVERGED, EXIT_OK

RESULT_COLUMNS = [
    "status", "converged", "iterations", "max_displacement", "v_structure_l2", "drag", "lift",
    "fluid_triangles", "seconds",
]
SCHEMA_VERSION = 1  # of summary.json, manifest.json, sweep.json, study.json and `fsi report --format json`

# converged, but a validity check failed (fsi_cli/validity.py): not the answer the case asks for
INVALID = "converged_invalid"


def status_exit_code(status: str, accept_invalid: bool = False) -> int:
    """The exit code a run ending with `status` gives (the codes of errors.py)."""
    if status == "converged" or (status == INVALID and accept_invalid):
        return EXIT_OK
    return {INVALID: EXIT_INVALID, "interrupted": EXIT_INTERRUPTED, "freefem_failed": EXIT_FREEFEM,
            "io_failed": EXIT_IO}.get(status, EXIT_NOT_CONVERGED)


def worst_exit_code(codes) -> int:
    """The code of a batch: an interrupt over a failure over not converged over invalid over 0."""
    order = [EXIT_INTERRUPTED, EXIT_FREEFEM, EXIT_IO, EXIT_NOT_CONVERGED, EXIT_INVALID]
    codes = set(codes)
    return next((c for c in order if c in codes), max(codes, default=0))


def total_force(summary: dict) -> tuple[float | None, float | None]:
    """Drag and lift on every body of the scene together (the structure and the holes), as
    benchmarks such as Turek & Hron's FSI1 report them; None without forces."""
    forces = (summary.get("forces") or {}).values()
    drags = [f.get("drag") for f in forces if isinstance(f, dict) and isinstance(f.get("drag"), (int, float))]
    lifts = [f.get("lift") for f in forces if isinstance(f, dict) and isinstance(f.get("lift"), (int, float))]
    return (sum(drags) if drags else None), (sum(lifts) if lifts else None)


def result_row(summary: dict) -> dict:
    drag, lift = total_force(summary)
    mesh = summary.get("mesh") or {}
    status = summary.get("status", "freefem_failed")
    return {
        "status": status,
        "converged": status == "converged",
        "iterations": summary.get("iterations"),
        "max_displacement": summary.get("max_displacement"),
        "v_structure_l2": summary.get("v_structure_l2"),
        "drag": drag,
        "lift": lift,
        "fluid_triangles": mesh.get("fluid_triangles") if isinstance(mesh, dict) else None,
        "seconds": summary.get("seconds"),
    }


class SummaryView:
    """What every result object answers from its summary: whether it converged, and its status."""

    summary: dict

    @property
    def converged(self) -> bool:
        return bool(self.summary.get("converged"))

    @property
    def status(self) -> str:
        return self.summary["status"]
