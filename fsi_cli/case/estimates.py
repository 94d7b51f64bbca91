"""What a case will cost before it runs: triangles, unknowns, memory; and the limits."""

from __future__ import annotations

import math
import os

from ..errors import CaseError
from .schema import Case


MAX_TRIANGLES = 2_000_000


MAX_BORDER_SEGMENTS = 200_000  # boundary points FreeFEM's mesher is handed for one border


# Peak memory of one fluid step (FreeFem++ 4.9 with MUMPS and OpenBLAS, huge pages as fsi sets
# them, measured on the tall building: 172 MB at 61 082 unknowns, 595 MB at 240 682): about
# 28 MB plus 2.35 kB per unknown.
MEMORY_BASE_MB = 28.0


MEMORY_PER_UNKNOWN_MB = 2.35e-3


def _triangles(area: float, h: float) -> float:
    # an unstructured Delaunay mesh of equilateral-ish triangles of side h
    return area / (math.sqrt(3) / 4 * h * h)


def _fluid_triangles(case: Case) -> float:
    """Every size in the case counts: the box's, the band's and the holes' (a hole meshed
    a million times finer than the box is a million boundary points)."""
    fb = case.geometry.fluid
    if fb.mesh_file is not None:
        return float(fb.estimated_triangles())
    total = _triangles(fb.size[0] * fb.size[1], fb.mesh_size)
    band = case.geometry.fluid.refinement
    if band is not None and case.has_structure:
        sb, m = case.geometry.structure, band.margin
        area = (math.pi * (sb.radius + m) ** 2 if sb.shape == "circle"
                else (sb.size[0] + 2 * m) * (sb.size[1] + 2 * m))
        total += max(0.0, _triangles(area, band.mesh_size) - _triangles(area, fb.mesh_size))
    for hole, (_, segments) in zip(case.geometry.holes, _hole_borders(case)):
        total += _graded(segments, hole.mesh_size, fb.mesh_size)
    if case.has_structure and case.effects.indicator == "conforming":
        # the structure is meshed inside D at its own size, and the fluid grades away from its sides
        sb = case.geometry.structure
        total += _triangles(sb.size[0] * sb.size[1], sb.mesh_size)
        total += _graded(math.ceil(2 * (sb.size[0] + sb.size[1]) / sb.mesh_size), sb.mesh_size, fb.mesh_size)
    return total


def _graded(segments: int, fine: float, coarse: float) -> float:
    """Triangles of the layers through which the mesh grades from a border's size to the box's:
    about four per boundary segment per halving (fitted on FSI1: 6 400 estimated before, 23 914 meshed)."""
    return 4 * segments * max(1.0, math.log2(coarse / fine))


def _hole_borders(case: Case) -> list[tuple[str, int]]:
    out = []
    for i, hole in enumerate(case.geometry.holes):
        n = hole.segments() if hole.shape == "circle" else sum(k for _, _, k in hole.edges())
        out.append((f"geometry.holes.{i}.mesh_size", n))
    return out


def _borders(case: Case) -> list[tuple[str, int]]:
    """(key of the size that sets it, boundary segments) for every border FreeFEM's mesher gets."""
    fb, sb = case.geometry.fluid, case.geometry.structure
    out = [] if fb.mesh_file is not None else [("geometry.fluid.mesh_size", max(fb.segments()))]
    out += _hole_borders(case)
    if sb is not None and sb.mesh_file is None:
        n = (sb.circle_segments() if sb.shape == "circle"
             else max(sb.divisions()) if sb.shape == "rectangle"
             else max(math.ceil(math.dist(a, b) / sb.mesh_size) for a, b in zip(sb.points, sb.points[1:] + sb.points[:1])))
        out.append(("geometry.structure.mesh_size", n))
        band = fb.refinement
        if band is not None:
            out.append(("geometry.fluid.refinement.mesh_size",
                        math.ceil(2 * (sb.size[0] + sb.size[1] + 4 * band.margin) / band.mesh_size)))
    return out


def estimate(case: Case) -> dict:
    """Expected mesh sizes and memory of a case, before anything runs."""
    fluid_t = math.ceil(_fluid_triangles(case))
    structure_t = case.geometry.structure.estimated_triangles() if case.has_structure else 0
    # P1b/P1: 2 (vertices + triangles) + vertices, with about half as many vertices as triangles
    unknowns = int(3.5 * fluid_t)
    return {
        "fluid_triangles": fluid_t,
        "fluid_unknowns": unknowns,
        "structure_triangles": structure_t,
        "memory_mb": round(MEMORY_BASE_MB + MEMORY_PER_UNKNOWN_MB * unknowns),
    }


def _machine_memory_mb() -> float:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**20
    except (ValueError, OSError, AttributeError):
        return math.inf


def available_memory_mb() -> float:
    """What the kernel says new processes can have without swapping (MemAvailable), else the
    machine's memory: the budget of the points a batch runs at once here."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) / 1024
    except (OSError, ValueError, IndexError):
        pass
    return _machine_memory_mb()


def check_size(case: Case, force: bool = False) -> None:
    """Refuse meshes too fine for this machine unless forced, and meshes no machine could run
    (more boundary points than FreeFEM's mesher takes, more memory than this machine has) even so."""
    for key, segments in _borders(case):
        if segments > MAX_BORDER_SEGMENTS:
            raise CaseError(key, f"{segments:,} boundary segments on one border (limit {MAX_BORDER_SEGMENTS:,})")
    est = estimate(case)
    for key, n in (("geometry.fluid", est["fluid_triangles"]), ("geometry.structure", est["structure_triangles"])):
        if n > MAX_TRIANGLES and not force:
            mem = f", about {est['memory_mb'] / 1024:.0f} GB" if key == "geometry.fluid" else ""
            raise CaseError(
                f"{key}.mesh_size",
                f"about {n:,} triangles{mem} (limit {MAX_TRIANGLES:,} triangles); use --force to run it anyway",
            )
    if est["memory_mb"] > _machine_memory_mb():
        raise CaseError("geometry.fluid.mesh_size",
                        f"about {est['fluid_triangles']:,} triangles need about {est['memory_mb'] / 1024:,.0f} GB, "
                        f"more than this machine's {_machine_memory_mb() / 1024:.0f} GB")
