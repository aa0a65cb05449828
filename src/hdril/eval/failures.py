"""Why executions failed, counted by kind.

Two rows with the same success rate can fail for different reasons: one drops a table, the
other lifts both but misses the dock. The task's success check says which, one reason per
execution, with the measured numbers in it ("table2 leg 0 only -0.000 m above the floor").
This module turns each reason into its kind by putting ``#`` for every number that is not part
of a name (``table2`` stays), and counts the kinds, so a comparison can show where each row's
failures come from. Torch-free.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass

NO_REASON = "no reason recorded"

# a number standing alone: not the digits of a name such as "table2" or "t2_lower"
_NUMBER = re.compile(r"(?<![A-Za-z0-9_.])[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?(?![A-Za-z_])")


def failure_kind(reason: str) -> str:
    """``reason`` with each standalone number replaced by ``#`` and spaces collapsed."""
    kind = " ".join(_NUMBER.sub("#", reason).split())
    return kind or NO_REASON


@dataclass(frozen=True)
class FailureKinds:
    """Of ``executions`` recorded, the ``failures`` and how many of them were of each kind."""

    executions: int
    failures: int
    kinds: Counter[str]

    @classmethod
    def of(cls, outcomes: Iterable[tuple[bool, str]]) -> FailureKinds | None:
        """From (success, reason) per execution; None where there is none."""
        executions, kinds = 0, Counter[str]()
        for success, reason in outcomes:
            executions += 1
            if not success:
                kinds[failure_kind(reason)] += 1
        if executions == 0:
            return None
        return cls(executions, sum(kinds.values()), kinds)


def ranked_kinds(tallies: Iterable[FailureKinds], limit: int) -> list[str]:
    """The ``limit`` commonest kinds over all ``tallies``, commonest first (ties by name)."""
    total = Counter[str]()
    for tally in tallies:
        total.update(tally.kinds)
    return sorted(total, key=lambda kind: (-total[kind], kind))[:limit]
