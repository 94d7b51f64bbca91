"""How far a computed quantity may be from its limit, from a sequence of refinements (mesh levels,
smaller epsilons): pure maths on numbers, no FreeFEM.

An estimate is meant to contain the true error. In the asymptotic range (three levels with a
constant ratio, monotone, observed order at least MIN_ORDER) it is Roache's grid convergence
index: the Richardson error of the finest level times a safety factor of 1.25, and for coarser
levels their distance to the extrapolated limit plus that. Outside it no limit is extrapolated:
the estimate is three times the largest of the last two changes, and the row says the sequence
is not asymptotic; a monotone but slow sequence (order below MIN_ORDER) gets the tail of a
geometric series of its observed order instead.

A knob may say the order its discretization has (`formal_order`: 2 for the mesh). An observed
order above it is an accident of errors of opposite signs cancelling at the coarse levels, not
faster convergence, so Richardson uses the formal order there (Roache; Eca & Hoekstra): a larger
order would shrink the bar below the error the finest level still carries. Two levels have no
observed order: they assume the formal order (first order without one) with a safety factor of 3,
Roache's for two grids.

Levels meshed anew by a mesher that does not hit a ratio exactly (gmsh's tetrahedra) say their
parameter as measured, h = (volume / cells)^(1/3), and the ratio changes from one level to the
next (`measured=True`): the observed order is then the root of Celik et al.'s (2008) equation for
unequal ratios, and the finest level's bar uses the finest ratio, so no ratio is assumed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MIN_ORDER = 0.5   # below this the levels are not in the asymptotic range: do not extrapolate
MAX_ORDER = 8.0   # above this the "order" is an accident of nearly equal values, not convergence
SAFETY_THREE_LEVELS = 1.25
SAFETY_FEW_LEVELS = 3.0


@dataclass(frozen=True)
class Estimate:
    value: float
    error: float | None          # estimated |value - limit|
    extrapolated: float | None   # Richardson's limit, in the asymptotic range only
    order: float | None          # observed order of the three finest levels
    asymptotic: bool
    method: str                  # richardson | slow_tail | last_changes | two_levels | one_level

    @property
    def relative_error(self) -> float | None:
        if self.error is None or self.value == 0:
            return None
        return self.error / abs(self.value)


def richardson(values: list[float], ratio: float) -> tuple[float, float] | None:
    """Extrapolated limit and order from the last three values q1, q2, q3 of a sequence whose
    parameter shrinks by `ratio` (> 1) per level; None unless they converge monotonically."""
    if len(values) < 3 or not ratio > 1:
        return None
    q1, q2, q3 = values[-3:]
    d1, d2 = q2 - q1, q3 - q2
    if d1 == 0 or d2 == 0 or (d1 > 0) != (d2 > 0) or abs(d2) >= abs(d1):
        return None
    order = math.log(abs(d1) / abs(d2)) / math.log(ratio)
    return q3 + d2 / (ratio**order - 1), order


def constant_ratio(params: list[float], rel: float = 1e-6) -> float | None:
    """The common ratio params[i] / params[i+1] of the last three parameters, if there is one."""
    if len(params) < 3 or any(p <= 0 for p in params[-3:]):
        return None
    r1, r2 = params[-3] / params[-2], params[-2] / params[-1]
    return r1 if abs(r1 - r2) <= rel * r1 and r1 > 1 else None


def richardson_unequal(values: list[float], params: list[float], iterations: int = 100,
                       tol: float = 1e-12) -> tuple[float, float] | None:
    """Extrapolated limit and order of the last three values q1, q2, q3 at parameters h1 > h2 > h3
    whose ratios differ: q = q* + C h^p gives d1/d2 = r32^p (r21^p - 1) / (r32^p - 1) for d1 = q2 - q1,
    d2 = q3 - q2, r21 = h1/h2, r32 = h2/h3, solved for p by the fixed point of Celik et al. (2008);
    None unless they converge monotonically. With equal ratios it is `richardson`."""
    if len(values) < 3 or len(params) < 3 or any(not h > 0 for h in params[-3:]):
        return None
    q1, q2, q3 = values[-3:]
    h1, h2, h3 = params[-3:]
    r21, r32 = h1 / h2, h2 / h3
    d1, d2 = q2 - q1, q3 - q2
    if not (r21 > 1 and r32 > 1) or d1 == 0 or d2 == 0 or (d1 > 0) != (d2 > 0):
        return None
    ln = math.log(abs(d1) / abs(d2))
    order = ln / math.log(r32)
    for _ in range(iterations):
        if not 0 < order <= MAX_ORDER * 4:
            return None
        new = (ln - math.log((r21**order - 1) / (r32**order - 1))) / math.log(r32)
        if abs(new - order) <= tol * max(1.0, abs(order)):
            order = new
            break
        order = new
    else:
        return None
    if not order > 0:
        return None
    return q3 + d2 / (r32**order - 1), order


def observed_orders(errors: list[float | None], params: list[float]) -> list[float | None]:
    """Order between each level and the one before: log(e_(i-1)/e_i) / log(s_(i-1)/s_i)."""
    out: list[float | None] = [None]
    for i in range(1, len(errors)):
        e0, e1, s0, s1 = errors[i - 1], errors[i], params[i - 1], params[i]
        if e0 and e1 and e0 > 0 and e1 > 0 and s0 > 0 and s1 > 0 and s0 != s1:
            out.append(math.log(e0 / e1) / math.log(s0 / s1))
        else:
            out.append(None)
    return out


def estimate(values: list[float], params: list[float], formal_order: float | None = None,
             measured: bool = False) -> list[Estimate]:
    """One Estimate per level, for levels ordered from the coarsest (largest parameter) on;
    `formal_order` caps the observed order Richardson extrapolates with. `measured`: the
    parameters are what each level's mesh has, and their ratios may differ (richardson_unequal)."""
    n = len(values)
    if n == 1:
        return [Estimate(values[0], None, None, None, False, "one_level")]
    ratio = params[-2] / params[-1] if params[-1] > 0 else 0.0
    if n == 2:
        change = abs(values[1] - values[0])
        assumed = formal_order or 1.0
        fine = SAFETY_FEW_LEVELS * change / (ratio**assumed - 1) if ratio > 1 else SAFETY_FEW_LEVELS * change
        return [Estimate(values[0], change + fine, None, None, False, "two_levels"),
                Estimate(values[1], fine, None, None, False, "two_levels")]
    common = constant_ratio(params)
    rich = richardson(values, common) if common else None
    if common is None and measured and ratio > 1 and params[-3] > params[-2]:
        common, rich = ratio, richardson_unequal(values, params)
    if rich is not None and MIN_ORDER <= rich[1] <= MAX_ORDER:
        order = rich[1]
        used = min(order, formal_order) if formal_order else order
        d2 = values[-1] - values[-2]
        limit = values[-1] + d2 / (common**used - 1)
        fine = SAFETY_THREE_LEVELS * abs(d2) / (common**used - 1)
        return [Estimate(v, abs(v - limit) + fine if i < n - 1 else fine, limit, order, True, "richardson")
                for i, v in enumerate(values)]
    if rich is not None and rich[1] > 0:
        # monotone but slow: the tail of a geometric series of the observed order is what is left
        # (x^0.2 halves its error only every 32 refinements); nothing is extrapolated
        order = max(rich[1], MIN_ORDER / 10)
        fine = SAFETY_THREE_LEVELS * abs(values[-1] - values[-2]) / (common**order - 1)
        method = "slow_tail"
    else:
        order = rich[1] if rich else None
        fine = SAFETY_FEW_LEVELS * max(abs(values[-1] - values[-2]), abs(values[-2] - values[-3]))
        method = "last_changes"
    return [Estimate(v, abs(v - values[-1]) + fine if i < n - 1 else fine, None, order, False, method)
            for i, v in enumerate(values)]
