"""Cross-checks of a validated case: what concerns several tables, and what FreeFEM would
otherwise find only while meshing or solving (formulas that are not finite where they apply,
names that collide in the outputs)."""

from __future__ import annotations

import difflib
import math
from pathlib import Path

from .. import formula as formula_mod
from .. import physics
from ..errors import CaseError
from .schema import Case
from .shapes import boxes_meet, circle_meets_box, point_in_polygon, side_points
from .types import SIDES


def _meshfiles():
    """meshfiles imports numpy and meshio: only cases with a mesh file pay for them."""
    from .. import meshfiles

    return meshfiles


RESERVED_NAMES = ("structure",)  # keys of summary.json's forces beside the holes' names


MIN_FEATURE = 1e-4  # a hole smaller than this fraction of the fluid box is a mesher failure, not a scene

# lambda/mu of the structure: the structure solve's relative residual grows as about 2e-14 (P1)
# and 1e-13 (P2) times lambda/mu (docs/physics.md), so 1e4 keeps it ten times below
# run.residual_warning; nu = 0.499 (lambda/mu = 499, cases/hard/near_incompressible.toml) stays in
MAX_LAME_RATIO = 1e4


def _check_boundaries(case: Case) -> None:
    names = case.geometry.fluid.boundary_names()
    what, whats = (("side of the fluid box", "sides of the fluid box") if case.geometry.fluid.mesh_file is None
                   else ("boundary of the fluid mesh", "boundaries of the fluid mesh"))
    for key in case.fluid.boundary:
        if key not in names:
            close = difflib.get_close_matches(key, list(names), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else f" (the {whats}: {', '.join(names)})"
            raise CaseError(f"fluid.boundary.{key}", f"not a {what}{hint}")
    missing = [n for n in names if n not in case.fluid.boundary]
    if missing:
        raise CaseError("fluid.boundary", f"every {what} needs a condition (missing: {', '.join(missing)})")
    if case.geometry.fluid.mesh_file is not None:
        if case.geometry.holes:
            raise CaseError("geometry.holes", "holes are cut from the built-in box; draw them in the fluid mesh file instead")
        if case.geometry.fluid.refinement is not None:
            raise CaseError("geometry.fluid.refinement", "refine the fluid mesh file itself (the band is for the built-in box)")
    files = [k for k, part in (("fluid", case.geometry.fluid), ("structure", case.geometry.structure))
             if part is not None and part.mesh_file is not None]
    if case.geometry.splits and files:
        # fsi knows no curve of a mesh file's boundary to put the new vertices on
        raise CaseError("geometry.splits", f"a mesh read from a file (geometry.{files[0]}.mesh_file) is not split; "
                                           "refine the file itself")


def _check_effects(case: Case) -> None:
    _check_boundaries(case)
    physics.check(case)
    if case.has_structure and case.structure.rigid:
        init = case.coupling.initial_displacement if case.coupling else None
        if init is not None and not (init.x.is_zero and init.y.is_zero):
            raise CaseError("coupling.initial_displacement", "a rigid structure does not move: leave it at 0")
    for name, probe in case.probes.items():
        x0, x1, y0, y1 = (case.geometry.structure if probe.field == "displacement" and case.has_structure
                          else case.geometry.fluid).bounds
        if probe.field == "displacement" and not case.elastic:
            raise CaseError(f"probes.{name}.field", "a displacement probe needs an elastic structure")
        px, py = probe.point
        tol = 1e-9 * max(x1 - x0, y1 - y0)
        if not (x0 - tol <= px <= x1 + tol and y0 - tol <= py <= y1 + tol):
            where = "the structure" if probe.field == "displacement" else "the fluid box"
            raise CaseError(f"probes.{name}.point", f"({px:g}, {py:g}) is outside {where}")


def _clamped_inside(case: Case, hole) -> bool:
    """True when a rectangle on a conforming mesh, which cuts the part inside the hole away, has a
    clamped side with both ends inside the hole. Under the other indicators the structure mesh
    is the whole rectangle: the part inside the hole would be elastic inside a rigid body."""
    sb = case.geometry.structure
    if not physics.follows_structure(case) or sb.shape != "rectangle" or sb.mesh_file is not None:
        return False
    if hole.shape == "circle":
        r = hole.radius * (1 + 1e-9)
        inside = lambda pt: math.dist(pt, hole.center) <= r  # noqa: E731
    else:
        inside = lambda pt: point_in_polygon(pt, hole.points)  # noqa: E731
    return any(all(inside(pt) for pt in side_points(sb, side)) for side in sb.clamped if side in SIDES)


def _check_holes(case: Case) -> None:
    fx0, fx1, fy0, fy1 = case.geometry.fluid.bounds
    names = set()
    for i, hole in enumerate(case.geometry.holes):
        key = f"geometry.holes.{i}"
        if hole.name in names:
            raise CaseError(f"{key}.name", f"{hole.name!r} is used twice")
        names.add(hole.name)
        hx0, hx1, hy0, hy1 = hole.bounds
        smallest = MIN_FEATURE * min(fx1 - fx0, fy1 - fy0)
        if max(hx1 - hx0, hy1 - hy0) < smallest:
            what = "radius" if hole.shape == "circle" else "points"
            raise CaseError(f"{key}.{what}", f"the hole is smaller than {MIN_FEATURE:g} of the fluid box "
                                             f"({smallest:g} m): FreeFEM's mesher cannot grade to it")
        if hx0 <= fx0 or hx1 >= fx1 or hy0 <= fy0 or hy1 >= fy1:
            raise CaseError(key, "the hole must lie strictly inside the fluid box")
        if hole.shape == "circle" and hole.mesh_size > hole.radius:
            raise CaseError(f"{key}.mesh_size", f"{hole.mesh_size:g} is larger than the radius {hole.radius:g}")
        for other in case.geometry.holes[:i]:
            if hole.shape == other.shape == "circle":
                meet = math.dist(hole.center, other.center) <= hole.radius + other.radius
            else:  # polygons: their bounding boxes may not meet
                meet = boxes_meet(hole.bounds, other.bounds)
            if meet:
                raise CaseError(key, f"the hole overlaps hole {other.name!r}")
        if case.has_structure:
            sb = case.geometry.structure.bounds
            meets = (circle_meets_box(*hole.center, hole.radius, sb) if hole.shape == "circle"
                     else boxes_meet(hole.bounds, sb))
            # a flap fixed to a rigid cylinder: the structure may reach into the hole with its clamped side
            if meets and not _clamped_inside(case, hole):
                if physics.follows_structure(case):
                    raise CaseError(key, f"hole {hole.name!r} overlaps the structure (only a clamped side may lie "
                                         "inside a hole: the conforming mesh cuts that part away)")
                raise CaseError(key, f"hole {hole.name!r} overlaps geometry.structure: where the fluid mesh does not "
                                     "follow the structure, the part inside the hole would be elastic "
                                     "inside a rigid body; leave effects.indicator out (or \"conforming\"), which "
                                     "cuts it away, or move the structure out of the hole")
        for name, probe in case.probes.items():
            if probe.field != "displacement" and hole.contains(probe.point):
                raise CaseError(f"probes.{name}.point", f"is inside hole {hole.name!r}")


def _check_incompressibility(case: Case) -> None:
    lam, mu = case.structure.lame()
    if lam / mu > MAX_LAME_RATIO:
        nu_max = MAX_LAME_RATIO / (2 * (MAX_LAME_RATIO + 1))
        raise CaseError("structure.poisson_ratio",
                        f"{case.structure.poisson_ratio!r} is too close to 0.5: lambda/mu = {lam / mu:.3g}, above "
                        f"{MAX_LAME_RATIO:g} (nu <= {nu_max:.6g} in plane strain); the displacement-only structure "
                        f"solve loses the digits of lambda/mu and its answer is wrong (near-incompressible solids "
                        f"need a mixed element fsi does not have; plane_stress is not limited)")


def _check_sides(case: Case, tol: float) -> None:
    """The structure leaves the fluid a way through, and holds no inflow still. Nearer than one
    fluid mesh size counts as touching: the penalized triangles (chi) reach that far."""
    fx0, fx1, fy0, fy1 = case.geometry.fluid.bounds
    sx0, sx1, sy0, sy1 = case.geometry.structure.bounds
    reach = max(case.geometry.fluid.mesh_size, tol)
    if case.geometry.fluid.mesh_file is None:
        gaps = {"left": sx0 - fx0, "right": fx1 - sx1, "bottom": sy0 - fy0, "top": fy1 - sy1}
        near = [side for side, gap in gaps.items() if gap < reach]
        for a, b in (("left", "right"), ("bottom", "top")):
            if a in near and b in near:
                raise CaseError("geometry.structure", f"the structure reaches from the {a} side of the fluid box to "
                                                      f"within one fluid mesh size ({reach:g}) of the {b} side: it "
                                                      "cuts the fluid in two (or fills the box)")
    else:
        near = []
        for name, bc in case.fluid.boundary.items():
            if bc.type == "velocity" and not (bc.x.is_zero and bc.y.is_zero):
                pts = _boundary_samples(case, name)
                if any(sx0 - reach < x < sx1 + reach and sy0 - reach < y < sy1 + reach for x, y in pts):
                    near.append(name)
    for side in near:
        bc = case.fluid.boundary.get(side)
        if bc is not None and bc.type == "velocity" and not (bc.x.is_zero and bc.y.is_zero):
            raise CaseError("geometry.structure", f"the structure covers or comes within one fluid mesh size "
                                                  f"({reach:g}) of the {side} boundary, where fluid.boundary.{side} "
                                                  "sets a velocity: the penalization would hold the fluid still "
                                                  "there against it (move the structure inside)")


def check_case(case: Case) -> None:
    _check_effects(case)
    _check_holes(case)
    _check_names(case)
    _check_formulas(case)
    if not case.has_structure:
        return
    if case.elastic:
        _check_incompressibility(case)
    fx0, fx1, fy0, fy1 = case.geometry.fluid.bounds
    sx0, sx1, sy0, sy1 = case.geometry.structure.bounds
    tol = 1e-9 * max(abs(fx1 - fx0), abs(fy1 - fy0))
    if sx0 < fx0 - tol or sx1 > fx1 + tol or sy0 < fy0 - tol or sy1 > fy1 + tol:
        raise CaseError(
            "geometry.structure",
            f"the structure [{sx0:g},{sx1:g}]x[{sy0:g},{sy1:g}] is not inside the fluid box "
            f"[{fx0:g},{fx1:g}]x[{fy0:g},{fy1:g}]",
        )
    for key, box in (("geometry.fluid", case.geometry.fluid), ("geometry.structure", case.geometry.structure)):
        if box is not None and box.mesh_size > min(box.size):
            raise CaseError(f"{key}.mesh_size", f"{box.mesh_size:g} is larger than the box's smaller side {min(box.size):g}")
    _check_sides(case, tol)
    sb = case.geometry.structure
    band = case.geometry.fluid.refinement
    if band is not None:
        m = band.margin
        if sx0 - m <= fx0 + tol or sx1 + m >= fx1 - tol or sy0 - m <= fy0 + tol or sy1 + m >= fy1 - tol:
            raise CaseError("geometry.fluid.refinement.margin",
                            f"the band of {m:g} around the structure must lie strictly inside the fluid box")
        for hole in case.geometry.holes:
            if circle_meets_box(*hole.center, hole.radius, (sx0 - m, sx1 + m, sy0 - m, sy1 + m)):
                raise CaseError("geometry.fluid.refinement.margin", f"the band meets hole {hole.name!r}")
    for key in ("clamped", "rollers"):
        sides = getattr(sb, key)
        if len(set(sides)) != len(sides):
            raise CaseError(f"geometry.structure.{key}", "a side is listed twice")
    both = set(sb.clamped) & set(sb.rollers)
    if both:
        raise CaseError("geometry.structure.rollers", f"{', '.join(sorted(both))} is clamped already")


def _check_names(case: Case) -> None:
    """Names the user chose become columns and keys of the outputs: each must be unique there."""
    for i, hole in enumerate(case.geometry.holes):
        if hole.name in RESERVED_NAMES:
            raise CaseError(f"geometry.holes.{i}.name", f"{hole.name!r} is reserved (the forces on the structure)")
    known = quantity_names(case)
    for name in case.case.references:
        if name not in known:
            close = difflib.get_close_matches(name, known, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else f" (known: {', '.join(known)})"
            raise CaseError(f"case.references.{name[:64]}", f"not a quantity of this case{hint}")
    seen: dict[str, str] = {}
    for name, probe in case.probes.items():
        for column in probe_columns(name, probe.field):
            if column in seen:
                raise CaseError(f"probes.{name}", f"its column {column!r} is also a column of probe {seen[column]!r}")
            seen[column] = name


def quantity_names(case: Case) -> list[str]:
    """The quantities a study reports for this case (study.quantities computes them)."""
    names = ["max_displacement", "v_structure_l2", "drag", "lift"]
    bodies = (["structure"] if case.has_structure else []) + [h.name for h in case.geometry.holes]
    names += [f"{b}_{f}" for b in bodies for f in ("drag", "lift")]
    for name, probe in case.probes.items():
        names += probe_columns(name, probe.field)
    return names


def probe_columns(name: str, field: str) -> list[str]:
    """The history and study columns of a probe."""
    return [f"probe_{name}"] if field == "pressure" else [f"probe_{name}_x", f"probe_{name}_y"]


def _side_samples(points: list[tuple[float, float]], segments: int) -> list[tuple[float, float]]:
    """Points along a polyline: its vertices and the midpoints FreeFEM's P2/P1b nodes sit on, twice over."""
    n = min(max(4 * segments, 8), 20_000)
    out = []
    for a, b in zip(points, points[1:]):
        out += [(a[0] + (b[0] - a[0]) * t / n, a[1] + (b[1] - a[1]) * t / n) for t in range(n + 1)]
    return out


def _boundary_samples(case: Case, name: str) -> list[tuple[float, float]]:
    fb = case.geometry.fluid
    if fb.mesh_file is not None:
        named = _meshfiles().load(Path(fb.mesh_file))
        mesh, label = named.mesh, named.boundaries[name]
        ends = mesh.edges[mesh.edge_labels == label]
        mids = mesh.points[ends].mean(axis=1)
        return [tuple(p) for p in mesh.points[ends.ravel()]] + [tuple(p) for p in mids]
    nx, ny = fb.segments()
    return _side_samples(side_points(fb, name), nx if name in ("bottom", "top") else ny)


MAX_POLYGON_SAMPLES = 40_000


def _polygon_samples(edges) -> list[tuple[float, float]]:
    """Points along a polygon's edges, each edge by its own segments (four points per segment),
    the total bounded: sampling every edge as finely as the longest one needs made a polygon of
    many short edges and one long one cost a formula evaluation per point, times the edges."""
    total = sum(n for _, _, n in edges)
    out = []
    for a, b, n in edges:
        k = max(2, min(4 * n, MAX_POLYGON_SAMPLES * n // total))
        out += [(a[0] + (b[0] - a[0]) * t / k, a[1] + (b[1] - a[1]) * t / k) for t in range(k)]
    return out


def _hole_samples(hole) -> list[tuple[float, float]]:
    if hole.shape == "polygon":
        return _polygon_samples(hole.edges())
    n = min(4 * hole.segments(), 20_000)
    (cx, cy), r = hole.center, hole.radius
    return [(cx + r * math.cos(2 * math.pi * t / n), cy + r * math.sin(2 * math.pi * t / n)) for t in range(n)]


def _structure_samples(case: Case) -> list[tuple[float, float]]:
    sb = case.geometry.structure
    if sb.mesh_file is not None:
        return [tuple(p) for p in _meshfiles().load(Path(sb.mesh_file)).mesh.points]
    x0, x1, y0, y1 = sb.bounds
    nx, ny = (min(2 * n, 400) for n in sb.divisions())
    xs = [x0 + (x1 - x0) * i / nx for i in range(nx + 1)]
    ys = [y0 + (y1 - y0) * j / ny for j in range(ny + 1)]
    if sb.shape == "polygon":
        inside = _grid_in_polygon(xs, ys, sb.points)
        return [(x, y) for i, x in enumerate(xs) for j, y in enumerate(ys) if inside[j][i]] + list(sb.points)
    return [(x, y) for x in xs for y in ys]


def _grid_in_polygon(xs, ys, pts) -> list[list[bool]]:
    """point_in_polygon over a grid, a row at a time: each row crosses the polygon's edges once
    (O(rows x edges)), where a test per point took O(points x edges)."""
    import numpy as np

    p = np.asarray(pts, dtype=float)
    ax, ay = p[:, 0], p[:, 1]
    bx, by = np.roll(ax, -1), np.roll(ay, -1)
    gx = np.asarray(xs, dtype=float)
    rows = []
    for y in ys:
        s = (ay > y) != (by > y)
        cross = np.sort(ax[s] + (y - ay[s]) * (bx[s] - ax[s]) / (by[s] - ay[s]))
        # point_in_polygon toggles at each crossing to the right of the point
        rows.append(((len(cross) - np.searchsorted(cross, gx, side="right")) % 2 == 1).tolist())
    return rows


def _not_finite(key: str, formula, at) -> CaseError:
    return CaseError(key, f"{formula.source!r} is not finite (or beyond ±{formula_mod.MAX_MAGNITUDE:g}) "
                          f"at ({at[0]:g}, {at[1]:g})")


def _check_formulas(case: Case) -> None:
    """Every formula is finite where FreeFEM evaluates it: a 0/0 or log(0) there would become NaN
    in the solution, found only after the solve, if at all."""
    def check(key: str, formula, points) -> None:
        bad = formula.first_bad_point(points)
        if bad is not None:
            raise _not_finite(key, formula, bad)

    for side, bc in case.fluid.boundary.items():
        if bc.type == "velocity":
            points = _boundary_samples(case, side)
            check(f"fluid.boundary.{side}.x", bc.x, points)
            check(f"fluid.boundary.{side}.y", bc.y, points)
    for i, hole in enumerate(case.geometry.holes):
        if hole.velocity is not None:
            points = _hole_samples(hole)
            check(f"geometry.holes.{i}.velocity.x", hole.velocity.x, points)
            check(f"geometry.holes.{i}.velocity.y", hole.velocity.y, points)
    init = case.coupling.initial_displacement if case.coupling and case.has_structure else None
    if init is not None and not (init.x.is_zero and init.y.is_zero):
        points = _structure_samples(case)
        fx0, fx1, fy0, fy1 = case.geometry.fluid.bounds
        reach = math.hypot(fx1 - fx0, fy1 - fy0)
        for comp, formula in (("x", init.x), ("y", init.y)):
            key = f"coupling.initial_displacement.{comp}"
            values = [formula.value_at(x, y) for x, y in points]  # once: structure grids can be large
            bad = next((pt for pt, v in zip(points, values) if v is None or abs(v) > formula_mod.MAX_MAGNITUDE), None)
            if bad is not None:
                raise _not_finite(key, formula, bad)
            largest = max(abs(v) for v in values)
            if largest > reach:
                raise CaseError(key, f"reaches {largest:.3g} m, more than the fluid box's "
                                     f"diagonal {reach:.3g} m: the structure would leave D")
