"""Checks of a displacement before it is used: the deformed structure must stay a mesh inside D."""

from __future__ import annotations

import numpy as np

from .fields import TriMesh


def vertex_dofs(mesh: TriMesh, node_coordinates: np.ndarray) -> np.ndarray:
    """For each mesh vertex, the index of the displacement node at the same point.

    P1 nodes are the vertices; P2 adds edge midpoints. Coordinates come from the same
    FreeFEM run, so vertices match nodes to rounding."""
    scale = max(1.0, float(np.abs(mesh.points).max()))
    key = lambda pts: [tuple(p) for p in np.round(pts / scale, 10)]  # noqa: E731
    index = {k: i for i, k in enumerate(key(node_coordinates))}
    try:
        return np.array([index[k] for k in key(mesh.points)], dtype=np.int64)
    except KeyError:
        raise ValueError("a structure vertex is not a displacement node") from None


def inverted_triangles(mesh: TriMesh, vertex_displacement: np.ndarray) -> int:
    """Number of triangles whose orientation flips (or that collapse) under the displacement."""
    before = mesh.areas()
    moved = TriMesh(mesh.points + vertex_displacement, mesh.triangles, mesh.triangle_labels, mesh.edges, mesh.edge_labels)
    after = moved.areas()
    # one count per triangle, and a NaN area (an overflowing displacement) counts as collapsed
    bad = (np.sign(after) != np.sign(before)) | (after == 0) | ~np.isfinite(after)
    return int(np.count_nonzero(bad))


def inverted_tetrahedra(points: np.ndarray, tetrahedra: np.ndarray, vertex_displacement: np.ndarray) -> int:
    """Number of tetrahedra whose orientation flips (or that collapse) under the displacement."""
    def signed(p: np.ndarray) -> np.ndarray:
        a = p[tetrahedra]
        return np.linalg.det(np.stack([a[:, i] - a[:, 0] for i in (1, 2, 3)], axis=2))

    before, after = signed(points), signed(points + vertex_displacement)
    bad = (np.sign(after) != np.sign(before)) | (after == 0) | ~np.isfinite(after)
    return int(np.count_nonzero(bad))


def outside_box(points: np.ndarray, bounds: tuple[float, float, float, float]) -> int:
    """Number of points outside the box (x0, x1, y0, y1), with a relative tolerance."""
    x0, x1, y0, y1 = bounds
    return outside_bounds(points, ((x0, x1), (y0, y1)))


def outside_bounds(points: np.ndarray, bounds) -> int:
    """Number of points outside the box ((x0, x1), (y0, y1)[, (z0, z1)]), with a relative tolerance;
    a point with a coordinate that is not finite is outside."""
    tol = 1e-9 * max(hi - lo for lo, hi in bounds)
    out = np.zeros(len(points), dtype=bool)
    for i, (lo, hi) in enumerate(bounds):
        c = points[:, i]
        out |= ~((c >= lo - tol) & (c <= hi + tol))
    return int(np.count_nonzero(out))


def interpolate(mesh: TriMesh, vertex_values: np.ndarray, point) -> np.ndarray:
    """P1 interpolation of vertex values at a point of the mesh (the nearest triangle's
    barycentric formula when the point is on an edge or a hair outside)."""
    p = np.asarray(point, dtype=float)
    a, b, c = (mesh.points[mesh.triangles[:, i]] for i in range(3))
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    l1 = ((b[:, 0] - p[0]) * (c[:, 1] - p[1]) - (b[:, 1] - p[1]) * (c[:, 0] - p[0])) / det
    l2 = ((c[:, 0] - p[0]) * (a[:, 1] - p[1]) - (c[:, 1] - p[1]) * (a[:, 0] - p[0])) / det
    l3 = 1.0 - l1 - l2
    lam = np.column_stack([l1, l2, l3])
    best = int(np.argmax(lam.min(axis=1)))  # the triangle the point is most inside of
    values = np.asarray(vertex_values, dtype=float)[mesh.triangles[best]]
    return lam[best] @ values
