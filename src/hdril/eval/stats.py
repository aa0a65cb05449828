"""Success rates with confidence intervals (the trajectory errors are ``hdril.models.metrics``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

Z_95 = 1.959963984540054  # two-sided 95 % normal quantile


@dataclass(frozen=True)
class Rate:
    """Successes out of trials with a 95 % Wilson score interval."""

    successes: int
    trials: int

    @property
    def rate(self) -> float:
        return self.successes / self.trials if self.trials else float("nan")

    @property
    def ci95(self) -> tuple[float, float]:
        return wilson_interval(self.successes, self.trials)

    def to_dict(self) -> dict[str, object]:
        low, high = self.ci95
        return {
            "successes": self.successes,
            "trials": self.trials,
            "rate": self.rate,
            "ci95": [low, high],
        }


@dataclass(frozen=True)
class RepeatedRate:
    """Each start executed ``executions`` times, jittered (``hdril.control.jitter``): the mean over
    starts of each start's success fraction, with a 95 % interval.

    The interval is Wilson's at the number of starts, applied to that mean. A start's fraction
    lies in [0, 1], so its variance over starts is at most p(1 - p), that of a single outcome:
    the interval is conservative. ``unsettled`` counts the starts whose executions disagree.
    """

    executions: int
    jitter_m: float
    starts: int
    successes: int  # over every execution of every start
    unsettled: int

    @property
    def rate(self) -> float:
        return self.successes / (self.starts * self.executions) if self.starts else float("nan")

    @property
    def ci95(self) -> tuple[float, float]:
        return wilson_interval(self.successes / self.executions, self.starts)

    @classmethod
    def from_outcomes(cls, outcomes: Sequence[Sequence[bool]], jitter_m: float) -> RepeatedRate:
        """From each start's outcomes, one per execution (every start the same count)."""
        counts = {len(o) for o in outcomes}
        if len(counts) > 1:
            raise ValueError(f"every start needs the same number of executions, got {counts}")
        executions = counts.pop() if counts else 1
        if executions < 1:
            raise ValueError("a start needs at least one execution")
        return cls(
            executions=executions,
            jitter_m=float(jitter_m),
            starts=len(outcomes),
            successes=sum(sum(bool(x) for x in o) for o in outcomes),
            unsettled=sum(len({bool(x) for x in o}) > 1 for o in outcomes),
        )

    def to_dict(self) -> dict[str, object]:
        low, high = self.ci95
        return {
            "executions": self.executions,
            "jitter_m": self.jitter_m,
            "starts": self.starts,
            "successes": self.successes,
            "unsettled": self.unsettled,
            "rate": self.rate,
            "ci95": [low, high],
        }


def wilson_interval(successes: float, trials: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval: well-behaved at 0 % and 100 %, unlike the normal approximation.

    ``successes`` may be fractional: a sum of per-start success fractions (``RepeatedRate``).
    """
    if trials <= 0:
        return 0.0, 1.0  # no trials: nothing is known
    if not 0 <= successes <= trials:
        raise ValueError(f"successes {successes} outside [0, {trials}]")
    p = successes / trials
    denominator = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    low = 0.0 if successes == 0 else max(0.0, centre - half)  # exact at the ends, no rounding
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return low, high
