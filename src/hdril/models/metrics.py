"""The paper's trajectory error: per tick, the L2 norm over both grippers' xyz together, in cm,
averaged (mean and one standard deviation) over the ticks of each primitive, or of each phase.

The pure functions are what the tests check against a hand computation; ``GroupedError`` wraps
them as a torchmetrics ``Metric`` so the sums are reduced across DDP processes before the
mean and standard deviation are taken.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor
from torchmetrics import Metric

METRES_TO_CM = 100.0


def tick_error_cm(pred: Tensor, target: Tensor, position_indices: Sequence[int]) -> Tensor:
    """(..., T, F) states in metres -> (..., T) Euclidean distance of the selected xyz, in cm.

    All selected features go into one norm (both grippers together), as in the original code.
    """
    idx = list(position_indices)
    diff = pred[..., idx] - target[..., idx]
    return diff.square().sum(dim=-1).sqrt() * METRES_TO_CM


def grouped_sums(errors: Tensor, groups: Tensor, num_groups: int) -> tuple[Tensor, Tensor, Tensor]:
    """Per group: count, sum and sum of squares of ``errors`` (any shape, same as ``groups``)."""
    e = errors.reshape(-1).double()
    g = groups.reshape(-1).long()
    count = torch.zeros(num_groups, dtype=torch.float64, device=e.device).index_add_(
        0, g, torch.ones_like(e)
    )
    total = torch.zeros_like(count).index_add_(0, g, e)
    squares = torch.zeros_like(count).index_add_(0, g, e.square())
    return count, total, squares


def mean_std_from_sums(count: Tensor, total: Tensor, squares: Tensor) -> tuple[Tensor, Tensor]:
    """Mean and population standard deviation (ddof 0); NaN for an empty group."""
    mean = total / count
    var = (squares / count - mean.square()).clamp_min(0.0)
    return mean, var.sqrt()


def grouped_error(errors: Tensor, groups: Tensor, num_groups: int) -> tuple[Tensor, Tensor]:
    """Mean and standard deviation of ``errors`` per group id in ``[0, num_groups)``."""
    return mean_std_from_sums(*grouped_sums(errors, groups, num_groups))


class GroupedError(Metric):
    """Accumulates per-group error sums over batches (and processes); ``compute`` -> mean, std.

    ``compute`` also returns the mean over all ticks as a last entry, so the result has
    ``num_groups + 1`` entries.
    """

    full_state_update = False

    def __init__(self, num_groups: int) -> None:
        super().__init__()
        self.num_groups = num_groups
        for name in ("count", "total", "squares"):
            self.add_state(name, torch.zeros(num_groups, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, errors: Tensor, groups: Tensor) -> None:  # type: ignore[override]
        count, total, squares = grouped_sums(errors, groups, self.num_groups)
        self.count += count
        self.total += total
        self.squares += squares

    def compute(self) -> tuple[Tensor, Tensor]:  # type: ignore[override]
        sums = [torch.cat([s, s.sum().reshape(1)]) for s in (self.count, self.total, self.squares)]
        return mean_std_from_sums(*sums)
