"""Fixed-point updates for Algorithm 1 and its convergence measures (numpy only).

The structure step maps the current iterate u^k to a proposal u~^(k+1) = S(u^k).
An update rule turns (u^k, u~^(k+1)) into the next iterate u^(k+1):

* ``none``     u^(k+1) = u~^(k+1), the paper's plain fixed point;
* ``constant`` u^(k+1) = u^k + w r^k with r^k = u~^(k+1) - u^k;
* ``aitken``   the same with Aitken's dynamic factor
               w_k = -w_(k-1) r_(k-1)^T (r_k - r_(k-1)) / |r_k - r_(k-1)|^2;
* ``iqn-ils``  interface quasi-Newton with inverse least squares (Anderson
               mixing): u^(k+1) = u~^(k+1) + W c, c = argmin |V c + r^k|, where V and W
               hold differences of residuals and of proposals from earlier iterations.

Every rule works on flat float vectors and records what it did in ``info()``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class Update:
    name = "base"

    def update(self, current: np.ndarray, proposed: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def info(self) -> dict:
        return {}

    # what a checkpoint needs to continue exactly where the rule stopped
    def state(self) -> dict[str, np.ndarray]:
        return {}

    def restore(self, state: dict[str, np.ndarray]) -> None:
        pass


class Plain(Update):
    """u^(k+1) = u~^(k+1): the paper's Algorithm 1."""

    name = "none"

    def update(self, current, proposed):
        return np.array(proposed, dtype=float, copy=True)

    def info(self):
        return {"relaxation": 1.0}


class Constant(Update):
    name = "constant"

    def __init__(self, omega: float):
        if not omega > 0:
            raise ValueError("the relaxation factor must be positive")
        self.omega = float(omega)

    def update(self, current, proposed):
        current = np.asarray(current, dtype=float)
        return current + self.omega * (np.asarray(proposed, dtype=float) - current)

    def info(self):
        return {"relaxation": self.omega}


class Aitken(Update):
    name = "aitken"

    def __init__(self, omega0: float = 0.5, bounds: tuple[float, float] | None = None):
        self.omega = float(omega0)
        self.bounds = bounds
        self.previous_residual: np.ndarray | None = None

    def update(self, current, proposed):
        current = np.asarray(current, dtype=float)
        residual = np.asarray(proposed, dtype=float) - current
        if self.previous_residual is not None:
            delta = residual - self.previous_residual
            denom = float(delta @ delta)
            # identical residuals (converged, or a piecewise-constant map): keep the factor
            if denom > 0.0:
                self.omega = -self.omega * float(self.previous_residual @ delta) / denom
        if self.bounds is not None:
            lo, hi = self.bounds
            self.omega = float(np.clip(self.omega, lo, hi))
        self.previous_residual = residual
        return current + self.omega * residual

    def info(self):
        return {"relaxation": self.omega}

    def state(self):
        out = {"omega": np.array([self.omega])}
        if self.previous_residual is not None:
            out["previous_residual"] = self.previous_residual
        return out

    def restore(self, state):
        self.omega = float(state["omega"][0])
        self.previous_residual = state.get("previous_residual")


class IQNILS(Update):
    name = "iqn-ils"

    def __init__(self, omega0: float = 0.5, max_columns: int = 10, filter_tol: float = 1e-8):
        self.omega0 = float(omega0)
        self.max_columns = int(max_columns)
        self.filter_tol = float(filter_tol)
        self.residuals: list[np.ndarray] = []   # r^i, newest last
        self.proposals: list[np.ndarray] = []   # u~^(i+1), newest last
        self.columns_used = 0
        self.dropped = 0

    def update(self, current, proposed):
        current = np.asarray(current, dtype=float)
        proposed = np.asarray(proposed, dtype=float)
        residual = proposed - current
        self.residuals.append(residual)
        self.proposals.append(proposed)
        # keep max_columns + 1 vectors, i.e. at most max_columns differences
        del self.residuals[: -(self.max_columns + 1)]
        del self.proposals[: -(self.max_columns + 1)]
        if len(self.residuals) < 2:
            self.columns_used = 0
            return current + self.omega0 * residual
        # differences newest first: V[:, j] = r^k - r^(k-1-j), the usual IQN-ILS columns
        V = np.column_stack([residual - r for r in reversed(self.residuals[:-1])])
        W = np.column_stack([proposed - p for p in reversed(self.proposals[:-1])])
        keep = qr_filter(V, self.filter_tol)
        self.dropped = V.shape[1] - len(keep)
        V, W = V[:, keep], W[:, keep]
        self.columns_used = V.shape[1]
        if self.columns_used == 0:
            return current + self.omega0 * residual
        coeffs, *_ = np.linalg.lstsq(V, -residual, rcond=None)
        return proposed + W @ coeffs

    def info(self):
        return {"relaxation": None, "iqn_columns": self.columns_used, "iqn_dropped": self.dropped}

    def state(self):
        if not self.residuals:
            return {}
        return {"residuals": np.array(self.residuals), "proposals": np.array(self.proposals)}

    def restore(self, state):
        self.residuals = list(state["residuals"]) if "residuals" in state else []
        self.proposals = list(state["proposals"]) if "proposals" in state else []


def qr_filter(V: np.ndarray, tol: float) -> list[int]:
    """Indices of the columns of V to keep: newest first, a column is dropped when the part of it
    orthogonal to the columns already kept is below tol times its own norm (near-dependent)."""
    basis: list[np.ndarray] = []
    keep: list[int] = []
    for j in range(V.shape[1]):
        v = V[:, j].astype(float)
        norm = np.linalg.norm(v)
        if norm == 0.0:
            continue
        w = v.copy()
        for q in basis:  # modified Gram-Schmidt, twice for stability
            w -= (q @ w) * q
        for q in basis:
            w -= (q @ w) * q
        rest = np.linalg.norm(w)
        if rest > tol * norm:
            basis.append(w / rest)
            keep.append(j)
    return keep


@dataclass(frozen=True)
class Settings:
    method: str = "none"
    relaxation: float = 0.5
    relaxation_bounds: tuple[float, float] | None = None
    iqn_columns: int = 10
    iqn_filter: float = 1e-8


def make(settings: Settings | str = "none") -> Update:
    if isinstance(settings, str):
        settings = Settings(method=settings)
    m = settings.method
    if m == "none":
        return Plain()
    if m == "constant":
        return Constant(settings.relaxation)
    if m == "aitken":
        return Aitken(settings.relaxation, settings.relaxation_bounds)
    if m == "iqn-ils":
        return IQNILS(settings.relaxation, settings.iqn_columns, settings.iqn_filter)
    raise ValueError(f"unknown coupling method {m!r}")


# ------------------------------------------------------------------ measures
def convergence_measure(kind: str, change: float, norm_current: float, norm_next: float,
                        first_change: float | None) -> float:
    """The number compared with the tolerance.

    * ``absolute``: |u^k - u~^(k+1)| (the paper's);
    * ``relative``: the change over max(|u^k|, |u~^(k+1)|); both zero means the change is
      zero too, so the measure is 0 and no division by zero happens;
    * ``residual``: the change over the first iteration's change (0 if that was 0).
    """
    if kind == "absolute":
        return change
    if kind == "relative":
        scale = max(norm_current, norm_next)
        return 0.0 if scale == 0.0 else change / scale
    if kind == "residual":
        if first_change is None or first_change == 0.0:
            return 0.0 if change == 0.0 else 1.0
        return change / first_change
    raise ValueError(f"unknown convergence measure {kind!r}")


def is_growing(changes: list[float], window: int) -> bool:
    """True when the change grew at each of the last `window` iterations."""
    if window < 1 or len(changes) < window + 1:
        return False
    tail = changes[-(window + 1):]
    return all(b > a for a, b in zip(tail, tail[1:]))
