"""The case file's tables (besides [geometry]) and the Case that holds them all.

Each table checks only its own keys; what concerns two tables is in checks.py."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, ClassVar, Literal

from pydantic import (AfterValidator, Field, PrivateAttr, create_model, field_serializer, field_validator, model_serializer,
                      model_validator)
from pydantic.fields import FieldInfo

from .. import formula as formula_mod
from .. import physics
from . import defaults
from .geometry import Displacement, Geometry, Hole
from .slurm import Slurm
from .types import Finite, Flag, FormulaField, Positive, PositiveOrAuto, SafeName, Strict, Text, folder_text, is_name


class BoundaryCondition(Strict):
    type: Literal["velocity", "no_slip", "outflow"]
    x: FormulaField | None = None
    y: FormulaField | None = None

    @model_validator(mode="after")
    def _components(self):
        if self.type == "velocity":
            missing = [c for c in ("x", "y") if getattr(self, c) is None]
            if missing:
                raise ValueError(f"a velocity condition needs both components x and y (missing: {', '.join(missing)})")
        elif self.x is not None or self.y is not None:
            raise ValueError(f"a {self.type!r} condition takes no x or y")
        return self


class Fluid(Strict):
    viscosity: Positive
    density: Positive
    element: Literal["P1b", "P2"] | None = None  # velocity element (pressure P1): the paper's P1b, or Taylor-Hood; left out: chosen
    newton_tolerance: Positive = 1e-10     # convection: stop Newton when |dv| / |v| is below this
    newton_max_iterations: Annotated[int, Field(strict=True, ge=1, le=100)] = 20
    # convection: when Newton from the Stokes solution fails, ramp the inflow up from a quarter;
    # off by default: on the coarse FSI1 flap it reached Re ~265 whatever the target and rescued
    # no run, at several times a failing step's cost (docs/physics.md)
    newton_continuation: Flag = False
    # convection: start Newton at iteration k > 0 from the flow of iteration k - 1 instead of the
    # Stokes solution (fewer Newton steps; digits change at the Newton tolerance). Default: on for
    # the conforming indicator only, so the other indicators keep their numbers.
    warm_start: Flag | None = None
    reference_length: Positive | None = None  # for the Reynolds number (default: the first hole's diameter)
    hydrostatic_reference_y: Finite | None = None
    boundary: dict[str, BoundaryCondition]


class Structure(Strict):
    rigid: Flag = False  # a fixed penalized body (u = 0): one fluid solve, no structure step
    young_modulus: Positive
    poisson_ratio: Annotated[float, Field(strict=True, ge=0, lt=0.5, allow_inf_nan=False)]
    density: Positive
    model: Literal["plane_strain", "plane_stress"] = "plane_strain"
    element: Literal["P1", "P2"] | None = None  # left out: chosen (case/defaults.py)
    # the constitutive law: the paper's linear elasticity, or St. Venant-Kirchhoff (Green-Lagrange
    # strain, solved by Newton from u^k, the fluid load a dead load on Omega_S^0): a slender
    # structure's bending is geometrically nonlinear well before its strains are large
    law: Literal["linear", "saint_venant_kirchhoff"] | None = None  # left out: chosen (case/defaults.py)
    newton_tolerance: Positive = 1e-10     # saint_venant_kirchhoff: stop Newton when |du| / |u| is below this
    newton_max_iterations: Annotated[int, Field(strict=True, ge=1, le=100)] = 20

    def lame(self) -> tuple[float, float]:
        e, nu = self.young_modulus, self.poisson_ratio
        lam = e * nu / ((1 + nu) * (1 - 2 * nu))
        mu = e / (2 * (1 + nu))
        if self.model == "plane_stress":
            lam = 2 * lam * mu / (lam + 2 * mu)
        return lam, mu


# eps = AUTO_EPSILON h^2 / mu_F for penalization.epsilon = "auto": measured on Turek-Hron FSI1 and
# CFD1 (docs/accuracy.md), where a smaller eps no longer changes the forces
AUTO_EPSILON = 1e-3


class Penalization(Strict):
    # "auto": AUTO_EPSILON h^2 / mu_F, h the fluid mesh size at the structure. The Case resolves
    # it to that number on validation, and writes "auto" back, so that a changed mesh size
    # (--set, a sweep) resolves it again.
    epsilon: PositiveOrAuto = "auto"
    _auto: bool = PrivateAttr(default=False)
    # the paper's power law P(v)_i = |v_i|^(alpha-1) sgn(v_i) (effects.penalty_law = "power"),
    # regularized near 0 as v_i (v_i^2 + delta^2)^((alpha-2)/2) and solved by Picard iterations
    alpha: Annotated[float, Field(strict=True, gt=1, le=2, allow_inf_nan=False)] = 2.0
    delta: Positive = 1e-6
    picard_tolerance: Positive = 1e-8
    picard_max_iterations: Annotated[int, Field(strict=True, ge=1, le=500)] = 50
    regularization: Positive | None = None  # mu_eps of H(j_u) (m); default: the fluid mesh size at the structure

    @property
    def auto(self) -> bool:
        return self._auto

    @field_serializer("epsilon")
    def _epsilon_as_given(self, value):
        return "auto" if self._auto else value


class Coupling(Strict):
    tolerance: Positive
    measure: Literal["absolute", "relative", "residual"] = "absolute"
    min_iterations: Annotated[int, Field(strict=True, ge=1, le=10_000)] = 1
    max_iterations: Annotated[int, Field(strict=True, ge=1, le=10_000)] = 50
    initial_displacement: Displacement = Field(default_factory=Displacement)
    method: Literal["none", "constant", "aitken", "iqn-ils"] = "none"
    relaxation: Annotated[float, Field(strict=True, gt=0, le=2, allow_inf_nan=False)] = 0.5
    relaxation_bounds: tuple[Finite, Finite] | None = None
    iqn_columns: Annotated[int, Field(strict=True, ge=1, le=100)] = 10
    iqn_filter: Annotated[float, Field(strict=True, ge=0, lt=1, allow_inf_nan=False)] = 1e-8
    divergence_window: Annotated[int, Field(strict=True, ge=1, le=1000)] = 5

    @model_validator(mode="after")
    def _ranges(self):
        if self.min_iterations > self.max_iterations:
            raise ValueError(f"min_iterations ({self.min_iterations}) is above max_iterations ({self.max_iterations})")
        if self.relaxation_bounds is not None and not self.relaxation_bounds[0] < self.relaxation_bounds[1]:
            raise ValueError("relaxation_bounds must be [lower, upper] with lower < upper")
        return self

    def settings(self):
        from ..coupling import Settings

        return Settings(self.method, self.relaxation, self.relaxation_bounds, self.iqn_columns, self.iqn_filter)


class Output(Strict):
    folder: Annotated[str, Field(strict=True, min_length=1, max_length=1024), AfterValidator(folder_text)] | None = None
    vtk_every_iteration: Flag = True
    pictures: Flag = True
    magnification: Positive | None = None  # None: chosen from the displacement (pictures.magnification_for)
    # a paper wants vector pictures; dpi is the raster's (PNG, and the shaded fields inside a PDF or SVG)
    picture_format: Literal["png", "pdf", "svg"] = "png"
    dpi: Annotated[int, Field(strict=True, ge=50, le=1200)] = 120


class Run(Strict):
    step_timeout: Annotated[float, Field(strict=True, ge=1e-3, le=1e6, allow_inf_nan=False)] = 600.0
    solver: Literal["mumps", "umfpack"] = "mumps"
    # a direct solve of a thin structure's stiffness leaves |Ax-b|/|b| near 1e-8 from round-off alone (two
    # solvers agree to every digit there): a warning is for a residual that costs digits of the answer
    residual_warning: Positive = 1e-6
    reuse_fluid: Flag = True  # skip the fluid solve when chi is the same as at the previous iteration
    # one FreeFem++ process for every step, the mesh step first (fsi_cli/resident.py); left out,
    # chosen by case/defaults.py: true where that process gives the per-step numbers
    resident: Flag | None = None
    slurm: Slurm | None = None  # where --executor slurm runs the points (fsi_cli/case/slurm.py)


class CaseInfo(Strict):
    name: SafeName
    title: Text = ""
    # published values of the case's quantities (drag, lift, probe_A_y, ...): fsi study prints
    # the true error of each level beside its estimated error
    references: dict[str, Finite] = Field(default_factory=dict, max_length=1000)
    reference: Literal["paper-section-8"] | None = None


def _effects_model() -> type[Strict]:
    """The [effects] table: one key per registered effect (fsi_cli/physics), each off unless asked."""
    def strict(annotation):  # strict applies to scalars; a Literal's choices are strict already
        return Annotated[annotation, Field(strict=True)] if annotation in (bool, int, float, str) else annotation

    fields = {e.name: (strict(e.annotation), Field(default=e.default, description=e.doc)) for e in physics.effects()}
    return create_model("Effects", __base__=Strict, __doc__="The physics a scene calls for; each is off unless asked.",
                        **fields)


Effects = _effects_model()


class Probe(Strict):
    point: tuple[Finite, Finite]
    field: Literal["displacement", "velocity", "pressure"]


def _still_chosen(value, chosen) -> bool:
    if isinstance(chosen, dict):  # a chosen table: the keys it was chosen with, unchanged
        return isinstance(value, dict) and all(value.get(k) == v for k, v in chosen.items())
    return value == chosen



def constant_names(value: dict, variables: tuple[str, ...]) -> dict:
    """A case's [constants] names: identifiers other than the formulas' variables and functions."""
    for name in value:
        if not is_name(name) or name in variables or name in formula_mod.FUNCTIONS:
            raise ValueError(f"constant name {name!r} must be an identifier other than {', '.join(variables)} "
                             "and function names")
    return value


def probe_names(value: dict) -> dict:
    """A case's [probes] names: the columns of history.csv are made of them."""
    for name in value:
        if not is_name(name):
            raise ValueError(f"probe name {name!r} must start with a letter and hold only letters, digits and _")
    return value


class ChosenDefaults(Strict):
    """A case whose numerics keys left out are chosen by fsi (case/defaults.py): the choices and
    their reasons, and the case written back with each chosen key left out again."""

    _choices: list = PrivateAttr(default_factory=list)

    @property
    def choices(self) -> list[defaults.Choice]:
        return [c for c in self._choices if c.shown]

    @model_serializer(mode="wrap")
    def _chosen_as_left_out(self, handler):
        # a chosen key is written back as left out, so that a changed scene is chosen for again;
        # one the API changed since (case.structure.element = "P1") is the user's now, and stays
        data = handler(self)
        for c in self._choices:
            *path, last = c.key.split(".")
            node = data
            for part in path:
                node = node.get(part) if isinstance(node, dict) else None
            if isinstance(node, dict) and _still_chosen(node.get(last), c.value):
                node[last] = None
        return data


class Case(ChosenDefaults):
    dimension: ClassVar[int] = 2  # what the run and the commands ask a case, 2D or 3D (schema3d.Case3D)
    case: CaseInfo
    constants: dict[str, Finite] = Field(default_factory=dict, max_length=1000)
    gravity: tuple[Finite, Finite] = (0.0, -9.81)
    effects: Effects = Field(default_factory=Effects)
    geometry: Geometry
    fluid: Fluid
    structure: Structure | None = None
    penalization: Penalization | None = None
    coupling: Coupling | None = None
    probes: dict[str, Probe] = Field(default_factory=dict, max_length=1000)
    output: Output = Field(default_factory=Output)
    run: Run = Field(default_factory=Run)

    @field_validator("probes")
    @classmethod
    def _probe_names(cls, value):
        return probe_names(value)

    @model_validator(mode="after")
    def _consistent(self):
        if (self.structure is None) != (self.geometry.structure is None):
            raise ValueError("a structure needs both [structure] and [geometry.structure] (or neither, for a fluid-only scene)")
        self._choices = defaults.choose(self)
        if self.structure is not None and self.penalization is None:
            # no [penalization]: the epsilon the mesh calls for (a value too large silently
            # misplaces the body; the choice is written back as "auto")
            self.penalization = Penalization(epsilon="auto")
        forcing = physics.forcing(self)
        if self.structure is not None and not self.structure.rigid and forcing and self.coupling is None:
            choice = defaults.coupling()
            self.coupling = Coupling(**choice.value)
            self._choices.append(choice)
        if self.structure is not None and not self.geometry.structure.clamped and not self.structure.rigid:
            raise ValueError("geometry.structure.clamped: an elastic structure needs at least one clamped side")
        if self.geometry.fluid.refinement is not None and self.structure is None:
            raise ValueError("geometry.fluid.refinement: a refinement band surrounds the structure, and there is none")
        if self.penalization is not None and self.penalization.epsilon == "auto":
            self.penalization._auto = True
            self.penalization.epsilon = AUTO_EPSILON * self.mesh_size_at_structure() ** 2 / self.fluid.viscosity
        return self

    def mesh_size_at_structure(self) -> float:
        """The fluid mesh size where the structure is: its own border segments on a conforming
        mesh, else the refinement band's, else the finer of the box's and a hole's it is clamped on;
        halved by each of geometry.splits."""
        return self._drawn_mesh_size_at_structure() * self.geometry.split_scale

    def _drawn_mesh_size_at_structure(self) -> float:
        g = self.geometry
        sb = g.structure
        if sb is None:
            return g.fluid.mesh_size
        if physics.follows_structure(self):
            return sb.mesh_size if g.fluid.refinement is None else min(sb.mesh_size, g.fluid.refinement.mesh_size)
        if g.fluid.refinement is not None:
            return g.fluid.refinement.mesh_size
        x0, x1, y0, y1 = sb.bounds
        near = [h.mesh_size for h in g.holes
                if h.bounds[0] <= x1 and x0 <= h.bounds[1] and h.bounds[2] <= y1 and y0 <= h.bounds[3]]
        return min([g.fluid.mesh_size] + near)

    @property
    def has_structure(self) -> bool:
        return self.structure is not None

    @property
    def elastic(self) -> bool:
        return self.structure is not None and not self.structure.rigid

    @field_validator("constants")
    @classmethod
    def _constant_names(cls, value):
        return constant_names(value, formula_mod.VARIABLES)

    # ------------------------------------------------------------------ derived
    @property
    def name(self) -> str:
        return self.case.name

    def output_folder(self) -> Path:
        return Path(self.output.folder or f"fsi-results/{self.name}")

    def hydrostatic_reference_y(self) -> float:
        ref = self.fluid.hydrostatic_reference_y
        return self.geometry.fluid.origin[1] if ref is None else ref

    def warnings(self) -> list[str]:
        # what the numerics make of the scene (epsilon against the mesh, chi against the
        # structure's thickness) is judged after the run, where it applies (fsi_cli/validity.py)
        return physics.warnings(self)


Hole.model_rebuild()
_OWN_TABLES = frozenset(Case.model_fields)
_effect_tables: set[str] = set()


def _set_effect_tables() -> None:
    """An effect's own table of parameters, [<effect name>], as its pydantic model has it."""
    for name in _effect_tables - set(physics.tables()):
        Case.model_fields.pop(name, None)
    _effect_tables.clear()
    for name, model in physics.tables().items():
        if name in _OWN_TABLES:
            raise ValueError(f"effect {name!r}: its parameter table would be the case's own [{name}] table")
        Case.model_fields[name] = FieldInfo(annotation=model, default_factory=model,
                                            description=f"the parameters of effects.{name}")
        _effect_tables.add(name)


_set_effect_tables()
if _effect_tables:
    Case.model_rebuild(force=True)


def rebuild_effects() -> None:
    """Make the [effects] table (and the effects' own tables) again after an effect was registered
    at run time (a plug-in or a test): the schema is built from the registry at import."""
    global Effects
    Effects = _effects_model()
    Case.model_fields["effects"] = FieldInfo(annotation=Effects, default_factory=Effects)
    _set_effect_tables()
    Case.model_rebuild(force=True)
