"""Runs one scripted demonstration and records it tick by tick.

A tick is one IK command per arm followed by the physics substeps; the state is read once per
tick, after the substeps, from the simulator (never from the commands).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hdril.sim.geometry import canonical_quaternion
from hdril.sim.primitives import ArmTarget, EpisodeContext
from hdril.sim.pushes import Push, apply_push
from hdril.sim.scene import LEFT, RIGHT, BimanualScene, PhysicsConfig, RigConfig
from hdril.sim.seeding import demo_rng
from hdril.sim.tasks import get_task, task_class
from hdril.sim.tasks.base import Task


@dataclass
class Episode:
    """One demonstration as arrays; T ticks (its own order's), F = 7 x (2 grippers + objects)."""

    states: np.ndarray  # (T, F) float64
    primitive: np.ndarray  # (T,) int8, primitive id per tick
    phase: np.ndarray  # (T,) int8
    gripper_closed: np.ndarray  # (T, 2) int8, right then left; 1 = close commanded
    joint_positions: np.ndarray  # (T, 2, 9) float64, 7 arm + 2 finger joints
    ik_targets: np.ndarray  # (T, 2, 7) float64, commanded grasp-link pose (xyz, xyzw)
    parameters: np.ndarray  # (P,) float64 in the task's parameter_names order
    success: bool
    reason: str
    sequence: int = 0  # which of the task's declared primitive orders the expert ran


def read_state(scene: BimanualScene, task: Task, references: np.ndarray) -> np.ndarray:
    poses = [scene.arms[RIGHT].grasp_pose(), scene.arms[LEFT].grasp_pose()]
    poses += [scene.body_pose(body) for body in task.object_bodies()]
    row = np.empty(7 * len(poses), dtype=np.float64)
    for i, (position, orientation) in enumerate(poses):
        row[7 * i : 7 * i + 3] = position
        row[7 * i + 3 : 7 * i + 7] = canonical_quaternion(orientation, references[i])
    return row


def home_targets(scene: BimanualScene) -> list[ArmTarget]:
    return [ArmTarget(*arm.grasp_pose()) for arm in scene.arms]


def run_episode(
    task: Task, scene: BimanualScene, rng: np.random.Generator, push: Push | None = None
) -> Episode:
    """Rebuild, sample a start from ``rng``, run the expert, record every tick, check success.

    ``push`` displaces an object before the tick it names; the expert's primitives plan from the
    scene at their start, so a primitive after the push sees it (the reactive expert's bound).
    """
    scene.rebuild()
    task.build(scene)
    parameters = task.sample_parameters(rng)
    task.setup(scene, parameters)
    home = home_targets(scene)
    ctx = EpisodeContext(scene=scene, commanded=list(home), home=home)
    sequence = task.sequence_for(parameters)
    if not 0 <= sequence < len(task.sequences()):
        raise RuntimeError(
            f"task {task.name!r} chose primitive order {sequence}, but declares "
            f"{len(task.sequences())}"
        )
    order = task.sequences()[sequence]
    primitives = task.primitives(scene, parameters)
    built = [(p.name, p.ticks) for p in primitives]
    declared = [(task.primitive_names[i], task.primitive_ticks[i]) for i in order]
    if built != declared:
        raise RuntimeError(
            f"task {task.name!r} built primitives {built}, but its order {sequence} declares "
            f"{declared}"
        )
    total = task.sequence_ticks(sequence)
    references = task.reference_orientations
    states = np.empty((total, 7 * len(task.entity_names())), dtype=np.float64)
    closed = np.zeros((total, 2), dtype=np.int8)
    joints = np.empty((total, 2, 9), dtype=np.float64)
    targets = np.empty((total, 2, 7), dtype=np.float64)
    noise = task.action_noise
    t = 0
    pushed = False
    for primitive_id, primitive in zip(order, primitives):
        primitive.begin(ctx)
        for tick in range(primitive.ticks):
            if (
                push is not None
                and not pushed
                and (push.primitive, push.tick) == (primitive_id, tick)
            ):
                apply_push(scene, task.object_body(push.entity), push)
                pushed = True
            commands = primitive.target(ctx, tick)
            ctx.commanded = commands
            for arm, command in enumerate(commands):
                position = command.position
                if noise > 0.0:
                    position = position + rng.normal(0.0, noise, size=3)
                scene.command(arm, position, command.orientation, closed=command.closed)
                targets[t, arm, :3] = position
                targets[t, arm, 3:] = command.orientation
                closed[t, arm] = int(command.closed)
            scene.step()
            for arm, command in enumerate(commands):
                if command.closed and command.grasp_body is not None:
                    scene.try_attach(arm, command.grasp_body)
            states[t] = read_state(scene, task, references)
            joints[t, RIGHT] = scene.arms[RIGHT].joint_positions()
            joints[t, LEFT] = scene.arms[LEFT].joint_positions()
            t += 1
    outcome = task.check_success(scene)
    if not np.all(np.isfinite(states)):
        outcome = type(outcome)(False, "non-finite state recorded")
    return Episode(
        states=states,
        primitive=task.tick_primitives(sequence),
        phase=task.tick_phases(sequence),
        gripper_closed=closed,
        joint_positions=joints,
        ik_targets=targets,
        parameters=parameters,
        success=outcome.ok,
        reason=outcome.reason,
        sequence=sequence,
    )


class DemoGenerator:
    """A task and its scene in this process: turns (root seed, split, index, attempt) into demos."""

    def __init__(
        self,
        task_name: str,
        task_config: dict[str, Any] | None = None,
        physics: PhysicsConfig | None = None,
        rig: RigConfig | None = None,
        *,
        gui: bool = False,
        visual: bool = False,
    ) -> None:
        rig = rig or task_class(task_name).rig()
        self.task = get_task(task_name, task_config, rig)
        self.scene = BimanualScene(physics or self.task.physics(), rig, gui=gui, visual=visual)

    def run(
        self, root_seed: int, split: str, index: int, attempt: int, push: Push | None = None
    ) -> Episode:
        rng = demo_rng(root_seed, split, index, attempt)
        return run_episode(self.task, self.scene, rng, push)

    def close(self) -> None:
        self.scene.close()
