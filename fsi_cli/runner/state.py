"""What a run knows at a given moment, typed: the meshes of the mesh step, the fluid step's
result, and the current iterate with its change and measure."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import fields


@dataclass
class Geometry:
    """The mesh step's outputs. Filled in the order they are read: a summary written after a
    broken mesh step still reports the fluid mesh it got."""

    fluid_mesh: fields.TriMesh
    fluid_dofs: dict[str, np.ndarray] = field(default_factory=dict)  # vertex -> dof in the flow vector, by field
    hydrostatic_vertices: np.ndarray | None = None  # added to the solved (dynamic) pressure at each vertex
    structure_mesh: fields.TriMesh | None = None
    mass: object | None = None  # the structure's mass matrix (norms.SparseMatrix, from FreeFEM's mass.bin)
    nodes: np.ndarray | None = None  # displacement node coordinates, (n, 2)
    vertex_dofs: np.ndarray | None = None  # structure vertex -> displacement node

    @property
    def n_u(self) -> int:
        """The length of a displacement vector."""
        return self.mass.shape[0]

    def vertex_displacement(self, u: np.ndarray) -> np.ndarray:
        """The displacement at the structure mesh's vertices, (n_vertices, 2)."""
        return fields.split_vector(u)[self.vertex_dofs]


@dataclass
class FluidResult:
    """One fluid step: its solution vector, the vertex fields made from it, its scalars."""

    flow: np.ndarray
    vertices: dict[str, np.ndarray]  # velocity_x, velocity_y, pressure, pressure_dynamic, chi
    scalars: dict[str, float]


@dataclass
class RunState:
    """The current state. The fluid result belongs with the iterate it was computed on; u,
    iterations, change and measure are those of the last iteration (change and measure also
    when its iterate was rejected)."""

    geometry: Geometry | None = None
    u: np.ndarray | None = None
    iterations: int = 0
    fluid: FluidResult | None = None
    change: float | None = None
    measure: float | None = None

    @property
    def scalars(self) -> dict[str, float]:
        return {} if self.fluid is None else self.fluid.scalars
