"""Where the time of a run goes: named wall-clock accumulators."""

from __future__ import annotations

import time
from collections import defaultdict
from contextlib import contextmanager


class Timer:
    def __init__(self):
        self.start = time.perf_counter()
        self.totals: dict[str, float] = defaultdict(float)

    @contextmanager
    def measure(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.totals[name] += time.perf_counter() - t0

    def add(self, name: str, seconds: float) -> None:
        self.totals[name] += seconds

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def snapshot(self) -> dict[str, float]:
        return dict(self.totals)
