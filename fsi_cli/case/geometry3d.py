"""The [geometry] tables of a 3D case: the fluid box D in R^3 and the holes cut out of it
(boxes, cylinders, spheres), each hole with its own mesh size; and where each lies."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import Discriminator, Field, PrivateAttr, Tag, ValidationInfo, model_validator

from .types import Finite, Positive, SafeName, Strict, _number_or_word

# the faces of the box, name -> the coordinate it is normal to and which end (0: the low one);
# the 2D sides keep their names (left/right along x, bottom/top along y), front/back are z- and z+
FACES = {"left": (0, 0), "right": (0, 1), "bottom": (1, 0), "top": (1, 1), "front": (2, 0), "back": (2, 1)}
# FreeFEM labels of the faces: the 2D sides' labels (bottom 1, right 2, top 3, left 4), then front
# 5 and back 6; hole i is labelled FIRST_HOLE_LABEL + i
FACE_LABELS = {"bottom": 1, "right": 2, "top": 3, "left": 4, "front": 5, "back": 6}
FIRST_HOLE_LABEL = 7
AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
# how close to 1 a unit vector's length must be, and a component to 0 for an axis along x, y or z
UNIT_TOLERANCE = 1e-9

Vector = tuple[Finite, Finite, Finite]


class Box3(Strict):
    """The fluid box D: an axis-aligned box with a target edge length."""

    origin: Vector
    size: tuple[Positive, Positive, Positive]
    mesh_size: Positive = Field(description="target edge length (m)")

    @property
    def bounds(self) -> tuple[tuple[float, float], ...]:
        return tuple((o, o + s) for o, s in zip(self.origin, self.size))

    @property
    def volume(self) -> float:
        return math.prod(self.size)


class _HoleBase(Strict):
    name: SafeName
    mesh_size: Positive
    condition: Literal["no_slip"] = "no_slip"


class BoxHole(_HoleBase):
    shape: Literal["box"]
    origin: Vector
    size: tuple[Positive, Positive, Positive]

    def extent(self) -> tuple[tuple[float, float], ...]:
        return tuple((o, o + s) for o, s in zip(self.origin, self.size))

    def contains(self, point) -> bool:
        """Whether the point is inside the hole (its surface is the fluid's boundary: outside)."""
        return all(lo < c < hi for c, (lo, hi) in zip(point, self.extent()))

    def smallest(self) -> float:
        return min(self.size)

    def volume(self) -> float:
        return math.prod(self.size)

    def area(self) -> float:
        a, b, c = self.size
        return 2 * (a * b + b * c + a * c)


class SphereHole(_HoleBase):
    shape: Literal["sphere"]
    center: Vector
    radius: Positive

    def extent(self) -> tuple[tuple[float, float], ...]:
        return tuple((c - self.radius, c + self.radius) for c in self.center)

    def contains(self, point) -> bool:
        return math.dist(point, self.center) < self.radius

    def smallest(self) -> float:
        return self.radius

    def volume(self) -> float:
        return 4 / 3 * math.pi * self.radius**3

    def area(self) -> float:
        return 4 * math.pi * self.radius**2


class CylinderHole(_HoleBase):
    """A circular cylinder: its center (the middle of its axis), the axis as a unit vector or
    "x", "y", "z", its radius and its length along the axis."""

    shape: Literal["cylinder"]
    center: Vector
    # "x", "y", "z" or a unit vector: one error naming the key whichever was meant
    axis: Annotated[Union[Annotated[Literal["x", "y", "z"], Tag("(word)")], Annotated[Vector, Tag("(number)")]],
                    Discriminator(_number_or_word)]
    radius: Positive
    length: Positive

    @model_validator(mode="after")
    def _unit_axis(self):
        if isinstance(self.axis, tuple):
            norm = math.sqrt(sum(a * a for a in self.axis))
            if norm == 0:
                raise ValueError("axis: (0, 0, 0) has no direction (give a unit vector or \"x\", \"y\", \"z\")")
            if abs(norm - 1) > 1e-6:
                raise ValueError(f"axis: not a unit vector (its length is {norm:g})")
        return self

    @property
    def direction(self) -> tuple[float, float, float]:
        if isinstance(self.axis, str):
            return AXES[self.axis]
        norm = math.sqrt(sum(a * a for a in self.axis))
        return tuple(a / norm for a in self.axis)

    @property
    def along(self) -> int | None:
        """The coordinate the axis runs along, when it is x, y or z."""
        d = self.direction
        for i in range(3):
            if abs(abs(d[i]) - 1) < UNIT_TOLERANCE:
                return i
        return None

    def ends(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        d, h = self.direction, self.length / 2
        return (tuple(c - h * a for c, a in zip(self.center, d)), tuple(c + h * a for c, a in zip(self.center, d)))

    def extent(self) -> tuple[tuple[float, float], ...]:
        # a disc of radius r normal to d reaches r sqrt(1 - d_i^2) along coordinate i
        (p, q), d = self.ends(), self.direction
        out = []
        for i in range(3):
            r = self.radius * math.sqrt(max(0.0, 1 - d[i] ** 2))
            out.append((min(p[i], q[i]) - r, max(p[i], q[i]) + r))
        return tuple(out)

    def contains(self, point) -> bool:
        rel = [p - c for p, c in zip(point, self.center)]
        t = sum(r * d for r, d in zip(rel, self.direction))
        off = math.sqrt(max(0.0, sum(r * r for r in rel) - t * t))
        return abs(t) < self.length / 2 and off < self.radius

    def smallest(self) -> float:
        return min(self.radius, self.length / 2)

    def volume(self) -> float:
        return math.pi * self.radius**2 * self.length

    def area(self) -> float:
        return 2 * math.pi * self.radius * self.length + 2 * math.pi * self.radius**2


class CadHole(_HoleBase):
    """A hole whose shape is the one solid of a STEP or BREP file (file, relative to the case
    file; read by gmsh's OpenCASCADE: fsi_cli/cad.py). fsi knows its bounding box, volume and
    area: where it lies, and whether a probe is in it, are judged by that box."""

    shape: Literal["step"]
    file: str
    _info: dict = PrivateAttr(default_factory=dict)

    @model_validator(mode="before")
    @classmethod
    def _resolve(cls, data, info: ValidationInfo):
        if isinstance(data, dict) and isinstance(data.get("file"), str):
            data = {**data, "file": str(mesh_path(data["file"], info, "file"))}
        return data

    @model_validator(mode="after")
    def _read(self):
        from .. import cad

        try:
            self._info = cad.describe(Path(self.file))
        except cad.CadError as exc:
            raise ValueError(f"file: {exc}") from None
        return self

    def extent(self) -> tuple[tuple[float, float], ...]:
        return self._info["extent"]

    def contains(self, point) -> bool:
        return all(lo < c < hi for c, (lo, hi) in zip(point, self.extent()))

    def smallest(self) -> float:
        return min(hi - lo for lo, hi in self.extent()) / 2

    def volume(self) -> float:
        return self._info["volume"]

    def area(self) -> float:
        return self._info["area"]


# a hole by its shape: an error names the keys of that shape alone, not of every union branch
Hole3 = Annotated[Union[BoxHole, SphereHole, CylinderHole, CadHole], Field(discriminator="shape")]
HOLE_SHAPES = ("box", "sphere", "cylinder", "step")


# the curved surface of a cylinder structure (its ends are named as the box's faces they face)
STRUCTURE_SIDE = "side"
STRUCTURE_SIDE_LABEL = FIRST_HOLE_LABEL  # a structure's mesh has no holes


class _StructureBase(Strict):
    mesh_size: Positive = Field(description="target edge length of the structure's tetrahedra, and of the fluid's around it (m)")
    clamped: list[str] | None = Field(default=None, max_length=6)

    @model_validator(mode="after")
    def _faces(self):
        faces = self.faces()
        if self.clamped is None:
            self.clamped = [self.default_clamped()]
        bad = [c for c in self.clamped if c not in faces]
        if bad:
            raise ValueError(f"clamped: {bad[0]!r} is not a face of the structure's {self.shape} (faces: {', '.join(faces)})")
        if not self.clamped:
            raise ValueError("clamped: an elastic structure needs at least one clamped face (nothing holds it)")
        if len(set(self.clamped)) != len(self.clamped):
            raise ValueError("clamped: a face is named twice")
        return self

    def volume(self) -> float:
        raise NotImplementedError

    def labels(self) -> list[int]:
        """The FreeFEM labels of the structure's surfaces, as its mesh carries them."""
        return sorted(self.label(f) for f in self.faces())

    def label(self, face: str) -> int:
        return surface_label(face)


class StructureBox3(_StructureBase):
    """The structure Omega_S^0: an axis-aligned box meshed in tetrahedra of its own; its faces are
    named as the fluid box's (left x-, right x+, bottom y-, top y+, front z-, back z+) and the
    clamped ones are held (u = 0). y is up, as in 2D: a building stands on the bottom face y = y0."""

    shape: Literal["box"] = "box"
    origin: Vector
    size: tuple[Positive, Positive, Positive]

    def faces(self) -> tuple[str, ...]:
        return tuple(FACES)

    def default_clamped(self) -> str:
        return "bottom"

    def extent(self) -> tuple[tuple[float, float], ...]:
        return tuple((o, o + s) for o, s in zip(self.origin, self.size))

    def smallest(self) -> float:
        return min(self.size)

    def volume(self) -> float:
        return math.prod(self.size)

    def proportions(self) -> tuple[float, float]:
        """(length, thickness): its longest and shortest sides."""
        return max(self.size), min(self.size)


class StructureCylinder3(_StructureBase):
    """The structure Omega_S^0 as a circular cylinder along x, y or z: its center (the middle of
    its axis), radius and length. Its ends are named as the box's faces they face (along z: front
    z- and back z+), its curved surface "side"; the clamped ones are held, by default the low end
    (a chimney along y stands on its bottom end)."""

    shape: Literal["cylinder"]
    center: Vector
    axis: Literal["x", "y", "z"]
    radius: Positive
    length: Positive

    @property
    def along(self) -> int:
        return "xyz".index(self.axis)

    def faces(self) -> tuple[str, ...]:
        return tuple(f for f, (axis, _) in FACES.items() if axis == self.along) + (STRUCTURE_SIDE,)

    def default_clamped(self) -> str:
        return self.faces()[0]

    def extent(self) -> tuple[tuple[float, float], ...]:
        half = [self.radius] * 3
        half[self.along] = self.length / 2
        return tuple((c - h, c + h) for c, h in zip(self.center, half))

    def smallest(self) -> float:
        return min(self.radius, self.length / 2)

    def volume(self) -> float:
        return math.pi * self.radius**2 * self.length

    def proportions(self) -> tuple[float, float]:
        """(length, thickness): the longer and the shorter of its length and diameter."""
        return max(self.length, 2 * self.radius), min(self.length, 2 * self.radius)


class StructureMesh3(_StructureBase):
    """The structure Omega_S^0 as a gmsh volume mesh of linear tetrahedra (mesh_file, relative to
    the case file; fsi_cli/meshfiles3d.py reads and checks it): its surfaces are its named
    physical surfaces, and clamped names the held ones. Its box (the fluid is refined there) is
    the mesh's bounding box, its mesh size the mean edge."""

    shape: Literal["mesh"] = "mesh"
    mesh_file: str
    # from the file, never from the case (a key given beside mesh_file is refused)
    origin: Vector
    size: tuple[Positive, Positive, Positive]

    @model_validator(mode="before")
    @classmethod
    def _from_file(cls, data, info: ValidationInfo):
        if not isinstance(data, dict) or not isinstance(data.get("mesh_file"), str):
            return data
        mesh = _volume(data["mesh_file"], info)
        (x0, x1), (y0, y1), (z0, z1) = mesh.extent
        found = {"origin": [x0, y0, z0], "size": [x1 - x0, y1 - y0, z1 - z0], "mesh_size": mesh.mean_edge()}
        for key, value in found.items():
            # a case fsi wrote back holds them as found; a user's own value would be ignored: refused
            if key in data and not _same(data[key], value):
                raise ValueError(f"{key}: comes from mesh_file (its bounding box and mean edge): leave it out")
        return {**data, **found, "mesh_file": str(mesh_path(data["mesh_file"], info))}

    def mesh(self):
        from .. import meshfiles3d

        return meshfiles3d.load(self.mesh_file)

    def faces(self) -> tuple[str, ...]:
        return tuple(sorted(self.mesh().names))

    def label(self, face: str) -> int:
        return self.mesh().names[face]

    def default_clamped(self) -> str:
        raise ValueError(f"clamped: name the mesh's held surfaces (its physical surfaces: {', '.join(self.faces())})")

    def extent(self) -> tuple[tuple[float, float], ...]:
        return tuple((o, o + s) for o, s in zip(self.origin, self.size))

    def smallest(self) -> float:
        return min(self.size)

    def volume(self) -> float:
        return self.mesh().volume()


def _same(given, found) -> bool:
    try:
        pairs = list(zip(given, found, strict=True)) if isinstance(found, list) else [(given, found)]
        return all(abs(float(a) - b) <= 1e-12 * max(1.0, abs(b)) for a, b in pairs)
    except (TypeError, ValueError):
        return False


def mesh_path(text: str, info: ValidationInfo, key: str = "mesh_file"):
    from .. import meshfiles

    try:
        return meshfiles.resolve(text, (info.context or {}).get("base_dir"))
    except meshfiles.MeshFileError as exc:
        raise ValueError(f"{key}: {exc}") from None


def _volume(text: str, info: ValidationInfo):
    from .. import meshfiles, meshfiles3d

    path = mesh_path(text, info)
    try:
        return meshfiles3d.load(path)
    except meshfiles.MeshFileError as exc:
        raise ValueError(f"mesh_file: {exc}") from None


def _structure_shape(value) -> str | None:
    # a structure that does not name its shape is a box, or a mesh if it gives a mesh file
    if isinstance(value, dict):
        return value.get("shape", "mesh" if "mesh_file" in value else "box")
    return getattr(value, "shape", None)


Structure3Shape = Annotated[Union[Annotated[StructureBox3, Tag("box")], Annotated[StructureCylinder3, Tag("cylinder")],
                                  Annotated[StructureMesh3, Tag("mesh")]],
                            Discriminator(_structure_shape)]
STRUCTURE_SHAPES = ("box", "cylinder", "mesh")


def surface_label(face: str) -> int:
    """The FreeFEM label of a structure's surface: a face's as the fluid box's, the side's its own."""
    return STRUCTURE_SIDE_LABEL if face == STRUCTURE_SIDE else FACE_LABELS[face]


class Geometry3(Strict):
    fluid: Box3
    holes: list[Hole3] = Field(default_factory=list, max_length=100)  # labels 7.., force scalars numbered
    structure: Structure3Shape | None = None


def hole_label(index: int) -> int:
    return FIRST_HOLE_LABEL + index


def spans(hole, box: Box3) -> int | None:
    """The coordinate along which a cylinder runs from one wall of D to the opposite one (its
    ends on or beyond both), else None: such a cylinder cuts those two walls, and that is meant."""
    if not isinstance(hole, CylinderHole) or hole.along is None:
        return None
    i = hole.along
    (lo, hi), (p, q) = box.bounds[i], hole.ends()
    a, b = min(p[i], q[i]), max(p[i], q[i])
    tol = 1e-9 * max(1.0, box.size[i])
    return i if a <= lo + tol and b >= hi - tol else None


def placement_problem(hole, box: Box3) -> str | None:
    """Why a hole does not fit in D (outside it, or cutting a wall), or None."""
    ext, bounds = hole.extent(), box.bounds
    along = spans(hole, box)
    for i, ((a, b), (lo, hi)) in enumerate(zip(ext, bounds)):
        axis = "xyz"[i]
        if b <= lo or a >= hi:
            return f"lies outside the fluid box ({axis} from {a:g} to {b:g}, the box from {lo:g} to {hi:g})"
        if i == along:
            continue
        if a <= lo or b >= hi:
            return (f"cuts the box's wall ({axis} from {a:g} to {b:g}, the box from {lo:g} to {hi:g}); a hole lies "
                    "strictly inside D, but for a cylinder along x, y or z that spans D from wall to wall")
    return None


def overlap(a, b) -> bool:
    """Whether two holes' bounding boxes meet: holes are kept apart, so that every surface of the
    mesh belongs to one of them."""
    return all(x0 < y1 and y0 < x1 for (x0, x1), (y0, y1) in zip(a.extent(), b.extent()))


def structure_placement_problem(sb, box: Box3) -> str | None:
    """Why the structure does not fit in D, or None: it lies inside D and may stand on its walls
    (a building on the ground), but not outside it nor through a wall."""
    for i, ((a, b), (lo, hi)) in enumerate(zip(sb.extent(), box.bounds)):
        axis, tol = "xyz"[i], 1e-9 * max(1.0, box.size[i])
        if b <= lo + tol or a >= hi - tol:
            return f"lies outside the fluid box ({axis} from {a:g} to {b:g}, the box from {lo:g} to {hi:g})"
        if a < lo - tol or b > hi + tol:
            return f"cuts the box's wall ({axis} from {a:g} to {b:g}, the box from {lo:g} to {hi:g})"
    if all(a <= lo + 1e-9 * max(1.0, s) and b >= hi - 1e-9 * max(1.0, s)
           for (a, b), (lo, hi), s in zip(sb.extent(), box.bounds, box.size)):
        return "fills the whole fluid box: there is no fluid left"
    return None

