"""Chained prediction along each demo's own primitive order.

A Multi predictor (learned or closed-form) predicts a trajectory one primitive window at a
time, in the order the demo runs its primitives. Data may hold several orders (a primitive
inserted when the start demands it), so a batch is split by order, each group chained along
its own, and the shorter orders padded by holding their last state, as the dataset pads them.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from hdril.data.spec import DataSpec
from hdril.errors import HdrilError

Bounds = list[tuple[int, int, int]]  # (primitive, start, end) of each primitive of an order


def by_sequence(
    spec: DataSpec,
    observed: Tensor,
    sequence: Tensor | None,
    chain: Callable[[Tensor, Bounds], Tensor],
) -> Tensor:
    """``chain`` (seed states, an order's (primitive, start, end) bounds) -> its trajectory,
    run for the rows of each primitive order in ``sequence`` (B,) and padded to the longest
    order by holding the last state: the whole trajectories (B, T, F), observed states first."""
    b = observed.shape[0]
    if sequence is None:
        sequence = torch.zeros(b, dtype=torch.long, device=observed.device)
    sequence = torch.as_tensor(sequence, dtype=torch.long, device=observed.device)
    out = observed.new_empty(b, spec.num_ticks, observed.shape[-1])
    for s in sorted(set(sequence.tolist())):
        if not 0 <= s < spec.num_sequences:
            raise HdrilError(
                f"primitive order {s} is not one of the {spec.num_sequences} the data declares"
            )
        rows = (sequence == s).nonzero().squeeze(1)
        trajectory = chain(observed[rows], spec.sequence_bounds(s))
        missing = spec.num_ticks - trajectory.shape[1]
        if missing:
            held = trajectory[:, -1:].expand(-1, missing, -1)
            trajectory = torch.cat([trajectory, held], dim=1)
        out[rows] = trajectory.to(out.dtype)
    return out
