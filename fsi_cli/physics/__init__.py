"""The effects a scene may call for: one module each, registered in one line (as meshio
registers a file format).

An effect is the whole unit: its key in the case's [effects] table (type, default), its own
table of parameters ([<name>], a pydantic model, optional), its checks of the case, what it
adds to the scripts' template context (the protocol names it writes among them), its template
fragment (templates/effects/<name>.edp.j2), its checks after each FreeFEM step (a stop or a
warning), its columns of history.csv, its fields of summary.json and its validity checks of a
finished run. The runner and the case package ask this registry, never an effect's key.

The fragment holds Jinja macros named after the hooks the scripts call, each emitting nothing
when the effect is off. The hooks, by script:

    structure_mesh           the mesh step's structure mesh, where an effect makes it (conforming)
    fluid_meshes             the fluid step's Th, Xh, Td and chi, after Ts and u^k are read (the indicator)
    mesh_declarations        after the meshes and chi (the fluid step)
    fluid_declarations       FreeFEM declarations of the fluid step (macros such as pen, totalPressure)
    fluid_load               terms (in wx, wy) added to the fluid momentum's right-hand side
    fluid_solve              after the Stokes solve of the fluid step (Picard, Newton iterations)
    fluid_load_declarations  before the fluid step assembles the structure's load
    structure_load_terms     the whole load on the structure, where an effect integrates it itself
    fluid_stress_on_structure otherwise, the fluid stress terms of that load
    load_weight              the factor of its penalization term (J under full transport)
    hole_force_terms(a1, a2) extra terms of the force on a hole
    fluid_scalars            lines written to the fluid step's scalars file
    structure_declarations   FreeFEM declarations of the structure step
    structure_load           varf terms of the structure step
    structure_scalars        lines written to the structure step's scalars file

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


def _no_findings(case, step: str, scalars: dict, iteration: int) -> list:
    return []


def _no_columns(fluid: dict, structure: dict) -> dict:
    return {}


def _no_fields(case, scalars: dict, history: list[dict]) -> dict:
    return {}


@dataclass(frozen=True)
class Finding:
    """What an effect's check after a step found: a warning, or (stop: a run status) the reason
    the run stops at that step."""
    message: str
    stop: str | None = None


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
    parameters: Any = None                     # a pydantic model: the case's [<name>] table, all keys defaulted
    # after each step ("fluid", "structure") that solved (not reused): Findings from its scalars
    after_step: Callable[[Any, str, dict, int], list] = _no_findings
    columns: tuple[str, ...] = ()              # its columns of history.csv
    history: Callable[[dict, dict], dict] = _no_columns  # their values, from an iteration's fluid and structure scalars
    summary_fields: tuple[str, ...] = ()       # its fields of summary.json
    summary: Callable[[Any, dict, list], dict] = _no_fields  # their values: from the case, the last fluid scalars, the history
    # its value when the case leaves it out (None): (value, the reason the case records, or None
    # for a value that needs no reason)
    choose: Callable[[Any], tuple] | None = None
    # does the fluid mesh follow the structure (its structure triangles are the structure mesh)?
    follows_structure: Callable[[Any], bool] = field(default=lambda case: False)
    # the fluid mesh's borders (templates.border dicts, in buildmesh's order), changed: more, or split
    fluid_borders: Callable[[Any, list], list] = field(default=lambda case, borders: borders)


REGISTRY: dict[str, Effect] = {}


def register(effect: Effect) -> Effect:
    if not effect.name.isidentifier():
        raise ValueError(f"effect name {effect.name!r} is not an identifier")
    if effect.parameters is not None and effect.parameters.model_config.get("extra") != "forbid":
        raise ValueError(f"effect {effect.name!r}: its parameters model must forbid unknown keys (extra='forbid')")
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


def after_step(case, step: str, scalars: dict, iteration: int) -> list[Finding]:
    return [f for e in effects() for f in e.after_step(case, step, scalars, iteration)]


def history_columns() -> list[str]:
    return [c for e in effects() for c in e.columns]


def history(fluid: dict, structure: dict) -> dict:
    """The effects' columns of an iteration's row: every declared column, None where not given."""
    out: dict = {}
    for e in effects():
        values = e.history(fluid, structure)
        out.update({c: values.get(c) for c in e.columns})
    return out


def summary_fields() -> list[str]:
    return [f for e in effects() for f in e.summary_fields]


def summary(case, scalars: dict, rows: list[dict]) -> dict:
    """The effects' fields of summary.json: every declared field, None where not given."""
    out: dict = {}
    for e in effects():
        values = e.summary(case, scalars, rows)
        out.update({f: values.get(f) for f in e.summary_fields})
    return out


def tables() -> dict[str, Any]:
    """The parameter tables of the effects that have one: table name -> pydantic model."""
    return {e.name: e.parameters for e in effects() if e.parameters is not None}


def most(rows: list[dict], key: str) -> int | None:
    """The largest count of inner iterations over the history rows (None when no step had any)."""
    values = [r.get(key) for r in rows if r.get(key)]
    return max(values) if values else None


def count(value) -> int | None:
    return None if value is None else int(value)


def fluid_borders(case, borders: list) -> list:
    for e in effects():
        borders = e.fluid_borders(case, borders)
    return borders


def follows_structure(case) -> bool:
    """Does the fluid mesh follow the structure? Then chi is exact and the structure's fluid mesh
    size is the structure's own."""
    return any(e.follows_structure(case) for e in effects())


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
