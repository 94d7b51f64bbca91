"""The figures a Newton loop inside a FreeFEM step writes (its steps' residuals and updates):
read from a step's scalars, listed for a diagnosis, and turned into history columns. Shared by
the fluid's Navier-Stokes Newton (physics/convection.py) and a St. Venant-Kirchhoff structure's
(runner/newton.py)."""

from __future__ import annotations

from . import protocol as p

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


def listing(steps: list[tuple[float, float]]) -> str:
    shown = steps[-SHOWN:]
    first = len(steps) - len(shown) + 1
    return "; ".join(f"{first + i}: residual {r:.1e}, update {u:.1e}" for i, (r, u) in enumerate(shown))


def still_falling(steps: list[tuple[float, float]]) -> bool:
    tail = [r for r, _ in steps[-3:]]
    return len(tail) >= 2 and all(b < STILL_FALLING * a for a, b in zip(tail, tail[1:]))
