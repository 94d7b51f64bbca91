"""Convection: steady Navier-Stokes, by Newton's method from the Stokes solution; Newton must
have converged inside each fluid step, and history.csv and summary.json count its iterations."""

from __future__ import annotations

from .. import protocol as p
from ..formula import number
from ..newton_figures import columns, fluid_steps, listing, still_falling
from . import Effect, Finding, count, follows_structure, most


# the continuation: its first step (a quarter of the inflow), the smallest step it takes before it
# gives up, and a bound on its stages (each up to fluid.newton_max_iterations Newton steps)
RAMP_FIRST, RAMP_SMALLEST, RAMP_MAX_STAGES = 0.25, 1.0 / 64, 40


def _context(case) -> dict:
    return {
        "convection": case.effects.convection,
        "newton": {"tolerance": number(case.fluid.newton_tolerance), "max_iterations": case.fluid.newton_max_iterations,
                   # the continuation in the inflow when Newton from Stokes fails
                   "ramp_first": number(RAMP_FIRST), "ramp_smallest": number(RAMP_SMALLEST),
                   "ramp_max_stages": RAMP_MAX_STAGES, "continuation": case.fluid.newton_continuation},
        "fluid_density": number(case.fluid.density),
        # Newton from the previous iteration's flow where the unknowns keep their numbering
        "warm_start": case.effects.convection and (
            follows_structure(case) if case.fluid.warm_start is None else case.fluid.warm_start),
    }


def _after_step(case, step: str, scalars: dict, iteration: int) -> list[Finding]:
    if step != "fluid" or not case.effects.convection:
        return []
    if scalars.get(p.NEWTON_CHANGE, 0.0) > case.fluid.newton_tolerance:
        return [Finding(diagnosis(case, scalars), stop="newton_not_converged")]
    ramp = continuation(scalars)
    if ramp is not None and ramp[0] >= 1.0:  # the run goes on, and says how it got there
        return [Finding(f"convection: at iteration {iteration} Newton from the Stokes solution did not converge; a "
                        f"continuation in the inflow reached the flow in {ramp[1]} stages")]
    return []


def continuation(scalars: dict) -> tuple[float, int] | None:
    """(the fraction of the inflow reached, stages) when Newton from Stokes failed and the fluid step
    ramped the inflow; None when it needed no continuation."""
    if p.NEWTON_RAMP not in scalars:
        return None
    return scalars[p.NEWTON_RAMP], int(scalars.get(p.NEWTON_RAMP_STAGES, 0))


def diagnosis(case, scalars: dict) -> str:
    """Why the Navier-Stokes Newton stopped, with its figures and what to try."""
    steps = fluid_steps(scalars)
    fluid = case.fluid
    change = scalars.get(p.NEWTON_CHANGE, 0.0)
    text = (f"Newton's method for the Navier-Stokes step stopped after {len(steps)} iterations with a relative "
            f"update {change:.2e} above fluid.newton_tolerance {fluid.newton_tolerance:.0e}")
    re_ = reynolds(case, scalars)
    if re_ is not None:
        h = case.geometry.fluid.mesh_size * case.geometry.split_scale
        text += (f"; Reynolds number {re_['value']:.3g} (density {fluid.density:g} x mean inflow speed "
                 f"{re_['speed']:.3g} m/s x {re_['length']:g} m, {re_['length_is']}, / viscosity {fluid.viscosity:g}), "
                 f"{fluid.density * re_['speed'] * h / fluid.viscosity:.3g} on a cell of the box's mesh size {h:g} m")
    ramp = continuation(scalars)
    if steps:
        last = "" if ramp is None else " of the continuation's last stage"
        text += f"; the last steps{last} (residual |R(v)| / |R(v0)|, update |dv| / |v|): {listing(steps)}"
    if ramp is not None:
        reached = "" if re_ is None else f", Reynolds number {ramp[0] * re_['value']:.3g}"
        text += (f"; a continuation in the inflow ({ramp[1]} stages) reached {ramp[0]:.3g} of it{reached}: the mesh "
                 "carries no steady flow this Newton reaches beyond that")
        return text + ("; try a finer mesh (geometry.fluid.mesh_size, a smaller cell Reynolds number), a larger "
                       "fluid.viscosity or a smaller inflow")
    if still_falling(steps):
        return text + f"; the residual was still falling: try a larger fluid.newton_max_iterations ({fluid.newton_max_iterations} now)"
    return text + ("; Newton from the Stokes solution does not reach this flow: try a continuation in the inflow "
                   "(fluid.newton_continuation = true), a finer mesh (geometry.fluid.mesh_size, a smaller cell "
                   "Reynolds number), a larger fluid.viscosity or a smaller inflow")


def _history(fluid: dict, structure: dict) -> dict:
    return {**columns(fluid_steps(fluid), "newton"), "newton_iterations": count(fluid.get(p.NEWTON_ITERATIONS)),
            "newton_continuation": (continuation(fluid) or (None,))[0]}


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
    columns=("newton_iterations", "newton_residual", "newton_update", "newton_continuation"), history=_history,
    summary_fields=("reynolds", "newton_iterations"),
    summary=lambda case, scalars, rows: {"reynolds": reynolds(case, scalars), "newton_iterations": most(rows, "newton_iterations")},
)
