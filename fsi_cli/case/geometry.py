"""The [geometry] tables: the fluid box D, the structure, the holes cut out of D."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

from pydantic import Field, ValidationInfo, model_validator

from .. import formula as formula_mod
from .shapes import point_in_polygon, simple_polygon
from .types import SIDE_LABELS, Finite, FormulaField, Positive, SafeName, Side, Strict


def _meshfiles():
    """meshfiles imports numpy and meshio: only cases with a mesh file pay for them."""
    from .. import meshfiles

    return meshfiles


class Box(Strict):
    """An axis-aligned rectangle with a target mesh size."""

    origin: tuple[Finite, Finite]
    size: tuple[Positive, Positive]
    mesh_size: Positive = Field(description="target edge length (m)")

    def segments(self) -> tuple[int, int]:
        """Boundary segments along x and y for the target mesh size."""
        return tuple(max(1, round(length / self.mesh_size)) for length in self.size)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        (x0, y0), (lx, ly) = self.origin, self.size
        return x0, x0 + lx, y0, y0 + ly

    def estimated_triangles(self) -> int:
        # unstructured Delaunay mesh of equilateral-ish triangles of side h
        area = self.size[0] * self.size[1]
        return int(math.ceil(area / (math.sqrt(3) / 4 * self.mesh_size**2)))


class StructureBox(Box):
    """The structure: a rectangle (origin, size), a circle (center, radius) or a gmsh mesh (mesh_file)."""

    shape: Literal["rectangle", "circle", "polygon"] = "rectangle"
    center: tuple[Finite, Finite] | None = None
    radius: Positive | None = None
    points: list[tuple[Finite, Finite]] | None = None  # a polygon's vertices; its sides are edge0, edge1, ...
    mesh_file: str | None = None  # a gmsh .msh, relative to the case file; clamped names its boundary lines
    clamped: list[str] = Field(default_factory=lambda: ["bottom"])
    rollers: list[Side] = Field(default_factory=list)  # sides held normally, free to slide along

    @model_validator(mode="before")
    @classmethod
    def _mesh_file(cls, data, info: ValidationInfo):
        return _from_mesh_file(data, info, "structure")

    @model_validator(mode="before")
    @classmethod
    def _polygon_box(cls, data):
        if isinstance(data, dict) and data.get("shape") == "polygon":
            data = dict(data)
            try:
                pts = simple_polygon(data.get("points") or [])
            except (TypeError, ValueError) as exc:
                raise ValueError(f"points: {exc}") from None
            xs, ys = [p[0] for p in pts], [p[1] for p in pts]
            data["points"] = [list(p) for p in pts]
            data["origin"], data["size"] = [min(xs), min(ys)], [max(xs) - min(xs), max(ys) - min(ys)]
            data.setdefault("clamped", [])
        return data

    @model_validator(mode="before")
    @classmethod
    def _circle(cls, data):
        if isinstance(data, dict) and data.get("shape") == "circle":
            data = dict(data)
            if data.get("center") is None or data.get("radius") is None:
                raise ValueError("a circle needs center and radius")
            (cx, cy), r = data["center"], data["radius"]
            if isinstance(r, (int, float)) and r > 0:
                data["origin"], data["size"] = [cx - r, cy - r], [2 * r, 2 * r]  # its bounding box
            data.setdefault("clamped", [])
        return data

    @model_validator(mode="after")
    def _sides(self):
        if self.shape == "circle":
            if self.clamped or self.rollers:
                raise ValueError("a circle has no sides to clamp: make it rigid (structure.rigid = true)")
            return self
        what = ("a boundary of the mesh" if self.mesh_file is not None
                else "an edge of the polygon" if self.shape == "polygon" else "a side")
        if self.rollers and (self.mesh_file is not None or self.shape == "polygon"):
            raise ValueError("rollers are for the sides of a rectangle")
        names = self.boundary_names()
        bad = [c for c in self.clamped if c not in names]
        if bad:
            raise ValueError(f"clamped: {', '.join(bad)} is not {what} ({', '.join(names)})")
        return self

    def boundary_names(self) -> dict[str, int]:

        if self.shape == "polygon" and self.points:
            return {f"edge{i}": i + 1 for i in range(len(self.points))}
        if self.mesh_file is None:
            return dict(SIDE_LABELS)
        return _meshfiles().load(Path(self.mesh_file)).boundaries

    def divisions(self) -> tuple[int, int]:
        return self.segments()

    def circle_segments(self) -> int:
        return max(8, math.ceil(2 * math.pi * self.radius / self.mesh_size))

    def estimated_triangles(self) -> int:

        if self.mesh_file is not None:
            return _meshfiles().load(Path(self.mesh_file)).mesh.n_triangles
        if self.shape == "circle":
            return int(math.ceil(math.pi * self.radius**2 / (math.sqrt(3) / 4 * self.mesh_size**2)))
        if self.shape == "polygon":
            pts = self.points
            area = 0.5 * abs(sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1])))
            return int(math.ceil(area / (math.sqrt(3) / 4 * self.mesh_size**2)))
        nx, ny = self.divisions()
        return 2 * nx * ny


def _from_mesh_file(data, info: ValidationInfo, kind: str):
    """With mesh_file, the box is the mesh's bounding box and mesh_size its mean edge."""
    if not isinstance(data, dict) or not data.get("mesh_file"):
        return data
    base = (info.context or {}).get("base_dir")
    try:
        path = _meshfiles().resolve(str(data["mesh_file"]), base)
        named = _meshfiles().load(path)
    except _meshfiles().MeshFileError as exc:
        raise ValueError(f"mesh_file: {exc}") from None
    x0, x1, y0, y1 = named.bounds
    data = dict(data)
    data.update(mesh_file=str(path), origin=[x0, y0], size=[x1 - x0, y1 - y0], mesh_size=named.mean_edge())
    if kind == "structure":
        data.setdefault("clamped", [])
    return data


class Refinement(Strict):
    """A band around the structure with its own fluid mesh size."""

    margin: Positive
    mesh_size: Positive


class FluidBox(Box):
    refinement: Refinement | None = None
    mesh_file: str | None = None  # a gmsh .msh for D, relative to the case file; boundaries by physical name

    @model_validator(mode="before")
    @classmethod
    def _mesh_file(cls, data, info: ValidationInfo):
        return _from_mesh_file(data, info, "fluid")

    def boundary_names(self) -> dict[str, int]:

        if self.mesh_file is None:
            return dict(SIDE_LABELS)
        return _meshfiles().load(Path(self.mesh_file)).boundaries

    def estimated_triangles(self) -> int:

        if self.mesh_file is not None:
            return _meshfiles().load(Path(self.mesh_file)).mesh.n_triangles
        return super().estimated_triangles()


class Hole(Strict):
    """A rigid body cut out of the fluid mesh (body-fitted), with a condition on its boundary:
    a circle (center, radius) or a polygon (points)."""

    name: SafeName
    shape: Literal["circle", "polygon"] = "circle"
    center: tuple[Finite, Finite] | None = None
    radius: Positive | None = None
    points: list[tuple[Finite, Finite]] | None = None
    mesh_size: Positive
    condition: Literal["no_slip", "velocity"] = "no_slip"
    velocity: "Displacement | None" = None  # with condition = "velocity": formulas x, y (a rotating cylinder...)

    @model_validator(mode="after")
    def _shape(self):
        if (self.condition == "velocity") != (self.velocity is not None):
            raise ValueError("a hole with condition 'velocity' needs velocity = { x = ..., y = ... } (and only then)")
        if self.shape == "circle":
            if self.center is None or self.radius is None or self.points is not None:
                raise ValueError("a circle hole takes center and radius (no points)")
        else:
            if self.points is None or self.center is not None or self.radius is not None:
                raise ValueError("a polygon hole takes points (no center or radius)")
            self.points = simple_polygon(self.points)
        return self

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        if self.shape == "circle":
            (cx, cy), r = self.center, self.radius
            return cx - r, cx + r, cy - r, cy + r
        xs, ys = [p[0] for p in self.points], [p[1] for p in self.points]
        return min(xs), max(xs), min(ys), max(ys)

    def contains(self, pt, strict: bool = True) -> bool:
        if self.shape == "circle":
            return math.dist(pt, self.center) < self.radius * (1 - 1e-9)
        return point_in_polygon(pt, self.points)

    def edges(self) -> list[tuple[tuple[float, float], tuple[float, float], int]]:
        pts = self.points
        return [(a, b, max(1, math.ceil(math.dist(a, b) / self.mesh_size))) for a, b in zip(pts, pts[1:] + pts[:1])]

    def segments(self) -> int:
        return max(8, math.ceil(2 * math.pi * self.radius / self.mesh_size))


MAX_SPLITS = 5  # each split quadruples the triangles: five are 1024 times the mesh the borders draw


class Geometry(Strict):
    fluid: FluidBox
    structure: StructureBox | None = None  # none: a fluid-only scene
    holes: list[Hole] = Field(default_factory=list, max_length=100)  # labels 5.. and the force scalars are numbered
    # nested refinement: the meshes the borders draw, each triangle split in four this many times
    # (the new vertices of a circle moved onto it), so that successive levels differ by refinement only
    splits: int = Field(default=0, strict=True, ge=0, le=MAX_SPLITS)

    @property
    def split_scale(self) -> float:
        """What the splits do to every mesh length: half per split."""
        return 0.5**self.splits


class Displacement(Strict):
    x: FormulaField = Field(default_factory=lambda: formula_mod.parse("0"))
    y: FormulaField = Field(default_factory=lambda: formula_mod.parse("0"))
