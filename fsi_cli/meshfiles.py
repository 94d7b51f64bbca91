"""Meshes from gmsh files (read with meshio), converted for FreeFEM.

A gmsh mesh brings triangles and named boundary lines (physical groups of
dimension 1); FreeFEM gets the same mesh in its own format, with each
boundary edge labelled by its physical tag, so conditions refer to names.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .fields import TriMesh, atomic_write_text


class MeshFileError(ValueError):
    """The mesh file cannot be used; the message says why."""


@dataclass(frozen=True)
class NamedMesh:
    mesh: TriMesh
    boundaries: dict[str, int]  # physical name -> label

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        p = self.mesh.points
        return float(p[:, 0].min()), float(p[:, 0].max()), float(p[:, 1].min()), float(p[:, 1].max())

    def mean_edge(self) -> float:
        t, p = self.mesh.triangles, self.mesh.points
        lengths = [np.linalg.norm(p[t[:, i]] - p[t[:, (i + 1) % 3]], axis=1) for i in range(3)]
        return float(np.mean(np.concatenate(lengths)))


def resolve(path_text: str, base_dir: Path | None) -> Path:
    """A mesh path from a case file: relative to the case file, and a regular file."""
    path = Path(path_text)
    if not path.is_absolute():
        path = (base_dir or Path.cwd()) / path
    if not path.exists():
        raise MeshFileError(f"no such file: {path}")
    if not path.is_file():
        raise MeshFileError(f"not a regular file: {path}")
    if not os.access(path, os.R_OK):
        raise MeshFileError(f"not readable: {path}")
    if path.stat().st_size == 0:
        raise MeshFileError(f"empty file: {path}")
    return path.resolve()


def read_gmsh(path: Path) -> NamedMesh:
    import meshio

    try:
        m = meshio.read(path, file_format="gmsh")
    except Exception as exc:  # meshio raises many kinds on garbage: all mean "not a gmsh mesh"
        raise MeshFileError(f"not a readable gmsh mesh: {path.name}: {type(exc).__name__}: {exc}") from None
    points = np.asarray(m.points, dtype=float)[:, :2]
    if m.points.shape[1] > 2 and np.abs(m.points[:, 2]).max() > 1e-12:
        raise MeshFileError(f"{path.name}: the mesh is not planar (z is not 0)")
    physical = m.cell_data.get("gmsh:physical")
    tris, edges, edge_tags = [], [], []
    for i, block in enumerate(m.cells):
        tags = physical[i] if physical is not None else np.zeros(len(block.data), dtype=int)
        if block.type == "triangle":
            tris.append(block.data)
        elif block.type == "line":
            edges.append(block.data)
            edge_tags.append(tags)
    if not tris:
        raise MeshFileError(f"{path.name}: no triangles")
    names = {name: int(tag) for name, (tag, dim) in ((k, v[:2]) for k, v in m.field_data.items()) if int(dim) == 1}
    if not edges or not names:
        raise MeshFileError(f"{path.name}: no named boundary lines (gmsh physical groups of dimension 1)")
    triangles = np.concatenate(tris).astype(np.int64)
    used = np.unique(triangles)
    # keep only the vertices the triangles use (gmsh files also hold geometry points)
    remap = -np.ones(len(points), dtype=np.int64)
    remap[used] = np.arange(len(used))
    edges_all = np.concatenate(edges).astype(np.int64)
    tags_all = np.concatenate(edge_tags).astype(np.int64)
    keep = np.all(remap[edges_all] >= 0, axis=1)
    mesh = TriMesh(points[used], remap[triangles], np.ones(len(triangles), dtype=np.int64),
                   remap[edges_all[keep]], tags_all[keep])
    # FreeFEM wants counter-clockwise triangles
    flip = mesh.areas() < 0
    if np.any(flip):
        t = mesh.triangles.copy()
        t[flip] = t[flip][:, [0, 2, 1]]
        mesh = TriMesh(mesh.points, t, mesh.triangle_labels, mesh.edges, mesh.edge_labels)
    if np.any(mesh.areas() == 0):
        raise MeshFileError(f"{path.name}: degenerate triangles")
    return NamedMesh(mesh, names)


def write_freefem_mesh(path: Path, mesh: TriMesh) -> None:
    """FreeFEM's .msh: nv nt nbe / x y label / i j k region / i j label (1-based)."""
    lines = [f"{mesh.n_vertices} {mesh.n_triangles} {len(mesh.edges)}"]
    lines += [f"{float(x)!r} {float(y)!r} 0" for x, y in mesh.points]
    lines += [f"{a + 1} {b + 1} {c + 1} {r}" for (a, b, c), r in zip(mesh.triangles, mesh.triangle_labels)]
    lines += [f"{a + 1} {b + 1} {lab}" for (a, b), lab in zip(mesh.edges, mesh.edge_labels)]
    atomic_write_text(path, "\n".join(lines) + "\n")


_CACHE: dict[tuple[str, int], NamedMesh] = {}


def load(path: Path) -> NamedMesh:
    """read_gmsh, once per file version (cases are validated again on every override)."""
    key = (str(path), path.stat().st_mtime_ns)
    if key not in _CACHE:
        _CACHE[key] = read_gmsh(path)
    return _CACHE[key]
