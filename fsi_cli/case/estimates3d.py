"""What a 3D fluid scene will cost before it runs: tetrahedra, unknowns, memory and time of its
fluid step, and the limits. The constants are fitted to what gmsh and FreeFem++ made and took on
this machine (docs/3d.md gives the commands and the figures)."""

from __future__ import annotations

import math

from ..errors import CaseError

# tetrahedra per unit of the integral of 1 / h^3 over the fluid (gmsh's Delaunay at a target edge h)
TETRA_PER_H3 = 5.0
# a hole of area A in D, meshed at h_hole < h, adds the shell where gmsh grades from its size to
# the box's: HOLE_TETRA * A / h_hole^2 * (h_hole / h)^HOLE_EXPONENT * (1 - (h_hole / h)^2) tetrahedra
# (no grading rate fits both a fine hole in a coarse box and a gently graded one: this form
# does, fitted over size ratios 4 to 17; docs/3d.md)
HOLE_TETRA = 31.1
HOLE_EXPONENT = 0.46
# vertices per tetrahedron, and edges per vertex, of the meshes gmsh made of 3D-1Z
VERTICES_PER_TETRA = 0.24
EDGES_PER_VERTEX = 5.8
# peak memory (MiB) of the fluid step, a power of the unknowns per element (MUMPS's fill-in grows faster
# than the unknowns in 3D, and P2's rows are denser than P1b's): MB = coefficient * unknowns^exponent.
# Keyed by (element, convection): a Navier-Stokes step holds two factorizations at once (the Stokes
# matrix's, kept because every Jacobian adds that matrix, and the Jacobian's), a Stokes step one, so
# Stokes takes about half; a coupled step (the penalization and the load) costs what a fluid step does
MEMORY_MB = {("P1b", True): (4.45e-3, 1.10), ("P2", True): (4.69e-3, 1.18),
             ("P1b", False): (1.22e-3, 1.16), ("P2", False): (2.02e-3, 1.20)}
# wall time of one linear solve of the fluid step (assembly and factorization): the same form
SOLVE_SECONDS = {"P1b": (1.30e-7, 1.58), "P2": (1.50e-6, 1.45)}
# the solves of a Navier-Stokes step: the Stokes solve and Newton's steps to 1e-10 at Re = 20
NEWTON_SOLVES = 7
MAX_TETRAHEDRA = 2_000_000


def tetrahedra(case) -> int:
    box = case.geometry.fluid
    h = box.mesh_size
    volume = box.volume - sum(_inside_volume(hole, box) for hole in case.geometry.holes)
    n = TETRA_PER_H3 * volume / h**3
    if getattr(case, "has_structure", False):
        n += _refined(case)
    for hole in case.geometry.holes:
        ratio = hole.mesh_size / h
        if ratio < 1:
            n += HOLE_TETRA * hole_area(hole, box) / hole.mesh_size**2 * ratio**HOLE_EXPONENT * (1 - ratio**2)
    return int(math.ceil(n))


def _refined(case) -> float:
    """What the fluid's finer size in the structure's box adds (that box widened by one fine
    cell, inside D): the box at the fine size instead of the coarse one; the grading shell
    around it is left out (a few per cent on the tall building, docs/3d.md)."""
    box, hs, h = case.geometry.fluid, case.mesh_size_at_structure(), case.geometry.fluid.mesh_size
    if hs >= h or not case.fluid_flows:
        return 0.0
    sides = [min(b + hs, hi) - max(a - hs, lo) for (a, b), (lo, hi) in zip(case.geometry.structure.extent(), box.bounds)]
    return TETRA_PER_H3 * math.prod(sides) * (1 / hs**3 - 1 / h**3)


def structure_tetrahedra(case) -> int:
    sb = case.geometry.structure
    if sb.shape == "mesh":  # the file's own
        return len(sb.mesh().tetrahedra)
    return int(math.ceil(TETRA_PER_H3 * sb.volume() / sb.mesh_size**3))


def _inside_volume(hole, box) -> float:
    return hole.volume() if hole.shape != "cylinder" else math.pi * hole.radius**2 * min(hole.length, _span(hole, box))


def _span(hole, box) -> float:
    along = hole.along
    return hole.length if along is None else box.size[along]


def hole_area(hole, box) -> float:
    """The area of a hole's surface inside D (a spanning cylinder's ends are on the walls)."""
    if hole.shape == "cylinder":
        from .geometry3d import spans

        if spans(hole, box) is not None:
            return 2 * math.pi * hole.radius * box.size[hole.along]
    return hole.area()


def estimate(case) -> dict:
    tets = tetrahedra(case)
    vertices = VERTICES_PER_TETRA * tets
    if case.fluid.element == "P2":  # a node per vertex and per edge
        velocity_nodes = vertices * (1 + EDGES_PER_VERTEX)
    else:  # P1b: a bubble per tetrahedron
        velocity_nodes = vertices + tets
    unknowns = int(3 * velocity_nodes + vertices)
    solves = NEWTON_SOLVES if case.effects.convection else 1
    (mc, me) = MEMORY_MB[case.fluid.element, bool(case.effects.convection)]
    sc, se = SOLVE_SECONDS[case.fluid.element]
    return {
        "dimension": 3,
        **({"structure_tetrahedra": structure_tetrahedra(case)} if getattr(case, "has_structure", False) else {}),
        "fluid_tetrahedra": tets,
        "fluid_unknowns": unknowns,
        "memory_mb": round(mc * unknowns**me),
        "seconds": solves * sc * unknowns**se,
    }


def check_size(case, force: bool, machine_mb: float) -> None:
    est = estimate(case)
    n = est["fluid_tetrahedra"]
    if n > MAX_TETRAHEDRA and not force:
        raise CaseError("geometry.fluid.mesh_size", f"about {n:,} tetrahedra, about {est['memory_mb'] / 1024:.0f} GB "
                                                    f"(limit {MAX_TETRAHEDRA:,} tetrahedra); use --force to run it anyway")
    if est["memory_mb"] > machine_mb:
        raise CaseError("geometry.fluid.mesh_size", f"about {n:,} tetrahedra need about {est['memory_mb'] / 1024:,.1f} GB, "
                                                    f"more than this machine's {machine_mb / 1024:.0f} GB")
