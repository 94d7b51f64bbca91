"""Is the answer the one the user asked for? Checks measured after a run, each with its figure,
its thresholds and a verdict: pass, warn or fail.

A failed check means the numbers answer a different problem than the case states (a linear
law where the structure rotates, P1 triangles that lock in bending, a penalization too weak
to hold the fluid out, a load that is not the fluid's force...): the run then ends with the
status `converged_invalid`, never a plain "converged". A check that does not apply (no fluid
solved, a rigid structure) is not reported, so it can never give a false alarm.

The checks read an Outcome: the validated case, the plan and what the run ended with. The
effects add their own (physics.Effect.validity). Thresholds and their measurements:
docs/accuracy.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

from . import physics, protocol
from .verdicts import FAIL, Check, judge

if TYPE_CHECKING:  # numpy loads only where a run's fields are measured: `fsi check` judges without it
    import numpy as np

@dataclass
class Outcome:
    """What the checks read: the case and plan, and the run's end (any of it may be missing)."""

    case: object
    plan: object
    fluid_scalars: dict
    structure_points: np.ndarray | None = None     # (n, 2) vertices of the reference structure
    structure_triangles: np.ndarray | None = None  # (m, 3)
    vertex_displacement: np.ndarray | None = None  # (n, 2)
    force_balance: dict | None = None
    relative_change: float | None = None           # the last iteration's |u^k - u^(k+1)| / |u^(k+1)|
    structure_scalars: dict | None = None          # the last structure step's


# ------------------------------------------------------------------ measures (pure)
def action_reaction(scalars: dict, dimension: int = 2) -> dict | None:
    """Action and reaction: the fluid's force on the structure, (1/eps) int chi v, against the load
    the structure step applied and what its supports took, component by component. A structure
    load that loses the flap's drag shows here as a mismatch (the check Turek-Hron's FSI1 needed)."""
    p = protocol
    axes = ((p.FORCE_X, p.LOAD_X, p.LOAD_HELD_X), (p.FORCE_Y, p.LOAD_Y, p.LOAD_HELD_Y),
            (p.FORCE_Z, p.LOAD_Z, p.LOAD_HELD_Z))[:dimension]
    if not all(k in scalars for axis in axes for k in axis):
        return None
    f, load, held = ([float(scalars[axis[i]]) for axis in axes] for i in range(3))
    scale = max(max(abs(c) for c in f), 1e-300)
    return {"fluid_on_structure": f, "applied_to_structure": load, "held_by_supports": held,
            "relative_mismatch": max(abs(a + b - c) for a, b, c in zip(load, held, f)) / scale}


def gradients(points: np.ndarray, cells: np.ndarray, disp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per cell (triangle or tetrahedron), grad u (m, d, d) of the P1 interpolant of the vertex
    displacements, and the cells' areas or volumes."""
    import numpy as np

    if points.shape[1] == 3:
        p, d = points[cells], disp[cells]                                  # (m, 4, 3)
        jac = np.stack([p[:, i] - p[:, 0] for i in (1, 2, 3)], axis=2)    # columns: the edges from vertex 0
        du = np.stack([d[:, i] - d[:, 0] for i in (1, 2, 3)], axis=2)
        return du @ np.linalg.inv(jac), np.abs(np.linalg.det(jac)) / 6
    p = points[cells]                          # (m, 3, 2)
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    jac = np.stack([e1, e2], axis=2)           # columns: the edges; x = p0 + J xi
    det = jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0]
    d = disp[cells]
    du = np.stack([d[:, 1] - d[:, 0], d[:, 2] - d[:, 0]], axis=2)   # du/dxi, (m, 2 components, 2)
    inv = np.empty_like(jac)
    inv[:, 0, 0], inv[:, 1, 1] = jac[:, 1, 1] / det, jac[:, 0, 0] / det
    inv[:, 0, 1], inv[:, 1, 0] = -jac[:, 0, 1] / det, -jac[:, 1, 0] / det
    return du @ inv, np.abs(det) / 2


def rotations(f: np.ndarray) -> np.ndarray:
    """The angle (rad) of the rotation R of each deformation gradient's polar decomposition F = R U."""
    import numpy as np

    if f.shape[1] == 2:
        return np.abs(np.arctan2(f[:, 1, 0] - f[:, 0, 1], f[:, 0, 0] + f[:, 1, 1]))
    left, _, right = np.linalg.svd(f)
    r = left @ right
    return np.arccos(np.clip((np.trace(r, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0))


def strain_measures(points: np.ndarray, cells: np.ndarray, disp: np.ndarray) -> tuple[float, float, float]:
    """(nonlinearity, max rotation in rad, max linear strain): nonlinearity is the L2(Omega_S)
    norm of the quadratic part of the Green-Lagrange strain, (grad u)^T grad u / 2, over that of
    the linear strain: what the linear law leaves out, relative to what it keeps."""
    import numpy as np

    g, size = gradients(points, cells, disp)
    lin = 0.5 * (g + np.swapaxes(g, 1, 2))
    quad = 0.5 * np.swapaxes(g, 1, 2) @ g
    norm = lambda t: float(np.sqrt(np.sum(size * np.sum(t * t, axis=(1, 2)))))  # noqa: E731
    rotation = rotations(g + np.eye(g.shape[1]))
    strain = np.sqrt(np.sum(lin * lin, axis=(1, 2)))
    lin_norm = norm(lin)
    return (norm(quad) / lin_norm if lin_norm > 0 else 0.0), float(rotation.max(initial=0.0)), float(strain.max(initial=0.0))


# ------------------------------------------------------------------ the checks
# linear law: one St. Venant-Kirchhoff Newton step from the linear solution, per component, against
# that component of the displacement
NONLINEAR_WARN, NONLINEAR_FAIL = 5e-3, 1e-2
# a component smaller than this fraction of the largest is not judged: its digits are noise
COMPONENT_FLOOR = 1e-3
# P1 triangles in bending: length / thickness of the structure
SLENDER_FAIL = 10.0
# the load on the structure against the fluid's force on it, relative to all the structure's load
BALANCE_WARN, BALANCE_FAIL = 5e-3, 2e-2
# epsilon mu / h^2 at the structure: the penalization must dominate viscosity at the mesh scale
EPSILON_WARN, EPSILON_FAIL = 1e-2, 1e-1
# the last coupling change, relative to the displacement
COUPLING_WARN, COUPLING_FAIL = 1e-3, 1e-2


def _elastic_solved(o: Outcome) -> bool:
    return o.case.elastic and o.plan.structure_solve and o.vertex_displacement is not None


def linear_law_error(step: tuple[float, ...], disp: np.ndarray) -> tuple[float, str]:
    """(the largest relative change one St. Venant-Kirchhoff step makes to a displacement
    component, that component): components below COMPONENT_FLOOR of the largest are not judged."""
    import numpy as np

    size = np.abs(disp).max(axis=0) if len(disp) else np.zeros(len(step))
    floor = COMPONENT_FLOOR * float(size.max(initial=0.0))
    judged = [(s / m, c) for s, m, c in zip(step, size, "xyz") if m > floor and m > 0]
    return max(judged, default=(0.0, "x"))


def small_strain(o: Outcome) -> Check | None:
    sc = o.structure_scalars or {}
    if not _elastic_solved(o) or o.case.structure.law != "linear" or protocol.SVK_STEP_X not in sc:
        return None
    names = (protocol.SVK_STEP_X, protocol.SVK_STEP_Y, protocol.SVK_STEP_Z)[:o.vertex_displacement.shape[1]]
    figure, comp = linear_law_error(tuple(sc[n] for n in names), o.vertex_displacement)
    _, rotation, strain = strain_measures(o.structure_points, o.structure_triangles, o.vertex_displacement)
    return judge("small_strain", figure, NONLINEAR_WARN, NONLINEAR_FAIL,
                 f"large displacements would change u{comp} by {100 * figure:.2g}% (rotation up to {rotation:.2g} rad, "
                 f"strain up to {strain:.2g}); above {100 * NONLINEAR_FAIL:g}% the linear law is not the answer: "
                 'structure.law = "saint_venant_kirchhoff" (or leave it out)')


def bending_locking(o: Outcome) -> Check | None:
    c = o.case
    if not c.elastic or not o.plan.structure_solve or c.structure.element != "P1":
        return None
    sb = c.geometry.structure
    if sb.shape not in ("rectangle", "box", "cylinder") or getattr(sb, "mesh_file", None) is not None:
        return None
    length, thickness = sb.proportions() if hasattr(sb, "proportions") else (max(sb.size), min(sb.size))
    across = thickness / sb.mesh_size
    slender = length / thickness
    cells = "tetrahedra" if getattr(c, "dimension", 2) == 3 else "triangles"
    return judge("bending_locking", slender, None, SLENDER_FAIL,
                 f"P1 {cells} on a structure {slender:.3g} times longer than thick ({across:.2g} {cells} "
                 f"through it) lock in bending; above {SLENDER_FAIL:g} set structure.element = \"P2\" (or leave it out)")


def force_balance(o: Outcome) -> Check | None:
    c, b = o.case, o.force_balance
    if b is None or not _elastic_solved(o) or not o.plan.fluid_solve:
        return None
    largest = max(abs(f) for f in b["fluid_on_structure"])
    mismatch = b["relative_mismatch"] * largest
    three_d = getattr(c, "dimension", 2) == 3
    size = o.fluid_scalars.get(protocol.STRUCTURE_VOLUME if three_d else protocol.STRUCTURE_AREA, 0.0)
    weight = c.structure.density * math.hypot(*c.gravity) * size if c.effects.gravity else 0.0
    total = largest + weight
    figure = mismatch / total if total > 0 else 0.0
    if three_d:  # the load is the fluid's penalization force carried over: a mismatch is a defect of fsi's
        cure = ": the structure's load lost part of the fluid's force (report it)"
    else:
        cure = "" if physics.follows_structure(c) else ': effects.indicator = "conforming" makes them agree'
    return judge("force_balance", figure, BALANCE_WARN, BALANCE_FAIL,
                 f"the load the structure feels differs from the fluid's force on it by {100 * figure:.2g}% of the "
                 f"structure's whole load" + cure)


def penalization(o: Outcome) -> Check | None:
    c = o.case
    if not c.has_structure or not o.plan.fluid_solve:
        return None
    h, mu = c.mesh_size_at_structure(), c.fluid.viscosity
    epsilon = c.epsilon() if getattr(c, "dimension", 2) == 3 else c.penalization.epsilon  # 3D keeps "auto" until asked
    figure = epsilon * mu / h**2
    return judge("penalization", figure, EPSILON_WARN, EPSILON_FAIL,
                 f"epsilon = {epsilon:.3g} is {figure:.2g} h^2/mu (h = {h:g} m at the structure); "
                 f"above {EPSILON_FAIL:g} the fluid is not held out of the structure: "
                 'leave penalization.epsilon out (or "auto")')


def coupling(o: Outcome) -> Check | None:
    if not o.plan.iterate or o.relative_change is None:
        return None
    return judge("coupling", o.relative_change, COUPLING_WARN, COUPLING_FAIL,
                 f"the last coupling iteration changed the displacement by {o.relative_change:.2g} of itself; "
                 f"above {COUPLING_FAIL:g} the fixed point is not reached: lower coupling.tolerance")


def resolution_3d(o: Outcome) -> Check | None:
    """2D's resolution check (fsi_cli/physics/indicator.py) for a 3D structure of known proportions:
    a box's thinnest side, a cylinder's length or diameter, in fluid tetrahedra. (A mesh file's
    bounding box says nothing of its thickness: not judged.)"""
    c = o.case
    if getattr(c, "dimension", 2) != 3 or not c.has_structure or not o.plan.fluid_solve:
        return None
    sb = c.geometry.structure
    if not hasattr(sb, "proportions"):
        return None
    from .physics.indicator import RESOLUTION_FAIL, RESOLUTION_WARN  # 2D's thresholds: the same P0 indicator

    thickness, h = sb.proportions()[1], c.mesh_size_at_structure()
    return judge("resolution", thickness / h, RESOLUTION_WARN, RESOLUTION_FAIL,
                 f"the structure is {thickness:g} m thick, {thickness / h:.2g} fluid mesh sizes (h = {h:g} m in its box): "
                 f"below {RESOLUTION_FAIL:g} the P0 indicator does not resolve it: a smaller geometry.structure.mesh_size "
                 "(the fluid takes it in the structure's box)", below=True)


CHECKS: list[Callable[[Outcome], Check | None]] = [small_strain, bending_locking, force_balance, penalization, coupling,
                                                    resolution_3d]


def evaluate(o: Outcome) -> list[Check]:
    from . import physics

    # the effects' own checks are of 2D's effects (fsi_cli/physics/); 3D builds none of them
    found = [check(o) for check in CHECKS] + (physics.validity(o) if getattr(o.case, "dimension", 2) == 2 else [])
    return [c for c in found if c is not None]


def failed(checks: list[Check]) -> list[Check]:
    return [c for c in checks if c.verdict == FAIL]
