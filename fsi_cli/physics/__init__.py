"""The effects a scene may call for: one module each, registered in one line (as meshio
registers a file format).

An effect owns its key in the case's [effects] table (type, default), its checks, what it
adds to the scripts' template context, and its template fragment
(templates/effects/<name>.edp.j2): Jinja macros named after the hooks the scripts call,
each emitting nothing when the effect is off. The hooks, by script:

    mesh_declarations        after the meshes and chi are read (fluid and structure steps)
    fluid_declarations       FreeFEM declarations of the fluid step (macros such as pen, totalPressure)
    fluid_load               terms (in wx, wy) added to the fluid momentum's right-hand side
    fluid_solve              after the Stokes solve of the fluid step (Picard, Newton iterations)
    fluid_load_declarations  before the fluid step assembles the structure's load
    fluid_stress_on_structure the fluid stress terms of that load
    load_weight              the factor of its penalization term (J under full transport)
    hole_force_terms(a1, a2) extra terms of the force on a hole
    fluid_scalars            lines written to the fluid step's scalars file
    structure_declarations   FreeFEM declarations of the structure step
    structure_load           varf terms of the structure step

Adding an effect: a module here with an EFFECT, its fragment, and its name in MODULES.
This package imports nothing of the case package: effects read a validated case by duck
typing, and the case schema is built from this registry.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ..errors import CaseError


def _nothing(case) -> None:
    return None


def _no_context(case) -> dict:
    return {}


@dataclass(frozen=True)
class Effect:
    name: str                                  # its key in [effects]
    annotation: Any                            # its pydantic type
    default: Any
    doc: str
    label: Callable[[Any], str | None]         # the effect as summary.json lists it, None when off
    check: Callable[[Any], None] = _nothing    # raise CaseError naming the key
    context: Callable[[Any], dict] = _no_context
    warnings: Callable[[Any], list] = field(default=lambda case: [])
    forces_fluid: Callable[[Any], bool] = field(default=lambda case: False)  # does it set the fluid moving?
    fragment: "str | Path | None" = None       # templates/effects/<name>.edp.j2 (a Path: a file anywhere)
    # its checks of a finished run (fsi_cli/validity.py): a list of verdicts.Check, empty when they do not apply
    validity: Callable[[Any], list] = field(default=lambda outcome: [])


REGISTRY: dict[str, Effect] = {}


def register(effect: Effect) -> Effect:
    if not effect.name.isidentifier():
        raise ValueError(f"effect name {effect.name!r} is not an identifier")
    REGISTRY[effect.name] = effect
    return effect


def unregister(name: str) -> None:
    REGISTRY.pop(name, None)


def effects() -> list[Effect]:
    return list(REGISTRY.values())


def listed(case) -> list[str]:
    return [label for e in effects() if (label := e.label(getattr(case.effects, e.name))) is not None]


def check(case) -> None:
    for e in effects():
        e.check(case)


def context(case) -> dict:
    out: dict = {}
    for e in effects():
        out.update(e.context(case))
    return out


def warnings(case) -> list[str]:
    return [w for e in effects() for w in e.warnings(case)]


def validity(outcome) -> list:
    return [c for e in effects() for c in e.validity(outcome)]


def forcing(case) -> bool:
    """Does anything set the fluid moving? Without, the fluid is at rest and its step is skipped."""
    return any(e.forces_fluid(case) for e in effects())


def fragments() -> list[str]:
    return [e.fragment for e in effects() if e.fragment]


def require(condition: bool, key: str, reason: str) -> None:
    if not condition:
        raise CaseError(key, reason)


from . import convection, fluid_weight, gravity, indicator, inflow, penalty_law, transport  # noqa: E402

MODULES = (gravity, fluid_weight, inflow, convection, penalty_law, indicator, transport)
for _module in MODULES:
    register(_module.EFFECT)
