"""Plane geometry of the case's shapes: simple polygons, and what meets what."""

from __future__ import annotations

import bisect
import math


def simple_polygon(points) -> list[tuple[float, float]]:
    """A simple polygon's vertices, counter-clockwise; ValueError when it is not one.

    FreeFEM's mesher fails (or meshes the wrong region) on a repeated point, an edge that doubles
    back, or edges that touch, so those are refused here, with a tolerance relative to its size."""
    pts = [tuple(map(float, p)) for p in points]
    if len(pts) < 3:
        raise ValueError("a polygon needs at least 3 points")
    if len(pts) > 10_000:
        raise ValueError("a polygon of more than 10000 points")
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    size = max(max(xs) - min(xs), max(ys) - min(ys))
    area = 0.5 * sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1]))
    if size == 0 or abs(area) <= 1e-12 * size * size:
        raise ValueError("the polygon has no area")
    if area < 0:
        pts.reverse()
    n = len(pts)
    tol = 1e-9 * size
    for i in range(n):
        if math.dist(pts[i], pts[(i + 1) % n]) <= tol:
            raise ValueError(f"point {i} repeats the next point")
    for i in range(n):  # neighbours share a vertex: they may only meet there
        p, shared, q = pts[i - 1], pts[i], pts[(i + 1) % n]
        if _orient(p, shared, q) == 0 and _dot(p, shared, q) > 0:
            a, b = sorted(((i - 1) % n, i))
            raise ValueError(f"edges {a} and {b} double back on each other")
    met = first_meeting([(pts[i], pts[(i + 1) % n]) for i in range(n)],
                        [(i, (i + 1) % n) for i in range(n)], tol)
    if met is not None:
        raise ValueError(f"the polygon crosses itself or touches itself (edges {met[0]} and {met[1]})")
    return pts


def first_meeting(segments, ends, tol: float) -> tuple[int, int] | None:
    """Two segments that cross, touch or overlap (to within tol), as (i, j) with i < j, or None.
    Segments whose `ends` (ids of their end points) share an id are neighbours and may meet.

    A sweep from left to right (Shamos and Hoey): segments that meet are next to each other in
    the order by height at some position of the sweep before any other pair meets, so only
    neighbours in that order are compared, in O(n log n) where comparing all pairs took O(n^2)
    (a 10 000-point polygon took minutes)."""
    segs = []
    for a, b in segments:
        a, b = (tuple(map(float, a)), tuple(map(float, b)))
        segs.append((a, b) if a <= b else (b, a))
    events = []
    for i, (a, b) in enumerate(segs):
        events.append((a[0] - tol, 0, min(a[1], b[1]), i))  # inserted before removed at one x
        events.append((b[0] + tol, 1, 0.0, i))
    events.sort()
    here = [0.0]

    def height(i):
        (x0, y0), (x1, y1) = segs[i]
        if x1 - x0 <= 0:
            return (min(y0, y1), math.inf)
        slope = (y1 - y0) / (x1 - x0)
        x = min(max(here[0], x0), x1)
        return (y0 + slope * (x - x0), slope)

    def meet(i, j):
        if i is None or j is None or set(ends[i]) & set(ends[j]):
            return None
        if _segments_meet(*segs[i], *segs[j], tol):
            return (min(i, j), max(i, j))
        return None

    # a neighbour sharing an end point may sit between two segments that meet (and is skipped
    # by meet): so a few places on either side of a change are compared, not only the next ones
    reach = 3
    active: list[int] = []
    for x, kind, _, i in events:
        here[0] = x
        found = None
        if kind == 0:
            k = bisect.bisect_left(active, height(i), key=height)
            active.insert(k, i)
            for m in range(max(0, k - reach), min(len(active), k + reach + 1)):
                found = found or (meet(i, active[m]) if m != k else None)
            (x0, y0), (x1, y1) = segs[i]
            if x1 <= x0 and not found:  # a vertical segment meets whatever lies along it at this x
                top = max(y0, y1) + tol
                for m in range(k + 1, len(active)):
                    if height(active[m])[0] > top:
                        break
                    found = meet(i, active[m])
                    if found:
                        break
        else:
            k = active.index(i)
            del active[k]
            for a in range(max(0, k - reach), k):
                for b in range(k, min(len(active), k + reach)):
                    found = found or meet(active[a], active[b])
        if found:
            return found
    return None


def _orient(p, q, r) -> float:
    return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])


def _dot(p, q, r) -> float:
    """(p - q) . (r - q): positive when p and r lie on the same side of q."""
    return (p[0] - q[0]) * (r[0] - q[0]) + (p[1] - q[1]) * (r[1] - q[1])


def _point_segment_distance(p, a, b) -> float:
    ax, ay, bx, by = *a, *b
    dx, dy = bx - ax, by - ay
    t = max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / (dx * dx + dy * dy)))
    return math.hypot(p[0] - ax - t * dx, p[1] - ay - t * dy)


def _segments_meet(a, b, c, d, tol: float) -> bool:
    """True when the segments cross, touch or overlap (to within tol)."""
    if (_orient(a, b, c) * _orient(a, b, d) < 0) and (_orient(c, d, a) * _orient(c, d, b) < 0):
        return True
    return min(_point_segment_distance(c, a, b), _point_segment_distance(d, a, b),
               _point_segment_distance(a, c, d), _point_segment_distance(b, c, d)) <= tol


def point_in_polygon(pt, pts) -> bool:
    x, y = pt
    inside = False
    for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1]):
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


def circle_meets_box(cx, cy, r, bounds) -> bool:
    x0, x1, y0, y1 = bounds
    nx, ny = min(max(cx, x0), x1), min(max(cy, y0), y1)
    return (cx - nx) ** 2 + (cy - ny) ** 2 <= r * r


def side_points(box, side: str) -> list[tuple[float, float]]:
    x0, x1, y0, y1 = box.bounds
    return {"bottom": [(x0, y0), (x1, y0)], "right": [(x1, y0), (x1, y1)],
            "top": [(x0, y1), (x1, y1)], "left": [(x0, y0), (x0, y1)]}[side]


def boxes_meet(a, b) -> bool:
    return not (a[1] < b[0] or b[1] < a[0] or a[3] < b[2] or b[3] < a[2])
