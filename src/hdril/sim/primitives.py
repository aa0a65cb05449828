"""Reusable movement primitives: each turns the scene at its start into per-tick gripper targets.

A primitive knows nothing about tick indices of the whole demo; the episode runner chains them and
records which one produced each tick. Objects are referred to by PyBullet body id and grasp points
by their offset in the object's frame, so the same primitives serve every task.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hdril.sim.geometry import lerp, min_jerk, quaternion_multiply, rotate, yaw_of, yaw_quaternion
from hdril.sim.scene import BimanualScene

# Top-down grasp: z of the hand points at the floor, fingers close along the world x axis when
# the object's yaw is zero (so they pinch handles that run along y).
TOP_DOWN = np.array([math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0])


def top_down(yaw: float) -> np.ndarray:
    """Top-down gripper orientation turned by ``yaw`` about world z."""
    return quaternion_multiply(yaw_quaternion(yaw), TOP_DOWN)


@dataclass
class ArmTarget:
    """What one arm is told for one tick: a grasp-link pose, the gripper state, what to hold."""

    position: np.ndarray
    orientation: np.ndarray
    closed: bool = False
    grasp_body: int | None = None

    def shifted(self, delta: np.ndarray) -> ArmTarget:
        return ArmTarget(self.position + delta, self.orientation, self.closed, self.grasp_body)


@dataclass
class Pose2:
    """An object pose restricted to what the scripted expert controls: position and heading."""

    position: np.ndarray
    yaw: float


@dataclass
class Carry:
    """A held object: its planned pose and each holding arm's grasp target in its frame."""

    body: int
    planned: Pose2
    offsets: dict[int, tuple[np.ndarray, np.ndarray]]  # arm -> (position, orientation) in object


@dataclass
class EpisodeContext:
    """Mutable state shared by the primitives of one episode."""

    scene: BimanualScene
    commanded: list[ArmTarget]
    home: list[ArmTarget]
    carry: Carry | None = None


class Primitive:
    """Base class: ``begin`` plans from the scene, ``target`` gives both arms' commands per tick."""

    def __init__(self, name: str, ticks: int) -> None:
        if ticks < 1:
            raise ValueError(f"primitive {name!r} needs at least one tick, got {ticks}")
        self.name = name
        self.ticks = ticks

    def begin(self, ctx: EpisodeContext) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def target(self, ctx: EpisodeContext, tick: int) -> list[ArmTarget]:  # pragma: no cover
        raise NotImplementedError


@dataclass(frozen=True)
class GraspPoint:
    """A handle of an object: body id and the handle centre in the body frame."""

    body: int
    offset: tuple[float, float, float]
    height_offset: float = 0.0  # added to the grasp height (data noise)
    yaw_offset: float = 0.0


class ReachAndGrasp(Primitive):
    """Move above a handle, descend onto it and close; arms given ``None`` hold their pose."""

    def __init__(
        self,
        name: str,
        ticks: int,
        points: tuple[GraspPoint | None, GraspPoint | None],
        *,
        approach_fraction: float = 0.5,
        close_ticks: int = 2,
        pregrasp_height: float = 0.06,
    ) -> None:
        super().__init__(name, ticks)
        self.points = points
        self.approach_ticks = max(1, round(ticks * approach_fraction))
        self.close_ticks = close_ticks
        self.pregrasp_height = pregrasp_height
        self._plan: list[tuple[ArmTarget, ArmTarget, ArmTarget] | None] = []

    def begin(self, ctx: EpisodeContext) -> None:
        self._plan = []
        for arm, point in enumerate(self.points):
            if point is None:
                self._plan.append(None)
                continue
            obj_pos, obj_orn = ctx.scene.body_pose(point.body)
            yaw = yaw_of(obj_orn)
            handle = obj_pos + rotate(obj_orn, np.asarray(point.offset))
            handle[2] += point.height_offset
            orientation = top_down(yaw + point.yaw_offset)
            start = ctx.commanded[arm]
            above = ArmTarget(handle + np.array([0.0, 0.0, self.pregrasp_height]), orientation)
            at = ArmTarget(handle, orientation, closed=False, grasp_body=point.body)
            self._plan.append((start, above, at))

    def target(self, ctx: EpisodeContext, tick: int) -> list[ArmTarget]:
        out = []
        descend_end = self.ticks - self.close_ticks
        for arm, plan in enumerate(self._plan):
            if plan is None:
                out.append(ctx.commanded[arm])
                continue
            start, above, at = plan
            if tick < self.approach_ticks:
                s = min_jerk((tick + 1) / self.approach_ticks)
                position = lerp(start.position, above.position, s)
                orientation = _blend_orientation(start.orientation, above.orientation, s)
                out.append(ArmTarget(position, orientation))
            elif tick < descend_end:
                s = min_jerk((tick + 1 - self.approach_ticks) / (descend_end - self.approach_ticks))
                out.append(ArmTarget(lerp(above.position, at.position, s), at.orientation))
            else:
                out.append(ArmTarget(at.position, at.orientation, True, at.grasp_body))
        return out


def _blend_orientation(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    """Normalised linear blend of two nearby quaternions (short-arc), enough for wrist turns."""
    b = b if float(np.dot(a, b)) >= 0.0 else -b
    q = lerp(a, b, s)
    return q / np.linalg.norm(q)


GoalFn = Callable[[EpisodeContext, Pose2], Pose2]


class CarryObject(Primitive):
    """Both holding arms move a grasped object along a minimum-jerk path to a goal pose.

    The arms' targets are the object's planned pose composed with each arm's grasp offset, so the
    two arms never pull against each other. With ``release_ticks`` the last ticks open the grippers.
    """

    def __init__(
        self, name: str, ticks: int, body: int, goal: GoalFn, *, release_ticks: int = 0
    ) -> None:
        super().__init__(name, ticks)
        self.body = body
        self.goal = goal
        self.release_ticks = release_ticks
        self._start: Pose2 | None = None
        self._goal: Pose2 | None = None

    def begin(self, ctx: EpisodeContext) -> None:
        if ctx.carry is None or ctx.carry.body != self.body:
            ctx.carry = _start_carry(ctx, self.body)
        self._start = ctx.carry.planned
        self._goal = self.goal(ctx, self._start)

    def target(self, ctx: EpisodeContext, tick: int) -> list[ArmTarget]:
        assert ctx.carry is not None and self._start is not None and self._goal is not None
        move_ticks = self.ticks - self.release_ticks
        s = min_jerk((tick + 1) / move_ticks) if tick < move_ticks else 1.0
        pose = Pose2(
            lerp(self._start.position, self._goal.position, s),
            self._start.yaw + (self._goal.yaw - self._start.yaw) * s,
        )
        releasing = tick >= move_ticks
        if tick == self.ticks - 1:
            ctx.carry.planned = pose
        turn = yaw_quaternion(pose.yaw)
        out = list(ctx.commanded)
        for arm, (offset, orientation) in ctx.carry.offsets.items():
            out[arm] = ArmTarget(
                pose.position + rotate(turn, offset),
                quaternion_multiply(turn, orientation),
                closed=not releasing,
                grasp_body=None if releasing else self.body,
            )
        if releasing and tick == self.ticks - 1:
            ctx.carry = None
        return out


def _start_carry(ctx: EpisodeContext, body: int) -> Carry:
    """Grasp offsets from the arms' commanded targets and the object's actual pose."""
    position, orientation = ctx.scene.body_pose(body)
    yaw = yaw_of(orientation)
    unturn = yaw_quaternion(-yaw)
    offsets = {}
    for arm, commanded in enumerate(ctx.commanded):
        if commanded.closed and commanded.grasp_body == body:
            offsets[arm] = (
                rotate(unturn, commanded.position - position),
                quaternion_multiply(unturn, commanded.orientation),
            )
    if not offsets:
        raise RuntimeError("CarryObject started while no arm is commanded to hold the object")
    return Carry(body, Pose2(position, yaw), offsets)


class Retract(Primitive):
    """Open, rise clear of the object, then return to the home pose."""

    def __init__(
        self, name: str, ticks: int, *, rise: float = 0.08, arms: tuple[int, ...] = (0, 1)
    ):
        super().__init__(name, ticks)
        self.rise = rise
        self.arms = arms
        self._start: list[ArmTarget] = []

    def begin(self, ctx: EpisodeContext) -> None:
        self._start = list(ctx.commanded)

    def target(self, ctx: EpisodeContext, tick: int) -> list[ArmTarget]:
        out = list(ctx.commanded)
        rise_ticks = max(1, self.ticks // 3)
        for arm in self.arms:
            start = self._start[arm]
            up = start.position + np.array([0.0, 0.0, self.rise])
            if tick < rise_ticks:
                s = min_jerk((tick + 1) / rise_ticks)
                out[arm] = ArmTarget(lerp(start.position, up, s), start.orientation)
            else:
                s = min_jerk((tick + 1 - rise_ticks) / (self.ticks - rise_ticks))
                home = ctx.home[arm]
                out[arm] = ArmTarget(
                    lerp(up, home.position, s),
                    _blend_orientation(start.orientation, home.orientation, s),
                )
        return out


PairGoalFn = Callable[[EpisodeContext, dict[int, Pose2]], dict[int, Pose2]]


class CarryEach(Primitive):
    """Each listed arm moves the object it holds along a minimum-jerk path to a goal pose.

    ``CarryObject`` moves one object held by one or both arms; here every arm holds a different
    object (e.g. two tables pushed together and lifted). Goals are planned jointly from all the
    objects' actual start poses, so one object's goal can be set relative to another's. Each arm's
    target is its object's planned pose composed with the grasp offset measured at ``begin``, so
    the commands continue smoothly from the previous primitive's.
    """

    def __init__(
        self,
        name: str,
        ticks: int,
        bodies: dict[int, int],
        goals: PairGoalFn,
        *,
        release_ticks: int = 0,
    ) -> None:
        super().__init__(name, ticks)
        if not bodies:
            raise ValueError(f"primitive {name!r} needs at least one (arm, body) pair")
        if not 0 <= release_ticks < ticks:
            raise ValueError(f"primitive {name!r}: release_ticks must be in [0, {ticks})")
        self.bodies = dict(bodies)
        self.goals = goals
        self.release_ticks = release_ticks
        self._starts: dict[int, Pose2] = {}
        self._goals: dict[int, Pose2] = {}
        self._offsets: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def begin(self, ctx: EpisodeContext) -> None:
        self._starts, self._offsets = {}, {}
        for arm, body in self.bodies.items():
            carry = _start_carry(ctx, body)
            if arm not in carry.offsets:
                raise RuntimeError(f"{self.name}: arm {arm} is not commanded to hold body {body}")
            self._starts[arm] = carry.planned
            self._offsets[arm] = carry.offsets[arm]
        self._goals = self.goals(ctx, dict(self._starts))
        ctx.carry = None  # no single shared carry while each arm holds its own object

    def target(self, ctx: EpisodeContext, tick: int) -> list[ArmTarget]:
        move_ticks = self.ticks - self.release_ticks
        s = min_jerk((tick + 1) / move_ticks) if tick < move_ticks else 1.0
        releasing = tick >= move_ticks
        out = list(ctx.commanded)
        for arm, body in self.bodies.items():
            start, goal = self._starts[arm], self._goals[arm]
            position = lerp(start.position, goal.position, s)
            turn = yaw_quaternion(start.yaw + math.remainder(goal.yaw - start.yaw, math.tau) * s)
            offset, orientation = self._offsets[arm]
            out[arm] = ArmTarget(
                position + rotate(turn, offset),
                quaternion_multiply(turn, orientation),
                closed=not releasing,
                grasp_body=None if releasing else body,
            )
        return out
