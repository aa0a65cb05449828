"""How a trial's validations become the one value its study compares.

A short trial validates a handful of times, and a recurrent model's validation error can swing
from one validation to the next by more than recipes differ (on the faithful peg-in-hole's
single-model study by 1–2 cm: ``docs/results/peg_in_hole.md``). The best of those few values
then rewards one lucky validation as much as a low level, and favours the recipes whose curves
swing most. The mean or the median of the last few validations measures where the recipe sits
at the end of its budget instead. The price: a curve still falling steeply at the end scores
worse than its last value, so these scores prefer a recipe that has levelled off to one that
would go lower with more steps.

Spellings (a space file's ``score:``, ``hdril sweep run --score``):

* ``best``: the best validation of the trial (the default, and what every study made before
  this option scored);
* ``mean:K`` / ``median:K``: the mean / median of the trial's last ``K`` validations (all of
  them where it ran fewer).
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from hdril.errors import HdrilError

Reduce = Literal["best", "mean", "median"]
REDUCTIONS: tuple[Reduce, ...] = ("best", "mean", "median")


@dataclass(frozen=True)
class TrialScore:
    """One way of reducing a trial's validation history to its value."""

    reduce: Reduce = "best"
    last: int | None = None  # how many of the last validations ``mean`` / ``median`` read

    def __post_init__(self) -> None:
        if self.reduce not in REDUCTIONS:
            raise HdrilError(
                f"the reduction must be one of {', '.join(REDUCTIONS)}, got {self.reduce!r}"
            )
        if self.reduce == "best" and self.last is not None:
            raise HdrilError("'best' reads every validation; it takes no count")
        if self.reduce != "best" and (
            isinstance(self.last, bool) or not isinstance(self.last, int) or self.last < 1
        ):
            raise HdrilError(
                f"{self.reduce} needs a count of validations of at least 1, "
                f"e.g. {self.reduce}:3; got {self.last!r}"
            )

    @property
    def is_default(self) -> bool:
        return self.reduce == "best"

    def spelling(self) -> str:
        """The form :func:`parse_score` reads back: ``best``, ``mean:3``, ``median:3``."""
        return "best" if self.reduce == "best" else f"{self.reduce}:{self.last}"

    def validations_read(self, history: Sequence[float]) -> int:
        """How many of ``history``'s values the score reads."""
        return len(history) if self.last is None else min(self.last, len(history))

    def of(self, history: Sequence[float], maximize: bool = False) -> float:
        """The trial's value from its validation values, oldest first."""
        if not history:
            raise ValueError("a trial with no validation has no score")
        if self.reduce == "best":
            return float(max(history) if maximize else min(history))
        tail = [float(v) for v in history[-self.validations_read(history) :]]
        if self.reduce == "mean":
            return float(statistics.fmean(tail))
        return float(statistics.median(tail))


def parse_score(value: object, where: str = "score") -> TrialScore:
    """A score from its spelling (``best``, ``mean:K``, ``median:K``), or an error naming
    ``where``."""
    if value is None:
        return TrialScore()
    if not isinstance(value, str):
        raise HdrilError(
            f"{where}: expected best, mean:K or median:K (K validations), got {value!r}"
        )
    reduce, sep, count = value.strip().partition(":")
    try:
        if not sep:
            return TrialScore(reduce)  # type: ignore[arg-type]
        try:
            last = int(count)
        except ValueError:
            raise HdrilError(
                f"the count after '{reduce}:' must be a whole number, got {count!r}"
            ) from None
        return TrialScore(reduce, last)  # type: ignore[arg-type]
    except HdrilError as exc:
        raise HdrilError(f"{where}: {exc} (expected best, mean:K or median:K)") from None
