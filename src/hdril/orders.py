"""Primitive orders as plain values: what a task declares and what a dataset records.

A task may run its primitives in more than one order (a primitive inserted when the start
demands it). The simulator's tasks declare the orders and the dataset schema stores them; the
two must agree on what an order means tick by tick, and neither may import the other, so the
few rules live here, on names, ids and tick counts only.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise
from typing import Literal, get_args

import numpy as np

PAD = -1  # primitive and phase id of the ticks past a shorter demo's end
# What a planner may choose from at a boundary: every primitive and "done" (the paper's), or
# only the continuations of the declared orders (``next_choices``).
PlannerOrders = Literal["free", "declared"]
PLANNER_ORDERS: tuple[str, ...] = get_args(PlannerOrders)


def order_ids(
    primitive_names: Sequence[str], orders: Sequence[Sequence[str]]
) -> tuple[tuple[int, ...], ...]:
    """Declared orders (by primitive name) as primitive ids; none declared: all, in order.

    Raises ``ValueError`` naming an unknown primitive, an empty or repeated order, or a
    primitive run twice back to back (its two runs would be one in the per-tick ids).
    """
    names = tuple(primitive_names)
    if not orders:
        return (tuple(range(len(names))),)
    ids: list[tuple[int, ...]] = []
    for order in orders:
        if not order:
            raise ValueError("a primitive sequence must name at least one primitive")
        unknown = [p for p in order if p not in names]
        if unknown:
            raise ValueError(
                f"primitive sequence {list(order)} names unknown primitive(s) {unknown}; "
                f"the task has {list(names)}"
            )
        if any(a == b for a, b in pairwise(order)):
            raise ValueError(
                f"primitive sequence {list(order)} runs a primitive twice back to back; the "
                "data could not tell the two runs apart"
            )
        ids.append(tuple(names.index(p) for p in order))
    if len(set(ids)) != len(ids):
        raise ValueError(f"primitive sequences {[list(o) for o in orders]} repeat an order")
    return tuple(ids)


def order_tick_ids(order: Sequence[int], primitive_ticks: Sequence[int]) -> np.ndarray:
    """Primitive id of every tick of a demo that runs ``order`` (its own length)."""
    lengths = [int(primitive_ticks[p]) for p in order]
    return np.repeat(np.asarray(order, dtype=np.int64), lengths)


def padded_tick_ids(order: Sequence[int], primitive_ticks: Sequence[int], ticks: int) -> np.ndarray:
    """(ticks,) primitive id of every tick of a demo that runs ``order``, PAD past its end."""
    ids = order_tick_ids(order, primitive_ticks)
    padded = np.full(ticks, PAD, dtype=np.int64)
    padded[: ids.size] = ids
    return padded


def tick_phase_ids(primitive_ids: np.ndarray, primitive_phases: Sequence[int]) -> np.ndarray:
    """The phase id of every tick's primitive; PAD ticks stay PAD."""
    phases = np.asarray(primitive_phases, dtype=np.int64)[np.maximum(primitive_ids, 0)]
    return np.where(primitive_ids == PAD, PAD, phases)


def order_name(order: Sequence[int], primitive_names: Sequence[str]) -> str:
    """An order written out: "grasp > move > ..."."""
    return " > ".join(primitive_names[p] for p in order)


def next_choices(orders: Sequence[Sequence[int]], ran: Sequence[int], done: int) -> list[int]:
    """What may follow the primitives ``ran`` so far if the run is to stay one of ``orders``:
    each order's next primitive where ``ran`` begins it, and ``done`` where an order ends there.

    Empty when ``ran`` begins none of the orders (the run has already left them).
    """
    prefix = tuple(ran)
    allowed: set[int] = set()
    for order in orders:
        if tuple(order[: len(prefix)]) != prefix:
            continue
        allowed.add(order[len(prefix)] if len(order) > len(prefix) else done)
    return sorted(allowed)
