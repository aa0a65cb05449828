"""Whether a row that chooses its primitive order ran each start's true one, per execution mode.

The planner's accuracy (``planner_accuracy``) is measured at the boundaries of the open-loop
projection, where the planner reads its own predicted states. Re-planned, it reads the states
the tracking controller reached instead, which no demonstration contains; a planner right at
every open-loop boundary can still leave the task's order there, and the two modes then run
different primitives from the same checkpoints. This module counts, from the orders
``evaluation.json`` keeps per rollout, the starts that ran their true order in each mode and
where the others first left it, so that difference is measured rather than guessed. Torch-free.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

END = "end"  # what a departure names where one order ran out before the other


@dataclass(frozen=True)
class Departure:
    """Where an executed order first left the true one: the 1-based ``position``, the primitive
    the true order has there and the one that ran (:data:`END` where either had ended)."""

    position: int
    expected: str
    ran: str

    def __str__(self) -> str:
        return f"{self.expected} → {self.ran} at {self.position}"


def first_departure(true: Sequence[str], ran: Sequence[str]) -> Departure | None:
    """Where ``ran`` first differs from ``true``; None where they are the same order."""
    for position, (expected, chosen) in enumerate(zip(true, ran), start=1):
        if expected != chosen:
            return Departure(position, expected, chosen)
    if len(true) == len(ran):
        return None
    shorter = min(len(true), len(ran))
    expected = true[shorter] if len(true) > shorter else END
    chosen = ran[shorter] if len(ran) > shorter else END
    return Departure(shorter + 1, expected, chosen)


@dataclass(frozen=True)
class OrderAgreement:
    """Of ``starts`` executions with a recorded order, the ``kept`` ones that ran their start's
    true order; ``departures`` counts where the others first left it; ``mean_length`` and
    ``mean_true_length`` are the primitives run and the true orders' lengths, on average."""

    starts: int
    kept: int
    departures: Counter[Departure]
    mean_length: float
    mean_true_length: float

    @classmethod
    def of(cls, pairs: Sequence[tuple[Sequence[str], Sequence[str]]]) -> OrderAgreement | None:
        """From (true order, executed order) per start; None where no start recorded one."""
        if not pairs:
            return None
        departures: Counter[Departure] = Counter()
        for true, ran in pairs:
            departure = first_departure(true, ran)
            if departure is not None:
                departures[departure] += 1
        return cls(
            starts=len(pairs),
            kept=len(pairs) - sum(departures.values()),
            departures=departures,
            mean_length=sum(len(ran) for _, ran in pairs) / len(pairs),
            mean_true_length=sum(len(true) for true, _ in pairs) / len(pairs),
        )

    def most_common(self, k: int = 1) -> list[tuple[Departure, int]]:
        """The ``k`` most frequent first departures (ties in order of first appearance)."""
        return self.departures.most_common(k)
