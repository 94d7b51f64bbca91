"""Convection: steady Navier-Stokes, by Newton's method from the Stokes solution."""

from __future__ import annotations

from .. import protocol as p
from ..formula import number
from . import Effect


def _context(case) -> dict:
    return {
        "convection": case.effects.convection,
        "newton": {"tolerance": number(case.fluid.newton_tolerance), "max_iterations": case.fluid.newton_max_iterations,
                   "residual_key": p.NEWTON_RESIDUAL, "update_key": p.NEWTON_UPDATE},
        "fluid_density": number(case.fluid.density),
    }


EFFECT = Effect(
    name="convection", annotation=bool, default=False,
    doc="steady Navier-Stokes (Newton from the Stokes solution)",
    label=lambda on: "convection (Navier-Stokes)" if on else None,
    context=_context, fragment="effects/convection.edp.j2",
)
