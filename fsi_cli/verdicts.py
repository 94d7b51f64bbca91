"""A measured figure judged against its thresholds: pass, warn or fail. Both the run's checks
(validity.py) and the effects' own (physics/) judge with it, so it sits below both."""

from __future__ import annotations

from dataclasses import dataclass

PASS, WARN, FAIL = "pass", "warn", "fail"


@dataclass(frozen=True)
class Check:
    name: str
    figure: float
    warn_above: float | None   # the figure is bad above these (or below, with below=True)
    fail_above: float
    verdict: str
    message: str
    below: bool = False        # the figure is bad below its thresholds (a resolution)

    def as_dict(self) -> dict:
        return {"name": self.name, "figure": self.figure, "warn": self.warn_above, "fail": self.fail_above,
                "bad": "below" if self.below else "above", "verdict": self.verdict, "message": self.message}

    def line(self) -> str:
        return f"validity: {self.name} {self.verdict.upper()}: {self.message}"


def judge(name: str, figure: float, warn: float | None, fail: float, message: str, below: bool = False) -> Check:
    """A Check with its verdict from the figure and the thresholds."""
    worse = (lambda a, b: a < b) if below else (lambda a, b: a > b)
    verdict = FAIL if worse(figure, fail) else WARN if warn is not None and worse(figure, warn) else PASS
    return Check(name, float(figure), warn, fail, verdict, message, below)
