"""What a task is: its scene objects, randomised start, scripted expert and success test.

Adding a task means one module defining a ``Task`` subclass and registering it in
``hdril.sim.tasks``; the episode runner, the dataset and the CLI read everything else (feature
names, primitive names and lengths, phases) from the class.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import asdict, dataclass
from enum import Enum
from typing import Any, ClassVar

import numpy as np

from hdril.orders import order_ids, order_name, order_tick_ids
from hdril.sim.config import build_config
from hdril.sim.primitives import TOP_DOWN, Primitive
from hdril.sim.pushes import Push, PushRule, draw_push
from hdril.sim.scene import BimanualScene, PhysicsConfig, RigConfig

POSE_COMPONENTS = ("x", "y", "z", "qx", "qy", "qz", "qw")
GRIPPER_NAMES = ("right_gripper", "left_gripper")


def check_config(
    config: Any, *, ranges: tuple[str, ...] = (), non_negative: tuple[str, ...] = ()
) -> None:
    """Reject (low, high) ranges with low > high and negative magnitudes, naming the field."""
    for name in ranges:
        low, high = getattr(config, name)
        if low > high:
            raise ValueError(f"{name} range ({low}, {high}) has low > high")
    for name in non_negative:
        if getattr(config, name) < 0:
            raise ValueError(f"{name} must be non-negative, got {getattr(config, name)}")


@dataclass(frozen=True)
class Success:
    ok: bool
    reason: str


class Grip(str, Enum):
    """The four things a gripper does during one primitive."""

    OPEN = "open"  # open on every tick
    HOLD = "hold"  # closed on every tick (keeps holding what it holds)
    CLOSE_AT_END = "close_at_end"  # open, then closed on the last ``ticks`` ticks
    RELEASE_AT_END = "release_at_end"  # closed, then open on the last ``ticks`` ticks


@dataclass(frozen=True)
class GripperAction:
    """One arm's gripper over one primitive, as declared by the task (not by demo tick index).

    Executing a predicted trajectory needs the open/close command of every tick, which a state
    trajectory does not hold; the task declares it per primitive so that it follows the
    primitive being executed. ``ticks`` is a number or the name of the task-config field that
    holds it (e.g. ``"release_ticks"``), so a configured expert and its schedule cannot drift.
    """

    kind: Grip
    ticks: int | str = 0

    def resolve(self, config: Any) -> int:
        """The number of end ticks, read from ``config`` when given by field name."""
        if not isinstance(self.ticks, str):
            return int(self.ticks)
        if not hasattr(config, self.ticks):
            raise ValueError(
                f"gripper action {self.kind.value} names no task-config field {self.ticks!r}"
            )
        return int(getattr(config, self.ticks))

    def closed(self, tick: int, length: int, end_ticks: int) -> bool:
        """Closed on ``tick`` (0-based position in the primitive) of a ``length``-tick primitive.

        Ticks past the declared length keep the last tick's state: a learned model may run a
        primitive longer than the expert did, and a grasp closed at its end stays closed.
        """
        tick = min(tick, length - 1)
        at_end = tick >= length - end_ticks
        if self.kind is Grip.OPEN:
            return False
        if self.kind is Grip.HOLD:
            return True
        if self.kind is Grip.CLOSE_AT_END:
            return at_end
        return not at_end


OPEN = GripperAction(Grip.OPEN)
HOLD = GripperAction(Grip.HOLD)


def close_at_end(ticks: int | str) -> GripperAction:
    return GripperAction(Grip.CLOSE_AT_END, ticks)


def release_at_end(ticks: int | str) -> GripperAction:
    return GripperAction(Grip.RELEASE_AT_END, ticks)


MAX_REDRAWS = 1000


def redraw_until(
    draw: Callable[[], np.ndarray], admissible: Callable[[np.ndarray], bool], *, failure: str
) -> np.ndarray:
    """The first of ``draw``'s start parameters that ``admissible`` accepts.

    A start a task's rules exclude (out of reach, colliding) is drawn again from the same
    generator, so the accepted starts stay a seeded distribution; ``failure`` says why none was
    found in ``MAX_REDRAWS`` draws.
    """
    for _ in range(MAX_REDRAWS):
        parameters = draw()
        if admissible(parameters):
            return parameters
    raise ValueError(f"no start {failure} in {MAX_REDRAWS} draws")


class Task(ABC):
    """A bimanual task: named primitives of fixed lengths, run in one of its declared orders.

    Most tasks run every primitive once, in ``primitive_names`` order. A task whose expert
    decides the order from the start (a primitive inserted past a threshold) declares the orders
    it may use in ``primitive_sequences`` and picks one per episode in ``sequence_for``; the
    dataset records which, so models and the planner learn it from the data.
    """

    name: ClassVar[str]
    object_names: ClassVar[tuple[str, ...]]
    primitive_names: ClassVar[tuple[str, ...]]
    primitive_ticks: ClassVar[tuple[int, ...]]
    phase_names: ClassVar[tuple[str, ...]]
    primitive_phases: ClassVar[tuple[int, ...]]  # phase index of each primitive
    parameter_names: ClassVar[tuple[str, ...]]  # per-demo sampled values, start offsets first
    # PhysicsConfig fields this task changes from the defaults (a tick stays 0.1 s).
    default_physics: ClassVar[dict[str, Any]] = {}
    # The task whose configs (``conf/<name>/``) and search spaces (``sweeps/<name>/``) this one
    # uses; None: its own. Models read every size from the data, so a variant of a task with the
    # same primitives shares its configs.
    config_family: ClassVar[str | None] = None
    # RigConfig fields this task changes from the defaults (e.g. more IK iterations for far reaches)
    default_rig: ClassVar[dict[str, Any]] = {}
    # (right, left) gripper action of each primitive, what the scripted expert commands; the
    # closed-loop executor follows it. Empty: the task cannot be executed from predicted states.
    gripper_schedule: ClassVar[tuple[tuple[GripperAction, GripperAction], ...]] = ()
    # What an evaluation may push, when and how far (``hdril.sim.pushes``); None: nothing.
    push_rule: ClassVar[PushRule | None] = None
    # The primitive orders the expert may run, by primitive name; empty: the one order of all
    # primitives in ``primitive_names`` order. ``sequence_for`` picks one per episode.
    primitive_sequences: ClassVar[tuple[tuple[str, ...], ...]] = ()

    def __init__(self, config: Any, rig: RigConfig | None = None) -> None:
        self.config = config
        # the rig the demos are made with: start rules that depend on the arms' placement read it
        self.rig_config = rig if rig is not None else type(self).rig()

    # -- layout, derived from the class attributes ---------------------------------------------
    @classmethod
    def entity_names(cls) -> tuple[str, ...]:
        return (*GRIPPER_NAMES, *cls.object_names)

    @classmethod
    def feature_names(cls) -> tuple[str, ...]:
        return tuple(f"{e}.{c}" for e in cls.entity_names() for c in POSE_COMPONENTS)

    @classmethod
    def configs_name(cls) -> str:
        """The folder name of this task's configs and search spaces."""
        return cls.config_family or cls.name

    @classmethod
    def sequences(cls) -> tuple[tuple[int, ...], ...]:
        """The declared primitive orders as primitive ids (indices into ``primitive_names``)."""
        return order_ids(cls.primitive_names, cls.primitive_sequences)

    @classmethod
    def order_names(cls) -> list[str]:
        """Each declared order, written out: "grasp > move > ..."."""
        return [order_name(s, cls.primitive_names) for s in cls.sequences()]

    @classmethod
    def num_ticks(cls) -> int:
        """Ticks of the longest declared order: the length every recorded demo is padded to."""
        return max(cls.sequence_ticks(s) for s in range(len(cls.sequences())))

    @classmethod
    def sequence_ticks(cls, sequence: int = 0) -> int:
        """Ticks of declared order ``sequence``."""
        return sum(cls.primitive_ticks[p] for p in cls.sequences()[sequence])

    @classmethod
    def tick_primitives(cls, sequence: int = 0) -> np.ndarray:
        """Primitive id of each tick of declared order ``sequence`` (its own length, unpadded)."""
        return order_tick_ids(cls.sequences()[sequence], cls.primitive_ticks).astype(np.int8)

    @classmethod
    def tick_phases(cls, sequence: int = 0) -> np.ndarray:
        return np.asarray(cls.primitive_phases, dtype=np.int8)[cls.tick_primitives(sequence)]

    def sequence_for(self, parameters: np.ndarray) -> int:
        """Which declared order the expert runs from the start ``parameters`` (default: the
        only one). A task with several orders decides here, from the start alone."""
        return 0

    @classmethod
    def physics(cls, overrides: dict[str, Any] | None = None) -> PhysicsConfig:
        """The task's physics: library defaults, then the task's own, then ``overrides``."""
        return build_config(PhysicsConfig, {**cls.default_physics, **(overrides or {})})

    @classmethod
    def rig(cls, overrides: dict[str, Any] | None = None) -> RigConfig:
        """The task's rig: library defaults, then the task's own, then ``overrides``."""
        return build_config(RigConfig, {**cls.default_rig, **(overrides or {})})

    def gripper_closed(self, primitive: int, tick: int) -> tuple[bool, bool]:
        """(right, left) close command on ``tick`` (0-based) of an execution of ``primitive``."""
        if len(self.gripper_schedule) != len(self.primitive_names):
            raise ValueError(
                f"task {self.name!r} declares a gripper schedule for "
                f"{len(self.gripper_schedule)} primitives, but has {len(self.primitive_names)}"
            )
        length = self.primitive_ticks[primitive]
        right, left = (
            action.closed(tick, length, action.resolve(self.config))
            for action in self.gripper_schedule[primitive]
        )
        return right, left

    def tick_gripper_closed(self, sequence: int = 0) -> np.ndarray:
        """(T, 2) int8: the schedule laid out over declared order ``sequence``."""
        rows = [
            self.gripper_closed(p, tick)
            for p in self.sequences()[sequence]
            for tick in range(self.primitive_ticks[p])
        ]
        return np.asarray(rows, dtype=np.int8).reshape(-1, 2)

    def object_body(self, entity: str) -> int:
        """The body id of object ``entity`` (one of ``object_names``)."""
        if entity not in self.object_names:
            raise ValueError(
                f"task {self.name!r} has no object {entity!r}; objects: {list(self.object_names)}"
            )
        return self.object_bodies()[self.object_names.index(entity)]

    def draw_push(self, rng: np.random.Generator) -> Push:
        """One push under the task's ``push_rule``, drawn from ``rng``."""
        if self.push_rule is None:
            raise ValueError(f"task {self.name!r} declares no pushes (no push_rule)")
        if self.push_rule.entity not in self.object_names:
            raise ValueError(
                f"task {self.name!r} pushes {self.push_rule.entity!r}, which is not one of its "
                f"objects {list(self.object_names)}"
            )
        # a push names a primitive, not a position in the order: it must happen in every order
        for ids in self.sequences():
            absent = [
                p
                for p in self.push_rule.primitives
                if p in self.primitive_names and self.primitive_names.index(p) not in ids
            ]
            if absent:
                order = [self.primitive_names[i] for i in ids]
                raise ValueError(
                    f"task {self.name!r} pushes during {absent}, which its primitive order "
                    f"{order} does not run; a pushed primitive must be in every order"
                )
        return draw_push(self.push_rule, self.primitive_names, self.primitive_ticks, rng)

    def describe(self) -> dict[str, Any]:
        """Everything needed to regenerate the data, for the dataset's metadata."""
        return {"task": self.name, "config": asdict(self.config)}

    # -- behaviour -------------------------------------------------------------------------
    @abstractmethod
    def build(self, scene: BimanualScene) -> None:
        """Create the task's bodies in the scene (once per process)."""

    @abstractmethod
    def object_bodies(self) -> tuple[int, ...]:
        """Body ids in ``object_names`` order."""

    @abstractmethod
    def sample_parameters(self, rng: np.random.Generator) -> np.ndarray:
        """One value per ``parameter_names`` entry: start offsets and expert noise."""

    @abstractmethod
    def setup(self, scene: BimanualScene, parameters: np.ndarray) -> None:
        """Put the objects at the start given by ``parameters`` (after the scene reset)."""

    @abstractmethod
    def primitives(self, scene: BimanualScene, parameters: np.ndarray) -> list[Primitive]:
        """The scripted expert as primitives whose names and lengths match the class layout."""

    @abstractmethod
    def check_success(self, scene: BimanualScene) -> Success:
        """The task's own outcome test on the scene's current state."""

    @property
    def action_noise(self) -> float:
        """Standard deviation (m) of the Gaussian added to each commanded grasp-link position."""
        return float(getattr(self.config, "action_noise", 0.0))

    @property
    def reference_orientations(self) -> np.ndarray:
        """Per entity, the quaternion whose hemisphere recorded quaternions are flipped into."""
        refs = [TOP_DOWN, TOP_DOWN] + [np.array([0.0, 0.0, 0.0, 1.0])] * len(self.object_names)
        return np.stack(refs)
