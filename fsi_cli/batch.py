"""Running many points (case, folder) at once, for sweeps and studies.

Each point runs in its own folder; a point that fails records its status and
error instead of stopping the others. Threads suffice: the work is in the
FreeFem++ child processes.
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from . import pipeline
from .case import Case
from .errors import EXIT_FREEFEM, EXIT_NOT_CONVERGED, EXIT_OK, FsiError

FINISHED = ("converged", "not_converged") + pipeline.DIVERGED
MESH_CACHE = ".meshes"  # in a sweep's or a study's folder: the mesh steps its points share


@dataclass
class Point:
    label: str
    case: Case
    folder: Path
    params: dict = field(default_factory=dict)


@dataclass
class Outcome:
    point: Point
    summary: dict
    skipped: bool = False

    @property
    def status(self) -> str:
        return self.summary.get("status", "freefem_failed")

    @property
    def exit_code(self) -> int:
        if self.status == "converged":
            return EXIT_OK
        return EXIT_FREEFEM if self.status in ("freefem_failed", "interrupted") else EXIT_NOT_CONVERGED


def finished_summary(point: Point) -> dict | None:
    """The summary of a previous run of this very point (same case), if it ran to an end."""
    try:
        summary = json.loads((point.folder / "summary.json").read_text())
        started = json.loads((point.folder / "run.json").read_text())["case"]
    except (OSError, ValueError, KeyError):
        return None
    if summary.get("status") in FINISHED and started == point.case.model_dump(mode="json"):
        return summary
    return None


def run_points(points: list[Point], *, jobs: int = 1, skip_finished: bool = False, force: bool = False,
               progress: Callable[[dict], None] | None = None, mesh_cache_dir: Path | None = None) -> list[Outcome]:
    """Run every point (in order of the list in the result), `jobs` at a time; points with the
    same mesh share one mesh step through `mesh_cache_dir`."""
    progress = progress or (lambda event: None)
    threads = 1 if jobs > 1 else None
    total = len(points)

    def one(point: Point) -> Outcome:
        if skip_finished:
            previous = finished_summary(point)
            if previous is not None:
                return Outcome(point, previous, skipped=True)
        try:
            # a point of a sweep owns its folder: rerunning it replaces what was there
            result = pipeline.run(point.case, point.folder, force=force or skip_finished, threads=threads,
                                  mesh_cache_dir=mesh_cache_dir)
            return Outcome(point, result.summary)
        except FsiError as exc:
            return Outcome(point, {"status": "freefem_failed", "converged": False, "error": str(exc).splitlines()[0],
                                   "exit_code": exc.exit_code})

    outcomes: dict[int, Outcome] = {}
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = {pool.submit(one, p): i for i, p in enumerate(points)}
        for fut in as_completed(futures):
            out = fut.result()
            outcomes[futures[fut]] = out
            progress({"event": "point", "done": len(outcomes), "total": total, "label": out.point.label,
                      "status": out.status, "converged": out.status == "converged", "skipped": out.skipped,
                      "seconds": out.summary.get("seconds")})
    return [outcomes[i] for i in range(total)]


def exit_code(outcomes: list[Outcome]) -> int:
    codes = {o.exit_code for o in outcomes}
    if EXIT_FREEFEM in codes:
        return EXIT_FREEFEM
    return EXIT_NOT_CONVERGED if EXIT_NOT_CONVERGED in codes else EXIT_OK
