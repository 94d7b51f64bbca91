"""Convection: steady Navier-Stokes, by Newton's method from the Stokes solution."""

from __future__ import annotations

from .. import protocol as p
from ..formula import number
from . import Effect


# the continuation: its first step (a quarter of the inflow), the smallest step it takes before it
# gives up, and a bound on its stages (each up to fluid.newton_max_iterations Newton steps)
RAMP_FIRST, RAMP_SMALLEST, RAMP_MAX_STAGES = 0.25, 1.0 / 64, 40


def _context(case) -> dict:
    return {
        "convection": case.effects.convection,
        "newton": {"tolerance": number(case.fluid.newton_tolerance), "max_iterations": case.fluid.newton_max_iterations,
                   "residual_key": p.NEWTON_RESIDUAL, "update_key": p.NEWTON_UPDATE,
                   # the continuation in the inflow when Newton from Stokes fails
                   "ramp_key": p.NEWTON_RAMP, "ramp_stages_key": p.NEWTON_RAMP_STAGES,
                   "ramp_first": number(RAMP_FIRST), "ramp_smallest": number(RAMP_SMALLEST),
                   "ramp_max_stages": RAMP_MAX_STAGES, "continuation": case.fluid.newton_continuation},
        "fluid_density": number(case.fluid.density),
    }


EFFECT = Effect(
    name="convection", annotation=bool, default=False,
    doc="steady Navier-Stokes (Newton from the Stokes solution)",
    label=lambda on: "convection (Navier-Stokes)" if on else None,
    context=_context, fragment="effects/convection.edp.j2",
)
