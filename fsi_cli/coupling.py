"""The fixed-point update of Algorithm 1 (numpy only).

The structure step maps the current iterate u^k to a new displacement
u~^(k+1). An update rule turns that into the next iterate u^(k+1). The
paper's Algorithm 1 takes u^(k+1) = u~^(k+1) (the plain fixed point);
relaxation and quasi-Newton rules plug in behind the same interface.
"""

from __future__ import annotations

import numpy as np


class Plain:
    """u^(k+1) = u~^(k+1): the paper's Algorithm 1."""

    name = "none"

    def update(self, current: np.ndarray, proposed: np.ndarray) -> np.ndarray:
        return np.array(proposed, dtype=float, copy=True)

    def info(self) -> dict:
        return {"relaxation": 1.0}


def make(method: str = "none") -> Plain:
    if method == "none":
        return Plain()
    raise ValueError(f"unknown coupling method {method!r}")
