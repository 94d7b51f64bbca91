"""The L2(Omega_S) norm of the paper's stopping test, with the structure's mass matrix.

numpy only: the matrices here are small and only ever multiply vectors, and not
importing scipy keeps `fsi run` quick to start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# exact P1 element mass matrix on a triangle of unit area
_P1_LOCAL = np.array([[2.0, 1.0, 1.0], [1.0, 2.0, 1.0], [1.0, 1.0, 2.0]]) / 12.0


@dataclass(frozen=True)
class SparseMatrix:
    """A matrix in coordinate form (repeated entries add up)."""

    rows: np.ndarray
    cols: np.ndarray
    vals: np.ndarray
    shape: tuple[int, int]

    def __matmul__(self, vector: np.ndarray) -> np.ndarray:
        vector = np.asarray(vector, dtype=float)
        return np.bincount(self.rows, weights=self.vals * vector[self.cols], minlength=self.shape[0])

    def toarray(self) -> np.ndarray:
        dense = np.zeros(self.shape)
        np.add.at(dense, (self.rows, self.cols), self.vals)
        return dense


def p1_mass_matrix(points: np.ndarray, triangles: np.ndarray) -> SparseMatrix:
    """M_ij = integral of phi_i phi_j over the mesh, for scalar P1 hat functions."""
    points = np.asarray(points, dtype=float)
    triangles = np.asarray(triangles, dtype=np.int64)
    a, b, c = (points[triangles[:, i]] for i in range(3))
    area = 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    rows = np.repeat(triangles, 3, axis=1).ravel()
    cols = np.tile(triangles, (1, 3)).ravel()
    vals = (area[:, None, None] * _P1_LOCAL[None, :, :]).ravel()
    n = len(points)
    return SparseMatrix(rows, cols, vals, (n, n))


def l2_norm(field: np.ndarray, mass: SparseMatrix) -> float:
    """sqrt(integral |f|^2) for a P1 field given at the vertices, shape (n,) or (n, components)."""
    field = np.asarray(field, dtype=float)
    if field.ndim == 1:
        field = field[:, None]
    total = sum(float(field[:, j] @ (mass @ field[:, j])) for j in range(field.shape[1]))
    return float(np.sqrt(max(total, 0.0)))


def dof_norm(vector: np.ndarray, mass: SparseMatrix) -> float:
    """sqrt(u' M u) for a vector of degrees of freedom and the mass matrix of its space."""
    vector = np.asarray(vector, dtype=float)
    return float(np.sqrt(max(float(vector @ (mass @ vector)), 0.0)))
