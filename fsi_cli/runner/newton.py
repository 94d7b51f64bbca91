"""What the Newton iterations inside a step report: the fluid's (Navier-Stokes) and a St.
Venant-Kirchhoff structure's. Their history columns, and the diagnosis when one stops short of
its tolerance: the figures that explain it and what to try."""

from __future__ import annotations

import re
import threading
import time
from pathlib import Path
from typing import Callable

from .. import files, protocol as p
from ..case import Case

# a residual that still falls by this factor a step is converging, only slowly: more steps may do
STILL_FALLING = 0.5
SHOWN = 4  # the last steps a diagnosis lists


def fluid_steps(scalars: dict) -> list[tuple[float, float]]:
    return p.steps(scalars, p.NEWTON_RESIDUAL, p.NEWTON_UPDATE)


def structure_steps(scalars: dict) -> list[tuple[float, float]]:
    return p.steps(scalars, p.SVK_RESIDUAL, p.SVK_UPDATE)


def columns(steps: list[tuple[float, float]], prefix: str) -> dict:
    """The history columns of one step's Newton iterations: how many, the last residual and update."""
    last = steps[-1] if steps else (None, None)
    return {f"{prefix}_iterations": len(steps) or None, f"{prefix}_residual": last[0], f"{prefix}_update": last[1]}


def continuation(scalars: dict) -> tuple[float, int] | None:
    """(the fraction of the inflow reached, stages) when Newton from Stokes failed and the fluid step
    ramped the inflow; None when it needed no continuation."""
    if p.NEWTON_RAMP not in scalars:
        return None
    return scalars[p.NEWTON_RAMP], int(scalars.get(p.NEWTON_RAMP_STAGES, 0))


def continuation_warning(scalars: dict, iteration: int) -> str | None:
    """A continuation that reached the whole inflow: the run goes on, and says how it got there."""
    ramp = continuation(scalars)
    if ramp is None or ramp[0] < 1.0:
        return None
    return (f"convection: at iteration {iteration} Newton from the Stokes solution did not converge; a "
            f"continuation in the inflow reached the flow in {ramp[1]} stages")


def _listing(steps: list[tuple[float, float]]) -> str:
    shown = steps[-SHOWN:]
    first = len(steps) - len(shown) + 1
    return "; ".join(f"{first + i}: residual {r:.1e}, update {u:.1e}" for i, (r, u) in enumerate(shown))


def _still_falling(steps: list[tuple[float, float]]) -> bool:
    tail = [r for r, _ in steps[-3:]]
    return len(tail) >= 2 and all(b < STILL_FALLING * a for a, b in zip(tail, tail[1:]))


def fluid_diagnosis(case: Case, scalars: dict, reynolds: dict | None) -> str:
    """Why the Navier-Stokes Newton stopped, with its figures and what to try."""
    steps = fluid_steps(scalars)
    fluid = case.fluid
    change = scalars.get(p.NEWTON_CHANGE, 0.0)
    text = (f"Newton's method for the Navier-Stokes step stopped after {len(steps)} iterations with a relative "
            f"update {change:.2e} above fluid.newton_tolerance {fluid.newton_tolerance:.0e}")
    if reynolds is not None:
        re_value, speed = reynolds["value"], reynolds["speed"]
        h = case.geometry.fluid.mesh_size
        text += (f"; Reynolds number {re_value:.3g} (density {fluid.density:g} x mean inflow speed {speed:.3g} m/s x "
                 f"{reynolds['length']:g} m, {reynolds['length_is']}, / viscosity {fluid.viscosity:g}), "
                 f"{fluid.density * speed * h / fluid.viscosity:.3g} on a cell of the box's mesh size {h:g} m")
    ramp = continuation(scalars)
    if steps:
        last = "" if ramp is None else " of the continuation's last stage"
        text += f"; the last steps{last} (residual |R(v)| / |R(v0)|, update |dv| / |v|): {_listing(steps)}"
    if ramp is not None:
        reached = "" if reynolds is None else f", Reynolds number {ramp[0] * reynolds['value']:.3g}"
        text += (f"; a continuation in the inflow ({ramp[1]} stages) reached {ramp[0]:.3g} of it{reached}: the mesh "
                 "carries no steady flow this Newton reaches beyond that")
        return text + ("; try a finer mesh (geometry.fluid.mesh_size, a smaller cell Reynolds number), a larger "
                       "fluid.viscosity or a smaller inflow")
    if _still_falling(steps):
        return text + f"; the residual was still falling: try a larger fluid.newton_max_iterations ({fluid.newton_max_iterations} now)"
    return text + ("; Newton from the Stokes solution does not reach this flow: try a continuation in the inflow "
                   "(fluid.newton_continuation = true), a finer mesh (geometry.fluid.mesh_size, a smaller cell "
                   "Reynolds number), a larger fluid.viscosity or a smaller inflow")


def structure_diagnosis(case: Case, scalars: dict) -> str:
    """Why the St. Venant-Kirchhoff Newton stopped, with its figures and what to try."""
    steps = structure_steps(scalars)
    st = case.structure
    change = scalars.get(p.SVK_CHANGE, 0.0)
    text = (f"Newton's method for the St. Venant-Kirchhoff structure stopped after {len(steps)} iterations with a "
            f"relative change {change:.2e} above structure.newton_tolerance {st.newton_tolerance:.0e}")
    if steps:
        text += f"; its last steps (residual |r| / |r0|, update |du| / |u|): {_listing(steps)}"
    if _still_falling(steps):
        return text + f"; the residual was still falling: try a larger structure.newton_max_iterations ({st.newton_max_iterations} now)"
    return text + ("; the load is too large for Newton from the last iterate: try coupling.relaxation below 1 "
                   "(smaller steps of the coupling), a finer structure mesh, or a smaller inflow")


# ------------------------------------------------------------------ live: the lines a running step logs
LOG_LINE = re.compile(rb"^Newton (\d{1,3}): residual (\S{1,40}), update (\S{1,40})$", re.M)
QUIET_SECONDS = 2.0  # a step done sooner prints no Newton line as it comes: its history row says it all
POLL_SECONDS = 0.5
LOG_LIMIT = 16 << 20  # a step's log: a few kB, a Newton line per step


class LogWatch:
    """While a step runs, each Newton line it writes to its log becomes a progress event
    ({"event": "newton", "step", "iteration", "newton", "residual", "update"}), once the step has
    run `quiet` seconds: a long Newton is seen step by step instead of in silence."""

    def __init__(self, log: Path, step: str, iteration: int, progress: Callable[[dict], None],
                 quiet: float = QUIET_SECONDS):
        self.log, self.step, self.iteration, self.progress, self.quiet = log, step, iteration, progress, quiet
        self._offset, self._stop = 0, threading.Event()
        self._start = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="fsi-newton-log", daemon=True)

    def __enter__(self) -> "LogWatch":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.wait(POLL_SECONDS):
            if time.monotonic() - self._start >= self.quiet:
                self.poll()

    def poll(self) -> None:
        """Report the Newton lines logged since the last poll (complete lines only)."""
        try:  # bounded, never through a link or from a FIFO, like every file fsi reads back
            data = files.read_bytes(self.log, LOG_LIMIT)[self._offset:]
        except OSError:
            return
        end = data.rfind(b"\n") + 1
        self._offset += end
        for m in LOG_LINE.finditer(data[:end]):
            try:
                residual, update = float(m[2]), float(m[3])
            except ValueError:
                continue
            self.progress({"event": "newton", "step": self.step, "iteration": self.iteration,
                           "newton": int(m[1]), "residual": residual, "update": update})
