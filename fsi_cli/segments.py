"""Segments that meet: the test behind simple polygons and meshes whose boundary does not cross
itself. Pure Python, no numpy: the case's polygons are checked before numpy loads."""

from __future__ import annotations

import bisect
import math


def first_meeting(segments, ends, tol: float) -> tuple[int, int] | None:
    """Two segments that cross, touch or overlap (to within tol), as (i, j) with i < j, or None.
    Segments whose `ends` (ids of their end points) share an id are neighbours and may meet.

    A sweep from left to right (Shamos and Hoey): segments that meet are next to each other in
    the order by height at some position of the sweep before any other pair meets, so only
    neighbours in that order are compared, in O(n log n) where comparing all pairs took O(n^2)."""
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

    # bounding boxes grown by tol: most pairs compared are apart, and this says so cheaply
    boxes = [(a[0] - tol, b[0] + tol, min(a[1], b[1]) - tol, max(a[1], b[1]) + tol) for a, b in segs]

    def meet(i, j):
        if i is None or j is None:
            return None
        bi, bj = boxes[i], boxes[j]
        if bi[1] < bj[0] or bj[1] < bi[0] or bi[3] < bj[2] or bj[3] < bi[2]:
            return None
        ei, ej = ends[i], ends[j]
        if ei[0] == ej[0] or ei[0] == ej[1] or ei[1] == ej[0] or ei[1] == ej[1]:
            return None
        if segments_meet(*segs[i], *segs[j], tol):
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


def orient(p, q, r) -> float:
    return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])


def dot(p, q, r) -> float:
    """(p - q) . (r - q): positive when p and r lie on the same side of q."""
    return (p[0] - q[0]) * (r[0] - q[0]) + (p[1] - q[1]) * (r[1] - q[1])


def point_segment_distance(p, a, b) -> float:
    ax, ay, bx, by = *a, *b
    dx, dy = bx - ax, by - ay
    t = max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / (dx * dx + dy * dy)))
    return math.hypot(p[0] - ax - t * dx, p[1] - ay - t * dy)


def segments_meet(a, b, c, d, tol: float) -> bool:
    """True when the segments cross, touch or overlap (to within tol)."""
    if (orient(a, b, c) * orient(a, b, d) < 0) and (orient(c, d, a) * orient(c, d, b) < 0):
        return True
    return min(point_segment_distance(c, a, b), point_segment_distance(d, a, b),
               point_segment_distance(a, c, d), point_segment_distance(b, c, d)) <= tol


