"""Plane geometry of the case's shapes: simple polygons, and what meets what."""

from __future__ import annotations

import math

from ..segments import dot, orient, first_meeting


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
        if orient(p, shared, q) == 0 and dot(p, shared, q) > 0:
            a, b = sorted(((i - 1) % n, i))
            raise ValueError(f"edges {a} and {b} double back on each other")
    met = first_meeting([(pts[i], pts[(i + 1) % n]) for i in range(n)],
                        [(i, (i + 1) % n) for i in range(n)], tol)
    if met is not None:
        raise ValueError(f"the polygon crosses itself or touches itself (edges {met[0]} and {met[1]})")
    return pts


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
