"""Pushes: an object displaced at one tick of one primitive, drawn from a seed and recorded.

A policy that predicts the whole episode from its first state cannot react to a disturbance, and
on an undisturbed task re-planning has nothing to recover from. A push (evaluation only) makes
that difference measurable: the object is moved once, in the middle of execution, and whoever
reads the state again at the next primitive boundary can still succeed.

A task declares what may be pushed (``Task.push_rule``); ``draw_push`` turns a seed and a start
index into one push, so the same ``--pushes`` seed disturbs every model at the same tick by the
same amount.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from hdril.sim.geometry import quaternion_multiply, yaw_quaternion
from hdril.sim.scene import BimanualScene


@dataclass(frozen=True)
class PushRule:
    """What a task allows to be pushed, when, and how far.

    The object moves by a distance drawn from ``distance`` (m) in a direction drawn from
    ``direction`` (radians about world z, 0 = +x) and turns by an angle drawn from ``turn``,
    at a tick drawn uniformly over the executions of the ``primitives`` named.
    """

    entity: str
    primitives: tuple[str, ...]
    distance: tuple[float, float]
    direction: tuple[float, float] = (-math.pi, math.pi)
    turn: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if not self.primitives:
            raise ValueError("a push rule needs at least one primitive to push during")
        for name in ("distance", "direction", "turn"):
            low, high = getattr(self, name)
            if low > high:
                raise ValueError(f"push {name} range ({low}, {high}) has low > high")
        if self.distance[0] < 0:
            raise ValueError(f"push distance must be non-negative, got {self.distance}")


@dataclass(frozen=True)
class Push:
    """One displacement of ``entity`` before tick ``tick`` (0-based) of primitive ``primitive``."""

    primitive: int
    tick: int
    entity: str
    dx: float
    dy: float
    dyaw: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Push:
        return cls(**values)


def push_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of start ``index``'s push under push seed ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))


def draw_push(
    rule: PushRule,
    primitive_names: tuple[str, ...],
    primitive_ticks: tuple[int, ...],
    rng: np.random.Generator,
) -> Push:
    """One push under ``rule``: a uniform tick over the named primitives, then its size."""
    unknown = [p for p in rule.primitives if p not in primitive_names]
    if unknown:
        raise ValueError(
            f"push rule names unknown primitive(s) {unknown}; the task has {list(primitive_names)}"
        )
    indices = [primitive_names.index(p) for p in rule.primitives]
    slots = [(i, t) for i in indices for t in range(primitive_ticks[i])]
    primitive, tick = slots[int(rng.integers(len(slots)))]
    distance = rng.uniform(*rule.distance)
    direction = rng.uniform(*rule.direction)
    turn = rng.uniform(*rule.turn)
    return Push(
        primitive,
        tick,
        rule.entity,
        float(distance * math.cos(direction)),
        float(distance * math.sin(direction)),
        float(turn),
    )


def apply_push(scene: BimanualScene, body: int, push: Push) -> None:
    """Displace ``body`` by the push (about its own vertical axis for the turn), at rest."""
    position, orientation = scene.body_pose(body)
    moved = position + np.array([push.dx, push.dy, 0.0])
    turned = quaternion_multiply(yaw_quaternion(push.dyaw), orientation)
    scene.place_body(body, moved, turned)
