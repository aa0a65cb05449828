"""Target jitter: every commanded gripper position moved by a seeded draw far below any error.

The tasks' contacts are chaotic: moving every target of a projection by a micrometre (a normal
draw of 1e-6 m) turned 12-16 % of the wide peg-in-hole's open-loop outcomes, for the replayed
demonstrations as for a model's (``docs/results/peg_in_hole_wide.md``), and left one start in
five of the faithful task's replayed demonstrations unsettled over five executions
(``docs/results/peg_in_hole.md``). One execution per
start is then one draw of a coin whose bias is what a comparison wants. Executing each start
several times, each time jittered by its own seeded draw, estimates that bias; the jitter is
small enough that no model could be told apart by it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DEFAULT_JITTER_M = 1e-6


@dataclass(frozen=True)
class TargetJitter:
    """A normal draw of standard deviation ``scale_m`` (metres) added to each commanded gripper
    position coordinate, from a generator seeded with ``seed``.

    The draws are taken in execution order, tick after tick, so a re-planned rollout (several
    ``run`` calls after one ``reset``) is jittered as reproducibly as an open-loop one.
    """

    seed: int
    scale_m: float = DEFAULT_JITTER_M

    def __post_init__(self) -> None:
        if not (math.isfinite(self.scale_m) and self.scale_m > 0):
            raise ValueError(
                f"jitter scale must be a positive number of metres, got {self.scale_m}"
            )
        if not 0 <= self.seed < 2**63:
            raise ValueError(f"jitter seed must be between 0 and 2**63 - 1, got {self.seed}")

    def generator(self) -> np.random.Generator:
        return np.random.default_rng(self.seed)


def execution_jitter(seed: int, index: int, execution: int, scale_m: float) -> TargetJitter | None:
    """The jitter of execution ``execution`` of start ``index`` under evaluation seed ``seed``.

    Execution 0 is the prediction as it is (None), so a repeated evaluation's first execution is
    the single-execution evaluation's, outcome for outcome.
    """
    if execution < 0:
        raise ValueError(f"execution must be non-negative, got {execution}")
    if execution == 0:
        return None
    sequence = np.random.SeedSequence(seed, spawn_key=(index, execution))
    return TargetJitter(int(sequence.generate_state(1, np.uint64)[0] >> 1), scale_m)
