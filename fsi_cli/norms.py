"""The L2(Omega_S) norm of the paper's stopping test, with the structure's mass matrix.

numpy only: the matrices here are small and only ever multiply vectors, and not
importing scipy keeps `fsi run` quick to start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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


def dof_norm(vector: np.ndarray, mass: SparseMatrix) -> float:
    """sqrt(u' M u) for a vector of degrees of freedom and the mass matrix of its space."""
    vector = np.asarray(vector, dtype=float)
    return float(np.sqrt(max(float(vector @ (mass @ vector)), 0.0)))
