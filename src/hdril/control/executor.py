"""Closed-loop execution of predicted state trajectories in the simulator (design §2, §6).

A learned model predicts states; only their gripper poses are executed: each tick both arms are
commanded (by inverse kinematics) towards that tick's predicted grasp-link pose, the grippers
open or close as the task's declared schedule says for the primitive being executed, the physics
runs, grasps are attached where the fingers closed on an object, and the state is recorded
exactly as the dataset records it. Success is the task's own ``check_success``. Each tick is one
``step`` of the gymnasium environment (``hdril.envs``) that outside policies are run in, so both
are judged by one code path; what this class adds is the policy side of hdril's models: the
gripper schedule and the lag compensation that turn predicted poses into actions.

The executor is stepwise so that a caller can re-plan: ``reset`` a start, ``run`` a predicted
segment, read back the achieved states, predict the next segment from them, ``run`` it, and so
on; ``outcome`` judges the scene whenever asked. Consecutive ticks of the same primitive count as
one execution of it, across ``run`` calls too, so segmenting never changes what is executed.

Targets are poses to *achieve* (the dataset's states are achieved poses), not commands: the arms
trail their commands, so each command is corrected for that lag (``hdril.control.tracking``;
``Tracking(compensate=False)`` turns it off). With ``Tracking(compensate=False,
ik_iterations=None)`` and the expert's own IK commands as targets, a demo is reproduced bit for
bit: the tick here is the expert's tick.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hdril.control.jitter import TargetJitter
from hdril.control.tracking import ArmTracker, Tracking
from hdril.envs.bimanual import BimanualEnv, check_parameters, make_action, with_ik_iterations
from hdril.errors import HdrilError
from hdril.sim.pushes import Push, apply_push
from hdril.sim.render import Camera
from hdril.sim.scene import PhysicsConfig, RigConfig
from hdril.sim.tasks import task_class
from hdril.sim.tasks.base import Success, Task

GRIPPERS = 2


@dataclass
class RolloutResult:
    """One executed trajectory: the task's verdict, the achieved states, frames if rendered."""

    success: bool
    reason: str
    states: np.ndarray  # (n, F), recorded like the dataset's states
    frames: list[np.ndarray] | None = None  # one (H, W, 3) uint8 frame per tick


@dataclass
class _Clock:
    """Which primitive is executing and how many of its ticks have run (across ``run`` calls)."""

    primitive: int | None = None
    position: int = 0

    def advance(self, primitive: int) -> int:
        """Count one tick of ``primitive``; returns its 0-based position within the execution."""
        if primitive == self.primitive:
            self.position += 1
        else:
            self.primitive, self.position = primitive, 0
        return self.position


def check_targets(task: Task, targets: Any, primitives: Any) -> tuple[np.ndarray, np.ndarray]:
    """Validate a (n, F) target trajectory and its (n,) primitive ids for ``task``.

    Returns the gripper poses to track: positions (n, 2, 3) and unit quaternions (n, 2, 4).
    Only the gripper columns are executed (the objects' columns are ignored, whatever they hold).
    """
    features = 7 * len(task.entity_names())
    targets = np.asarray(targets, dtype=np.float64)
    primitives = np.asarray(primitives)
    if targets.ndim != 2 or targets.shape[1] != features:
        raise HdrilError(
            f"targets must have shape (ticks, {features}) for task {task.name!r}, "
            f"got {targets.shape}"
        )
    if primitives.shape != (targets.shape[0],):
        raise HdrilError(
            f"primitives must have shape ({targets.shape[0]},), one id per target tick, "
            f"got {primitives.shape}"
        )
    if primitives.size and not np.issubdtype(primitives.dtype, np.integer):
        raise HdrilError(f"primitive ids must be integers, got dtype {primitives.dtype}")
    count = len(task.primitive_names)
    bad = (primitives < 0) | (primitives >= count)
    if bad.any():
        tick = int(np.argmax(bad))
        raise HdrilError(
            f"primitive id {int(primitives[tick])} at tick {tick} is not one of the task's "
            f"{count} primitives (0..{count - 1})"
        )
    grippers = targets[:, : 7 * GRIPPERS].reshape(-1, GRIPPERS, 7)
    finite = np.isfinite(grippers).all(axis=2)
    if not finite.all():
        tick, arm = (int(v) for v in np.argwhere(~finite)[0])
        raise HdrilError(
            f"target gripper pose is not finite (NaN or inf) at tick {tick}, "
            f"{('right', 'left')[arm]} arm: {grippers[tick, arm].tolist()}"
        )
    norms = np.linalg.norm(grippers[..., 3:], axis=2)
    if (norms < 1e-6).any():
        tick, arm = (int(v) for v in np.argwhere(norms < 1e-6)[0])
        raise HdrilError(
            f"target quaternion of the {('right', 'left')[arm]} arm at tick {tick} is zero; "
            "it is no rotation"
        )
    # Quaternions unit to single precision (PyBullet's own poses are) are kept bit for bit:
    # re-dividing them by their norm changes the last bits, and the simulation amplifies such
    # differences (measured: the expert's own commands then end up to 2 cm off the demo).
    scale = np.where(np.abs(norms - 1.0) > 1e-6, norms, 1.0)
    return grippers[..., :3].copy(), grippers[..., 3:] / scale[..., None]


class TrajectoryExecutor:
    """One simulator (one PyBullet client) that executes gripper-pose trajectories of a task.

    Build it with the configuration the data was generated with (``from_meta``), so that the
    scene, physics and rig match the demonstrations the model learned from.
    """

    def __init__(
        self,
        task: str,
        task_config: dict[str, Any] | None = None,
        physics: PhysicsConfig | dict[str, Any] | None = None,
        rig: RigConfig | dict[str, Any] | None = None,
        *,
        render: bool = False,
        camera: Camera | None = None,
        tracking: Tracking | None = None,
    ) -> None:
        tracking = tracking or Tracking()
        if not isinstance(rig, RigConfig):
            try:
                task_cls = task_class(task)
            except ValueError as exc:
                raise HdrilError(str(exc)) from None
            try:
                rig = task_cls.rig(rig)
            except (TypeError, ValueError) as exc:
                raise HdrilError(f"bad rig configuration: {exc}") from None
        self.env = BimanualEnv(
            task,
            task_config,
            physics,
            with_ik_iterations(rig, tracking.ik_iterations),
            render_mode="rgb_array" if render else None,
            camera=camera,
        )
        self.task = self.env.task
        if len(self.task.gripper_schedule) != len(self.task.primitive_names):
            self.env.close()
            raise HdrilError(
                f"task {self.task.name!r} declares no gripper schedule for its "
                f"{len(self.task.primitive_names)} primitives; it cannot be executed"
            )
        self.render = render
        self.camera = self.env.camera
        self.tracking = tracking
        self.scene = self.env.scene
        self.frames: list[np.ndarray] = []
        self._states: list[np.ndarray] = []
        self._gain = tracking.gain(self.env.physics)
        self._clock = _Clock()
        self._trackers = [ArmTracker(tracking, self._gain) for _ in range(GRIPPERS)]
        self._ready = False
        self._jitter: tuple[np.random.Generator, float] | None = None
        self.push: Push | None = None
        self.pushed = False  # whether ``push`` has been applied since the last reset

    @classmethod
    def from_config(cls, generator_config: dict[str, Any], **kwargs: Any) -> TrajectoryExecutor:
        """From a resolved generator config (a dataset's ``meta.generator_config``)."""
        try:
            return cls(
                generator_config["task"],
                generator_config.get("task_config"),
                generator_config.get("physics"),
                generator_config.get("rig"),
                **kwargs,
            )
        except KeyError as exc:
            raise HdrilError(f"generator config has no {exc.args[0]!r} entry") from None
        except (TypeError, ValueError) as exc:
            raise HdrilError(f"bad generator configuration: {exc}") from None

    @classmethod
    def from_meta(cls, meta: Any, **kwargs: Any) -> TrajectoryExecutor:
        """The simulator a dataset was generated with (``DatasetMeta`` or ``DemoDataset.meta``)."""
        return cls.from_config(meta.generator_config, **kwargs)

    # -- stepwise API ------------------------------------------------------------------------
    def reset(
        self, parameters: Any, push: Push | None = None, jitter: TargetJitter | None = None
    ) -> None:
        """Rebuild the world and place the objects at the start given by ``parameters``.

        ``push`` (``hdril.sim.pushes``) displaces an object before the tick it names, counted
        in executions of its primitive as the gripper schedule is. ``jitter``
        (``hdril.control.jitter``) moves every commanded gripper position run after this reset.
        """
        if push is not None:
            if push.entity not in self.task.object_names:
                raise HdrilError(
                    f"push: task {self.task.name!r} has no object {push.entity!r}; "
                    f"objects: {list(self.task.object_names)}"
                )
            if not 0 <= push.primitive < len(self.task.primitive_names):
                raise HdrilError(f"push names primitive {push.primitive}, which the task lacks")
        self.env.reset(options={"parameters": check_parameters(self.task, parameters)})
        self.push = push
        self.pushed = False
        self._jitter = None if jitter is None else (jitter.generator(), jitter.scale_m)
        self.frames = []
        self._states = []
        self._clock = _Clock()
        self._trackers = [ArmTracker(self.tracking, self._gain) for _ in range(GRIPPERS)]
        self._ready = True

    def run(self, targets: Any, primitives: Any) -> np.ndarray:
        """Execute ``targets`` (n, F) tick by tick; returns the (n, F) states achieved."""
        if not self._ready:
            raise HdrilError("reset(parameters) must be called before run()")
        positions, orientations = check_targets(self.task, targets, primitives)
        if self._jitter is not None:
            rng, scale = self._jitter
            positions = positions + rng.normal(0.0, scale, positions.shape)
        primitives = np.asarray(primitives)
        out = np.empty((positions.shape[0], self.env.observation_space["state"].shape[0]))
        box = self.env.action_space
        for t in range(positions.shape[0]):
            primitive = int(primitives[t])
            position = self._clock.advance(primitive)
            if self._due(primitive, position):
                assert self.push is not None
                apply_push(self.scene, self.task.object_body(self.push.entity), self.push)
                self.pushed = True
            closed = self.task.gripper_closed(primitive, position)
            commands = [
                tracker.command((positions[t, arm], orientations[t, arm]), achieved, closed[arm])
                for arm, (tracker, achieved) in enumerate(
                    zip(self._trackers, self.env.grasp_poses())
                )
            ]
            action = make_action(
                np.asarray([c[0] for c in commands]), np.asarray([c[1] for c in commands]), closed
            )
            # a predicted target far outside any arm's reach is commanded at the reach box
            observation, *_ = self.env.step(np.clip(action, box.low, box.high))
            out[t] = observation["state"]
            if self.render:
                self.frames.append(self.env.render())
        self._states.extend(out)
        return out

    def _due(self, primitive: int, position: int) -> bool:
        """The push is applied once, at the first execution of its primitive that reaches it."""
        push = self.push
        return (
            push is not None
            and not self.pushed
            and (push.primitive, push.tick) == (primitive, position)
        )

    def outcome(self) -> Success:
        """The task's verdict on the scene as it is now."""
        if not self._ready:
            raise HdrilError("reset(parameters) must be called before outcome()")
        if self._states and not np.isfinite(np.asarray(self._states)).all():
            return Success(False, "non-finite state recorded")
        return self.env.judge()

    @property
    def states(self) -> np.ndarray:
        """Every state recorded since the last ``reset``, (ticks so far, F)."""
        features = 7 * len(self.task.entity_names())
        return np.asarray(self._states, dtype=np.float64).reshape(-1, features)

    # -- whole trajectories ------------------------------------------------------------------
    def execute(
        self,
        parameters: Any,
        targets: Any,
        primitives: Any,
        push: Push | None = None,
        jitter: TargetJitter | None = None,
    ) -> RolloutResult:
        """``reset`` + ``run`` + ``outcome`` for one start and one whole trajectory."""
        self.reset(parameters, push, jitter)
        states = self.run(targets, primitives)
        verdict = self.outcome()
        frames = list(self.frames) if self.render else None
        return RolloutResult(verdict.ok, verdict.reason, states, frames)

    def close(self) -> None:
        self.env.close()

    def __enter__(self) -> TrajectoryExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
