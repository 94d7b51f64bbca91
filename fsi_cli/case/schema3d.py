"""A 3D case: the same case file, the fluid box with three components. Fluid scenes with holes
(Stokes and Navier-Stokes), and an elastic box structure in the flow coupled by Algorithm 1
(linear elasticity, the P0 indicator); what is not built yet in 3D is refused with one line
naming the key, before the schema, so that nothing is run wrongly.

The dimension follows geometry.fluid.origin and size: three components make the case 3D
(`is_3d`), and every formula may name z."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path
from typing import Annotated, ClassVar, Literal

from pydantic import Field, field_validator, model_validator

from .. import formula as formula_mod
from ..errors import CaseError
from . import defaults
from .geometry3d import (FACES, HOLE_SHAPES, STRUCTURE_SHAPES, CylinderHole, Geometry3, SphereHole, overlap, placement_problem,
                         structure_placement_problem)
from .schema import AUTO_EPSILON, CaseInfo, ChosenDefaults, Coupling, Output, Run, constant_names, probe_names
from .types import Finite, Flag, FormulaField, Positive, PositiveOrAuto, Strict

NOT_BUILT = "not built in 3D yet"
# the tables and keys a 2D case may hold that 3D does not build yet, with the reason
REFUSED = {
    ("geometry", "splits"): "nested splits are " + NOT_BUILT,
    ("geometry", "fluid", "mesh_file"): "mesh files are " + NOT_BUILT + " (the box and its holes are meshed by gmsh)",
    ("geometry", "fluid", "refinement"): "a refinement band is " + NOT_BUILT + " (the fluid is refined in the "
                                         "structure's box at geometry.structure.mesh_size)",
    ("geometry", "structure", "rollers"): "rollers are " + NOT_BUILT,
    ("structure", "model"): "plane_strain and plane_stress are 2D models: a 3D structure is a solid (leave model out)",
    ("structure", "rigid"): "a rigid structure is " + NOT_BUILT,
    ("coupling", "initial_displacement"): "an initial displacement is " + NOT_BUILT + " (u^0 = 0)",
    ("fluid", "newton_continuation"): "the inflow continuation is " + NOT_BUILT,
    ("fluid", "warm_start"): "a warm start is " + NOT_BUILT,
}
EFFECTS_3D = ("inflow", "convection", "gravity", "fluid_weight", "penalty_law")
PENALIZATION_3D = ("epsilon", "alpha", "delta", "picard_tolerance", "picard_max_iterations")


def is_3d(data) -> bool:
    """Whether a parsed case file describes a box in R^3 (three components of its origin or size)."""
    try:
        fluid = data["geometry"]["fluid"]
        return any(isinstance(fluid.get(k), list) and len(fluid[k]) == 3 for k in ("origin", "size"))
    except (KeyError, TypeError, AttributeError):
        return False


def refuse_3d_only(data: dict, source: str | None) -> None:
    """A CaseError for a key that only a 3D case takes, in a 2D one."""
    out = data.get("output") if isinstance(data, dict) else None
    if isinstance(out, dict) and "slice" in out:
        raise CaseError("output.slice", "a slice plane is for 3D scenes (a 2D scene's pictures show its whole plane)",
                        source)


def refuse_unbuilt(data: dict, source: str | None) -> None:
    """A CaseError for the first key this slice does not build in 3D."""
    fluid = data["geometry"]["fluid"]
    lengths = {k: len(fluid[k]) for k in ("origin", "size") if isinstance(fluid.get(k), list)}
    if len(set(lengths.values())) > 1:
        odd, other = sorted(lengths, key=lengths.get, reverse=True)
        raise CaseError(f"geometry.fluid.{odd}", f"has {lengths[odd]} components and geometry.fluid.{other} "
                                                 f"{lengths[other]}: give 2 of each (a box in R^2) or 3 of each (in R^3)",
                        source)
    for path, reason in REFUSED.items():
        node = data
        for part in path:
            node = node.get(part) if isinstance(node, dict) else None
        if node is not None and node != {} and node is not False:
            raise CaseError(".".join(path), reason, source)
    effects = data.get("effects")
    if isinstance(effects, dict):
        if effects.get("fluid_weight") == "body":
            raise CaseError("effects.fluid_weight", "'body' (the weight as a body force of the flow) is " + NOT_BUILT
                            + ": 'hydrostatic' takes it into a known pressure, which the structure feels", source)
        for name, value in effects.items():
            if name not in EFFECTS_3D and value not in (False, None, "off", "none"):
                what = "the conforming indicator" if name == "indicator" and value == "conforming" else f"effect {name!r}"
                raise CaseError(f"effects.{name}", f"{what} is {NOT_BUILT} (3D has: {', '.join(EFFECTS_3D)})", source)
    structure = data.get("structure")
    drawn = data["geometry"].get("structure")
    if (structure is None) != (drawn is None):
        raise CaseError("structure" if structure is None else "geometry.structure",
                        "geometry.structure needs [structure] (its material)" if structure is None else
                        "[structure] needs geometry.structure (its box)", source)
    shape = (data.get("geometry") or {}).get("structure", {}) if isinstance(data.get("geometry"), dict) else {}
    if isinstance(shape, dict) and shape.get("shape", "box") not in STRUCTURE_SHAPES:
        raise CaseError("geometry.structure.shape", f"a 3D structure is a box, a cylinder or a mesh_file (got "
                        f"{shape.get('shape')!r}; other shapes are " + NOT_BUILT + ")", source)
    penalization = data.get("penalization")
    if isinstance(penalization, dict):
        for key in penalization:
            if key not in PENALIZATION_3D:
                raise CaseError(f"penalization.{key}", f"3D takes penalization.{', '.join(PENALIZATION_3D)} (the "
                                "regularized indicator is " + NOT_BUILT + ")", source)
    run = data.get("run")
    if isinstance(run, dict) and run.get("resident"):
        raise CaseError("run.resident", "the resident process is " + NOT_BUILT + " (a 3D fluid scene is one step)", source)
    holes = (data.get("geometry") or {}).get("holes") if isinstance(data.get("geometry"), dict) else None
    if isinstance(holes, list):
        for i, h in enumerate(holes):
            if isinstance(h, dict) and h.get("shape") not in HOLE_SHAPES:
                raise CaseError(f"geometry.holes.{i}.shape", f"must be one of {', '.join(HOLE_SHAPES)} in 3D "
                                f"(got {h.get('shape')!r}; circles and polygons are 2D holes)", source)
            if isinstance(h, dict) and h.get("condition", "no_slip") != "no_slip":
                raise CaseError(f"geometry.holes.{i}.condition", "a hole's velocity condition is " + NOT_BUILT, source)


class BoundaryCondition3(Strict):
    type: Literal["velocity", "no_slip", "outflow"]
    x: FormulaField | None = None
    y: FormulaField | None = None
    z: FormulaField | None = None

    @model_validator(mode="after")
    def _components(self):
        if self.type == "velocity":
            missing = [c for c in "xyz" if getattr(self, c) is None]
            if missing:
                raise ValueError("a velocity condition in 3D needs the components x, y and z "
                                 f"(missing: {', '.join(missing)})")
        elif any(getattr(self, c) is not None for c in "xyz"):
            raise ValueError(f"a {self.type!r} condition takes no x, y or z")
        return self


class Fluid3(Strict):
    viscosity: Positive  # dynamic, rho nu
    density: Positive
    element: Literal["P1b", "P2"] | None = None  # on tetrahedra: P1b3d/P1 or Taylor-Hood P2/P1 (docs/3d.md)
    newton_tolerance: Positive = 1e-10
    newton_max_iterations: Annotated[int, Field(strict=True, ge=1, le=100)] = 20
    reference_length: Positive | None = None  # for the Reynolds number (default: the first hole's diameter)
    hydrostatic_reference_y: Finite | None = None  # where the hydrostatic pressure is 0 (default: the box's bottom)
    boundary: dict[str, BoundaryCondition3]

    @field_validator("boundary")
    @classmethod
    def _faces(cls, value):
        bad = [k for k in value if k not in FACES]
        if bad:
            raise ValueError(f"{bad[0]!r} is not a face of the box (faces: left x-, right x+, bottom y-, top y+, "
                             "front z-, back z+)")
        missing = [k for k in FACES if k not in value]
        if missing:
            raise ValueError(f"no condition for the face(s) {', '.join(missing)} (every face needs one)")
        return value


class Effects3(Strict):
    """The physics a 3D scene calls for: the given velocities, convection (Navier-Stokes), the
    structure's weight rho_S g, and the fluid's as a hydrostatic pressure the structure feels."""

    inflow: Flag = False
    convection: Flag = False
    gravity: Flag = False
    fluid_weight: Literal["off", "hydrostatic"] = "off"
    penalty_law: Literal["linear", "power"] = "linear"

    def named(self) -> list[str]:
        """The effects that are on, by name (the fluid's weight with its mode, the power law)."""
        on = [e for e in ("inflow", "convection", "gravity") if getattr(self, e)]
        return (on + ([f"fluid weight ({self.fluid_weight})"] if self.fluid_weight != "off" else [])
                + (["power-law penalization"] if self.penalty_law == "power" else []))


class Structure3(Strict):
    """An elastic solid on tetrahedra (P1 or P2), linear or St. Venant-Kirchhoff: lambda and mu
    from E and nu, no plane model. element and law left out are chosen (case/defaults.py)."""

    young_modulus: Positive
    poisson_ratio: Annotated[float, Field(strict=True, ge=0, lt=0.5, allow_inf_nan=False)]
    density: Positive
    element: Literal["P1", "P2"] | None = None
    law: Literal["linear", "saint_venant_kirchhoff"] | None = None
    newton_tolerance: Positive = 1e-10     # saint_venant_kirchhoff: stop Newton when |du| / |u| is below this
    newton_max_iterations: Annotated[int, Field(strict=True, ge=1, le=100)] = 20

    def lame(self) -> tuple[float, float]:
        e, nu = self.young_modulus, self.poisson_ratio
        return e * nu / ((1 + nu) * (1 - 2 * nu)), e / (2 * (1 + nu))


class Penalization3(Strict):
    # "auto": AUTO_EPSILON h^2 / mu_F as in 2D, h the fluid's mesh size in the structure's box
    epsilon: PositiveOrAuto = "auto"
    # the paper's power law (effects.penalty_law = "power"), as in 2D: P(v)_i = |v_i|^(alpha-1) sgn(v_i)
    # regularized near 0 as v_i (v_i^2 + delta^2)^((alpha-2)/2), solved by Picard iterations
    alpha: Annotated[float, Field(strict=True, gt=1, le=2, allow_inf_nan=False)] = 2.0
    delta: Positive = 1e-6
    picard_tolerance: Positive = 1e-8
    picard_max_iterations: Annotated[int, Field(strict=True, ge=1, le=500)] = 50


class Slice(Strict):
    """The plane the flow picture shows: normal to x, y or z, at a coordinate along that axis
    (left out: the structure's centre along it, else the box's middle)."""

    normal: Literal["x", "y", "z"] = "z"
    at: Finite | None = None


class Probe3(Strict):
    point: tuple[Finite, Finite, Finite]
    field: Literal["displacement", "velocity", "pressure"]

    @field_validator("point", mode="before")
    @classmethod
    def _three(cls, value):
        # a 2D point in a 3D case: said as such, not as a missing third item
        if isinstance(value, (list, tuple)) and len(value) != 3:
            raise ValueError(f"a point of a 3D case has three components (x, y, z), not {len(value)}")
        return value


def probe_columns3(name: str, field: str) -> list[str]:
    """A 3D probe's history and study columns: a pressure one, or a vector's three components."""
    return [f"probe_{name}"] if field == "pressure" else [f"probe_{name}_{c}" for c in "xyz"]


class Output3(Output):
    slice: Slice = Field(default_factory=Slice)


class Coupling3(Coupling):
    initial_displacement: None = None  # u^0 = 0 (refused before the schema when given)


class Case3D(ChosenDefaults):
    case: CaseInfo
    constants: dict[str, Finite] = Field(default_factory=dict, max_length=1000)
    # y is up, as in 2D (gravity along -y, the ground is the bottom face y = y0)
    gravity: tuple[Finite, Finite, Finite] = (0.0, -9.81, 0.0)
    effects: Effects3 = Field(default_factory=Effects3)
    geometry: Geometry3
    fluid: Fluid3
    structure: Structure3 | None = None
    penalization: Penalization3 | None = None
    coupling: Coupling3 | None = None
    probes: dict[str, Probe3] = Field(default_factory=dict, max_length=1000)
    output: Output3 = Field(default_factory=Output3)
    run: Run = Field(default_factory=Run)
    dimension: ClassVar[int] = 3  # what the run and the commands ask a case, 2D or 3D

    @model_validator(mode="after")
    def _structure_tables(self):
        self._choices = defaults.choose_3d(self)
        if self.structure is None:
            for name in ("penalization", "coupling"):
                if getattr(self, name) is not None:
                    raise ValueError(f"{name}: there is no structure (geometry.structure) to {name[:-5]}e")
            return self
        if self.penalization is None:
            self.penalization = Penalization3()
        if self.coupling is None:
            choice = defaults.coupling()
            self.coupling = Coupling3(**choice.value)
            # a structure in a fluid at rest is solved once: nothing is coupled, nothing to report
            self._choices.append(choice if self.velocity_faces() else dataclasses.replace(choice, shown=False))
        return self

    @property
    def has_structure(self) -> bool:
        return self.structure is not None

    @property
    def fluid_flows(self) -> bool:
        """Whether a fluid step runs: a fluid given no velocity anywhere stays at rest (no fluid
        weight in 3D), and a structure in it is solved alone."""
        return bool(self.velocity_faces())

    def mesh_size_at_structure(self) -> float:
        """The fluid's edge length in the structure's box (gmsh's size field there)."""
        return min(self.geometry.fluid.mesh_size, self.geometry.structure.mesh_size)

    def epsilon(self) -> float:
        """penalization.epsilon, "auto" resolved by the 2D rule AUTO_EPSILON h^2 / mu_F."""
        eps = self.penalization.epsilon
        return AUTO_EPSILON * self.mesh_size_at_structure() ** 2 / self.fluid.viscosity if eps == "auto" else eps

    @field_validator("constants")
    @classmethod
    def _constant_names(cls, value):
        return constant_names(value, formula_mod.VARIABLES_3D)

    @field_validator("probes")
    @classmethod
    def _probe_names(cls, value):
        return probe_names(value)

    @property
    def name(self) -> str:
        return self.case.name

    @property
    def elastic(self) -> bool:
        return self.structure is not None

    def output_folder(self) -> Path:
        return Path(self.output.folder or f"fsi-results/{self.name}")

    def warnings(self) -> list[str]:
        return []

    def slice_plane(self) -> tuple[int, float]:
        """The flow picture's plane as (axis of its normal, coordinate): output.slice, its `at`
        left out the structure's centre along the normal (where it stands in the flow), else the box's middle."""
        axis = "xyz".index(self.output.slice.normal)
        if self.output.slice.at is not None:
            return axis, float(self.output.slice.at)
        part = self.geometry.structure or self.geometry.fluid
        return axis, part.origin[axis] + part.size[axis] / 2

    def hydrostatic_reference_y(self) -> float:
        ref = self.fluid.hydrostatic_reference_y
        return self.geometry.fluid.origin[1] if ref is None else ref

    def velocity_faces(self) -> list[str]:
        return [f for f, bc in self.fluid.boundary.items() if bc.type == "velocity"]

    def reference_length(self) -> tuple[float, str]:
        """The length of the Reynolds number: fluid.reference_length, else the first hole's
        diameter (a box's smallest side), else the box's height."""
        if self.fluid.reference_length:
            return self.fluid.reference_length, "fluid.reference_length"
        if self.geometry.holes:
            h = self.geometry.holes[0]
            if isinstance(h, (CylinderHole, SphereHole)):
                return 2 * h.radius, f"diameter of hole {h.name!r}"
            if h.shape == "step":
                return 2 * h.smallest(), f"smallest side of hole {h.name!r}'s box"
            return min(h.size), f"smallest side of hole {h.name!r}"
        return self.geometry.fluid.size[1], "the height of the fluid box"


def _smallest_is(hole) -> str:
    return {"box": "the smallest side", "step": "half the smallest side of the box"}.get(hole.shape, "the radius")


def check(case: Case3D) -> None:
    """What concerns several keys: each hole inside D and apart from the others, resolved by its
    mesh size; the face conditions as the effects say; every formula finite on its face."""
    g = case.geometry
    box = g.fluid
    if box.mesh_size > min(box.size):
        raise CaseError("geometry.fluid.mesh_size", f"{box.mesh_size:g} is larger than the box's smallest side "
                                                    f"{min(box.size):g}")
    names = set()
    for i, hole in enumerate(g.holes):
        key = f"geometry.holes.{i}"
        if hole.name in names:
            raise CaseError(f"{key}.name", f"{hole.name!r} names another hole too")
        names.add(hole.name)
        problem = placement_problem(hole, box)
        if problem:
            raise CaseError(key, f"hole {hole.name!r} {problem}")
        if hole.mesh_size > hole.smallest() * (1 + 1e-9):  # a CAD solid's box carries rounding
            raise CaseError(f"{key}.mesh_size", f"{hole.mesh_size:g} is larger than {_smallest_is(hole)} of hole "
                                                f"{hole.name!r}, {hole.smallest():.6g}: its surface would not be resolved")
        for j, other in enumerate(g.holes[:i]):
            if overlap(hole, other):
                raise CaseError(key, f"hole {hole.name!r} meets hole {other.name!r} (their bounding boxes overlap; "
                                     "holes are kept apart)")
    plane = case.output.slice
    if plane.at is not None:
        lo, hi = box.bounds["xyz".index(plane.normal)]
        if not lo < plane.at < hi:
            raise CaseError("output.slice.at", f"{plane.at:g} is outside the box along {plane.normal} "
                                               f"(the plane must cut it: {lo:g} < at < {hi:g})")
    sb = g.structure
    if sb is not None:
        problem = structure_placement_problem(sb, box)
        if problem:
            raise CaseError("geometry.structure", f"the structure {problem}")
        if sb.mesh_size > sb.smallest():
            raise CaseError("geometry.structure.mesh_size", f"{sb.mesh_size:g} is larger than the structure's "
                                                            f"smallest side {sb.smallest():g}")
        for i, hole in enumerate(g.holes):
            if overlap(sb, hole):
                raise CaseError("geometry.structure", f"the structure overlaps hole {hole.name!r} (their bounding "
                                                      "boxes meet: the structure lies in the fluid)")
    _check_probes(case)
    # a structure in a fluid at rest (no face gives a velocity) is solved alone: no fluid step
    fluid_at_rest = sb is not None and not case.velocity_faces()
    if not fluid_at_rest and not any(bc.type == "outflow" for bc in case.fluid.boundary.values()):
        raise CaseError("fluid.boundary", "a 3D scene needs an outflow face (type = \"outflow\"): with velocities "
                                          "on every face the pressure is fixed only up to a constant")
    if all(bc.type == "outflow" for bc in case.fluid.boundary.values()) and not g.holes:
        raise CaseError("fluid.boundary", "every face is an outflow and there is no hole: nothing holds the flow "
                                          "(give a face no_slip or a velocity)")
    # a power-law key away from its default does nothing under the linear law (a written-back case
    # holds every key at its default, so "set" is "changed")
    pen = case.penalization
    unused = [k for k in PENALIZATION_3D[1:] if pen and getattr(pen, k) != Penalization3.model_fields[k].default]
    if unused and case.effects.penalty_law != "power":
        raise CaseError(f"penalization.{unused[0]}", "is a key of the power law: it needs effects.penalty_law = \"power\"")
    if case.effects.penalty_law == "power":
        if not case.has_structure:
            raise CaseError("effects.penalty_law", "a penalty law needs a penalized structure")
        if case.effects.convection:
            raise CaseError("effects.penalty_law", "the power law is solved with Stokes flow only: switch effects.convection off")
        if case.penalization.alpha == 2.0:
            raise CaseError("penalization.alpha", "the power law needs 1 < alpha < 2 (alpha = 2 is the linear law)")
    if case.effects.fluid_weight != "off":
        if not case.effects.gravity:
            raise CaseError("effects.fluid_weight", "the fluid's weight needs effects.gravity = true")
        if not case.has_structure:
            raise CaseError("effects.fluid_weight", "in 3D the fluid's weight acts on a structure (its hydrostatic "
                                                    "pressure); there is none (geometry.structure)")
    velocity = case.velocity_faces()
    if velocity and not case.effects.inflow:
        raise CaseError("effects.inflow", f"the face(s) {', '.join(velocity)} give velocities: set effects.inflow = true")
    if case.effects.inflow and not velocity:
        raise CaseError("effects.inflow", "no face gives a velocity (type = \"velocity\")")
    for face in velocity:
        bc = case.fluid.boundary[face]
        for c in "xyz":
            bad = _first_bad_point(getattr(bc, c), face, box)
            if bad:
                raise CaseError(f"fluid.boundary.{face}.{c}", "not a finite number at "
                                                             f"({bad[0]:g}, {bad[1]:g}, {bad[2]:g}) on the face")


def _check_probes(case: Case3D) -> None:
    """Each probe where its field is: a fluid one in the box (its walls included) and in no hole,
    a displacement one in the structure's reference box; no two probes writing the same column."""
    g, seen = case.geometry, {}
    for name, probe in case.probes.items():
        key, point = f"probes.{name}", probe.point
        shown = "(" + ", ".join(f"{c:g}" for c in point) + ")"
        if probe.field == "displacement":
            if g.structure is None:
                raise CaseError(f"{key}.field", "a displacement probe needs a structure (geometry.structure)")
            extent, where = g.structure.extent(), "the structure's box"
        else:
            if not case.fluid_flows:
                raise CaseError(f"{key}.field", "the fluid is at rest (no face gives a velocity): no fluid step "
                                                "computes a flow to probe")
            extent, where = g.fluid.bounds, "the fluid box"
        tol = 1e-9 * max(hi - lo for lo, hi in g.fluid.bounds)
        if not all(lo - tol <= c <= hi + tol for c, (lo, hi) in zip(point, extent)):
            raise CaseError(f"{key}.point", f"{shown} is outside {where}")
        if probe.field != "displacement":
            for hole in g.holes:
                if hole.contains(point):
                    raise CaseError(f"{key}.point", f"{shown} is inside hole {hole.name!r} (no fluid there)")
        for column in probe_columns3(name, probe.field):
            if column in seen:
                raise CaseError(key, f"its column {column!r} is also a column of probe {seen[column]!r}")
            seen[column] = name


def _first_bad_point(f: formula_mod.Formula, face: str, box) -> tuple[float, float, float] | None:
    """A point of a 9 x 9 grid on the face (its edges included) where the formula is not finite."""
    axis, end = FACES[face]
    grids = [[lo + (hi - lo) * t / 8 for t in range(9)] for lo, hi in box.bounds]
    grids[axis] = [box.bounds[axis][end]]
    for x, y, z in itertools.product(*grids):
        value = f.value_at(x, y, z)
        if value is None or abs(value) > formula_mod.MAX_MAGNITUDE:
            return x, y, z
    return None
