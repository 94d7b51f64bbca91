"""How many triangles the mesher adds where a finely meshed border grades to the box's size.

FreeFEM's buildmesh triangulates the boundary points first and then fills each triangle with
points whose target size is interpolated linearly between its corners' sizes: walking away
from a border of size h_f, the size grows linearly until it reaches the box's h_c at the
nearest coarse border. So along the border's normal, up to the box at distance d, the mesh has
h(s) = h_f + (h_c - h_f) s / d, and the triangles there are the integral of 1 / (k h(s)^2) over
that strip (k h^2 the area of an equilateral triangle of side h). The strip widens away from a
convex border (Steiner's formula: a closed curve's offset at s is its length plus s times its
turning), so a border is a closed polyline whose edges carry the strip's width and whose
vertices carry its turning: convex corners add a wedge, concave ones (where a flap meets a
cylinder) take the overlap away.

Pure geometry on a validated case's tables (numbers only, no numpy: fsi check stays quick)."""

from __future__ import annotations

import math

K = math.sqrt(3) / 4  # area of an equilateral triangle of unit side

ARC_PIECES = 64  # polyline pieces of a full circle; finer changes the count by far less than 1 %


def _strip(hf: float, hc: float, d: float) -> float:
    """Triangles per unit border length beyond the box's own, out to distance d (times k)."""
    if d <= 0 or hf == hc:
        return 0.0
    return d * (hc - hf) / (hf * hc * hc)


def _wedge(hf: float, hc: float, d: float) -> float:
    """Triangles per radian of turning beyond the box's own, out to distance d (times k)."""
    if d <= 0 or hf == hc:
        return 0.0
    a = (hc - hf) / d
    return (math.log(hc / hf) - 1 + hf / hc) / (a * a) - d * d / (2 * hc * hc)


def _ray_to_box(p, n, bounds) -> float:
    """Distance from p along the unit direction n to the box's boundary (p inside the box)."""
    x0, x1, y0, y1 = bounds
    best = math.inf
    for lo, hi, pc, nc in ((x0, x1, p[0], n[0]), (y0, y1, p[1], n[1])):
        if nc > 1e-12:
            best = min(best, (hi - pc) / nc)
        elif nc < -1e-12:
            best = min(best, (lo - pc) / nc)
    return max(0.0, best) if best < math.inf else 0.0


def _reach(p, n, bounds) -> float:
    """How far the mesher grades from p along the outward normal n: to the far side of the
    largest empty circle tangent there (Delaunay's triangles reach no further), and never past
    the box. The circle of centre p + R n and radius R stays inside the box."""
    x0, x1, y0, y1 = bounds
    radius = math.inf
    for gap, along in ((p[0] - x0, -n[0]), (x1 - p[0], n[0]), (p[1] - y0, -n[1]), (y1 - p[1], n[1])):
        if along > -1 + 1e-12:
            radius = min(radius, max(0.0, gap) / (1 + along))
    return min(_ray_to_box(p, n, bounds), REACH * radius)


# The empty circle's diameter would be 2 radii; the mesher's own points stop the grading a little
# sooner: 1.8 fits the meshed counts of benchmarks/estimate_accuracy.py (docs/performance.md).
REACH = 1.8


def arc(center, r: float, t0: float, t1: float, h: float) -> list[tuple[tuple[float, float], float]]:
    """The points of a counter-clockwise arc from angle t0 to t1 (excluded), each with the size
    of the edge that leaves it."""
    n = max(1, math.ceil(ARC_PIECES * (t1 - t0) / (2 * math.pi)))
    return [((center[0] + r * math.cos(t0 + (t1 - t0) * i / n), center[1] + r * math.sin(t0 + (t1 - t0) * i / n)), h)
            for i in range(n)]


def polygon(points, h: float) -> list[tuple[tuple[float, float], float]]:
    """A polygon's vertices counter-clockwise, each with the size of the edge that leaves it."""
    pts = [tuple(p) for p in points]
    area2 = sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1]))
    return [(p, h) for p in (pts if area2 > 0 else pts[::-1])]


def extra_triangles(loop: list[tuple[tuple[float, float], float]], hc: float, bounds) -> float:
    """The triangles a closed counter-clockwise border (points, each with its edge's size) adds
    to a box meshed at hc, out to the box's sides along each edge's and corner's outward normal."""
    m = len(loop)
    if m < 3:
        return 0.0
    normals, total = [], 0.0
    for i in range(m):
        (a, h), (b, _) = loop[i], loop[(i + 1) % m]
        length = math.dist(a, b)
        if length == 0:
            normals.append(None)
            continue
        n = ((b[1] - a[1]) / length, (a[0] - b[0]) / length)  # the body on the left: outward is right
        normals.append(n)
        mid = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
        total += length * _strip(h, hc, _reach(mid, n, bounds))
    for i in range(m):
        before, after = normals[i - 1], normals[i]
        if before is None or after is None:
            continue
        turn = math.atan2(before[0] * after[1] - before[1] * after[0], before[0] * after[0] + before[1] * after[1])
        bis = (before[0] + after[0], before[1] + after[1])
        norm = math.hypot(*bis)
        if norm < 1e-12:
            continue
        h = min(loop[i - 1][1], loop[i][1])
        total += turn * _wedge(h, hc, _reach(loop[i][0], (bis[0] / norm, bis[1] / norm), bounds))
    return total / K
