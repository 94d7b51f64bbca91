"""A 3D structure from a gmsh volume mesh (`geometry.structure.mesh_file` in a 3D case): linear
tetrahedra whose boundary triangles are all in named physical surfaces, which `clamped` names.

The file is untrusted: it is read with the checks of the 2D mesh files (fsi_cli/meshfiles.py:
sizes, names, node numbers, before meshio trusts them), then checked as a volume (every
tetrahedron of positive volume, every boundary triangle named, every named triangle a face on
the boundary). fsi writes the checked mesh again in gmsh 2.2 for FreeFEM, its surfaces labelled
by their tags: nothing of the file but numbers reaches FreeFEM.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .meshfiles import DEGENERATE, MAX_VERTICES, MeshFileError, cell_blocks, node_indices, read_checked

# physical points and lines carry nothing fsi reads
_IGNORED_CELLS = {"vertex", "line"}


@dataclass(frozen=True)
class VolumeMesh:
    points: np.ndarray          # (n, 3)
    tetrahedra: np.ndarray      # (m, 4), positively oriented
    triangles: np.ndarray       # (k, 3), the boundary
    triangle_tags: np.ndarray   # (k,)
    names: dict[str, int]       # physical surface name -> tag (the FreeFEM label)

    @property
    def extent(self) -> tuple[tuple[float, float], ...]:
        return tuple((float(lo), float(hi)) for lo, hi in zip(self.points.min(axis=0), self.points.max(axis=0)))

    def volumes(self) -> np.ndarray:
        p, t = self.points, self.tetrahedra
        a, b, c, d = (p[t[:, i]] for i in range(4))
        return np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) / 6.0

    def volume(self) -> float:
        return float(self.volumes().sum())

    def mean_edge(self) -> float:
        p, t = self.points, self.tetrahedra
        pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
        return float(np.mean(np.concatenate([np.linalg.norm(p[t[:, i]] - p[t[:, j]], axis=1) for i, j in pairs])))


def read_volume(path: Path) -> VolumeMesh:
    m, names, label = read_checked(Path(path), 2)
    return _convert(m, names, label)


_CACHE: dict[tuple[str, int], VolumeMesh] = {}


def load(path: Path) -> VolumeMesh:
    """read_volume, once per file version (a case is validated again on every override)."""
    key = (str(path), Path(path).stat().st_mtime_ns)
    if key not in _CACHE:
        _CACHE[key] = read_volume(Path(path))
    return _CACHE[key]


def _convert(m, names: dict[str, int], label: str) -> VolumeMesh:
    raw = np.asarray(m.points, dtype=float)
    if raw.ndim != 2 or raw.shape[1] != 3 or len(raw) == 0:
        raise MeshFileError(f"{label}: no nodes in three dimensions")
    if len(raw) > MAX_VERTICES:
        raise MeshFileError(f"{label}: {len(raw):,} nodes (limit {MAX_VERTICES:,})")
    if not np.all(np.isfinite(raw)):
        raise MeshFileError(f"{label}: node(s) with non-finite coordinates (nan or inf)")
    tets, tris, tags = cell_blocks(m, "tetra", "triangle", _IGNORED_CELLS, label,
                                   "only linear tetrahedra and their boundary triangles are read (Mesh.ElementOrder = 1)")
    if not tets:
        raise MeshFileError(f"{label}: no tetrahedra (a 3D structure is a volume mesh)")
    if not tris or not names:
        raise MeshFileError(f"{label}: no named boundary surfaces (gmsh physical groups of dimension 2)")
    tet = node_indices(tets, 4, len(raw), "tetrahedron", label)
    tri = node_indices(tris, 3, len(raw), "boundary triangle", label)
    tri_tags = np.concatenate(tags).astype(np.int64)
    unnamed = ~np.isin(tri_tags, list(names.values()))
    if np.any(unnamed):
        raise MeshFileError(f"{label}: {int(unnamed.sum())} boundary triangle(s) in no named physical surface "
                            "(every boundary triangle needs one)")
    for name, tag in names.items():
        if not np.any(tri_tags == tag):
            raise MeshFileError(f"{label}: physical surface {name!r} (tag {tag}) has no triangles")
    used = np.unique(tet)
    remap = -np.ones(len(raw), dtype=np.int64)
    remap[used] = np.arange(len(used))
    points, tet = raw[used], remap[tet]
    if np.any(remap[tri] < 0):
        raise MeshFileError(f"{label}: a boundary triangle uses a node of no tetrahedron")
    tri = remap[tri]
    if len(np.unique(points, axis=0)) < len(points):
        raise MeshFileError(f"{label}: nodes at the same coordinates as another node (merge duplicate nodes in gmsh: "
                            "Coherence Mesh)")
    mesh = VolumeMesh(points, tet, tri, tri_tags, dict(names))
    signed = mesh.volumes()
    scale = float(np.max(points.max(axis=0) - points.min(axis=0)))
    flat = np.abs(signed) <= DEGENERATE * scale**3
    if np.any(flat):
        raise MeshFileError(f"{label}: {int(flat.sum())} tetrahedra of zero volume")
    flip = signed < 0
    if np.any(flip):  # FreeFEM wants positive tetrahedra
        tet = tet.copy()
        tet[flip] = tet[flip][:, [0, 2, 1, 3]]
        mesh = VolumeMesh(points, tet, tri, tri_tags, dict(names))
    _check_boundary(mesh, label)
    return mesh


def _check_boundary(mesh: VolumeMesh, label: str) -> None:
    """The named triangles are the boundary of the tetrahedra, each face once: a face of one
    tetrahedron only is on the boundary; one left unnamed would take no condition, a named
    triangle inside the volume or twice would label nothing or twice."""
    faces = np.sort(np.concatenate([mesh.tetrahedra[:, [0, 1, 2]], mesh.tetrahedra[:, [0, 1, 3]],
                                    mesh.tetrahedra[:, [0, 2, 3]], mesh.tetrahedra[:, [1, 2, 3]]]), axis=1)
    unique, counts = np.unique(faces, axis=0, return_counts=True)
    if np.any(counts > 2):
        raise MeshFileError(f"{label}: a triangle is a face of more than two tetrahedra (not a volume mesh)")
    boundary = unique[counts == 1]
    named = np.sort(mesh.triangles, axis=1)
    named_unique = np.unique(named, axis=0)
    if len(named_unique) < len(named):
        raise MeshFileError(f"{label}: {len(named) - len(named_unique)} boundary triangle(s) listed twice")
    n = len(mesh.points)

    def keys(t):
        return (t[:, 0] * n + t[:, 1]) * n + t[:, 2]

    inside = ~np.isin(keys(named_unique), keys(boundary))
    if np.any(inside):
        raise MeshFileError(f"{label}: {int(inside.sum())} named triangle(s) are not on the boundary of the tetrahedra")
    missing = ~np.isin(keys(boundary), keys(named_unique))
    if np.any(missing):
        raise MeshFileError(f"{label}: {int(missing.sum())} boundary face(s) of the tetrahedra in no named physical "
                            "surface (every boundary triangle needs one)")


def write_freefem(path: Path, mesh: VolumeMesh) -> None:
    """The checked mesh as gmsh 2.2 text, which FreeFEM's gmshload3 reads: the surfaces' tags
    as labels, the volume 1."""
    import meshio

    cells = [("tetra", mesh.tetrahedra), ("triangle", mesh.triangles)]
    ones = np.ones(len(mesh.tetrahedra), dtype=np.int64)
    data = {"gmsh:physical": [ones, mesh.triangle_tags], "gmsh:geometrical": [ones, mesh.triangle_tags]}
    meshio.write(str(path), meshio.Mesh(mesh.points, cells, cell_data=data), file_format="gmsh22", binary=False)
