"""The penalty law: the linear (1/eps) chi v, or the paper's power law P(v)_i = |v_i|^(alpha-1)
sgn(v_i) with 1 < alpha < 2, regularized near 0 and solved by Picard iterations."""

from __future__ import annotations

from typing import Literal

from .. import protocol as p
from ..formula import number
from . import Effect, Finding, count, most, require


def _check(case) -> None:
    if case.effects.penalty_law != "power":
        return
    require(case.has_structure, "effects.penalty_law", "a penalty law needs a penalized structure")
    require(not case.effects.convection, "effects.penalty_law",
            "the power law is solved with Stokes flow only: switch effects.convection off")
    require(case.penalization.alpha != 2.0, "penalization.alpha",
            "the power law needs 1 < alpha < 2 (alpha = 2 is the linear law)")


def _context(case) -> dict:
    pen = case.penalization
    if case.effects.penalty_law != "power" or pen is None:
        return {"power_law": None}
    return {"power_law": {"alpha": number(pen.alpha), "delta": number(pen.delta),
                          "tolerance": number(pen.picard_tolerance), "max_iterations": pen.picard_max_iterations}}


def _after_step(case, step: str, scalars: dict, iteration: int) -> list[Finding]:
    """The Picard iterations must have converged inside the fluid step."""
    pen = case.penalization
    if step != "fluid" or case.effects.penalty_law != "power" or scalars.get(p.PICARD_CHANGE, 0.0) <= pen.picard_tolerance:
        return []
    return [Finding(f"the Picard iterations of the power-law penalization stopped after "
                    f"{int(scalars.get(p.PICARD_ITERATIONS, 0))} with a relative change "
                    f"{scalars[p.PICARD_CHANGE]:.2e} above penalization.picard_tolerance {pen.picard_tolerance:.0e}",
                    stop="picard_not_converged")]


EFFECT = Effect(
    name="penalty_law", annotation=Literal["linear", "power"], default="linear",
    doc="(1/eps) chi v, or the paper's P(v) with 1 < alpha < 2",
    label=lambda value: "power-law penalization" if value == "power" else None,
    check=_check, context=_context, fragment="effects/penalty_law.edp.j2", after_step=_after_step,
    columns=("picard_iterations",), history=lambda fluid, structure: {"picard_iterations": count(fluid.get(p.PICARD_ITERATIONS))},
    summary_fields=("picard_iterations",), summary=lambda case, scalars, rows: {"picard_iterations": most(rows, "picard_iterations")},
)
