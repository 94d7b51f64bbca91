"""Convection: steady Navier-Stokes, by Newton's method from the Stokes solution; Newton must
have converged inside each fluid step, and history.csv and summary.json count its iterations."""

from __future__ import annotations

from .. import protocol as p
from ..formula import number
from . import Effect, Finding, count, follows_structure, most


def _context(case) -> dict:
    return {
        "convection": case.effects.convection,
        "newton": {"tolerance": number(case.fluid.newton_tolerance), "max_iterations": case.fluid.newton_max_iterations},
        "fluid_density": number(case.fluid.density),
        # Newton from the previous iteration's flow where the unknowns keep their numbering
        "warm_start": case.effects.convection and (
            follows_structure(case) if case.fluid.warm_start is None else case.fluid.warm_start),
    }


def _after_step(case, step: str, scalars: dict, iteration: int) -> list[Finding]:
    if step != "fluid" or not case.effects.convection:
        return []
    change = scalars.get(p.NEWTON_CHANGE, 0.0)
    if change <= case.fluid.newton_tolerance:
        return []
    return [Finding(f"Newton's method for the Navier-Stokes step stopped after {int(scalars.get(p.NEWTON_ITERATIONS, 0))} "
                    f"iterations with a relative update {change:.2e} above fluid.newton_tolerance "
                    f"{case.fluid.newton_tolerance:.0e}", stop="newton_not_converged")]


def reynolds(case, scalars: dict) -> dict | None:
    """The Reynolds number rho U L / mu, U the mean inflow speed the fluid step measured."""
    if p.INFLOW_MEAN_SPEED not in scalars:
        return None
    if case.fluid.reference_length:
        length, what = case.fluid.reference_length, "fluid.reference_length"
    elif case.geometry.holes:
        hole = case.geometry.holes[0]
        x0, x1, y0, y1 = hole.bounds
        length = 2 * hole.radius if hole.shape == "circle" else y1 - y0
        what = f"{'diameter' if hole.shape == 'circle' else 'height'} of hole {hole.name!r}"
    elif case.has_structure:
        length, what = min(case.geometry.structure.size), "the structure's smaller side (or diameter)"
    else:
        length, what = case.geometry.fluid.size[1], "the height of the fluid box"
    speed = scalars[p.INFLOW_MEAN_SPEED]
    return {"value": case.fluid.density * speed * length / case.fluid.viscosity,
            "speed": speed, "speed_is": "mean normal inflow speed", "length": length, "length_is": what}



EFFECT = Effect(
    name="convection", annotation=bool, default=False,
    doc="steady Navier-Stokes (Newton from the Stokes solution)",
    label=lambda on: "convection (Navier-Stokes)" if on else None,
    context=_context, fragment="effects/convection.edp.j2", after_step=_after_step,
    columns=("newton_iterations",), history=lambda fluid, structure: {"newton_iterations": count(fluid.get(p.NEWTON_ITERATIONS))},
    summary_fields=("reynolds", "newton_iterations"),
    summary=lambda case, scalars, rows: {"reynolds": reynolds(case, scalars), "newton_iterations": most(rows, "newton_iterations")},
)
