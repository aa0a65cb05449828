"""Kinematic playback of recorded demos: joints and object poses are set, not simulated.

Playback shows exactly what a file holds, whatever the code version that generated it; to check
that a demo still reproduces from its seed, re-simulate it instead (``hdril dataset replay``).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from hdril.sim.episode import DemoGenerator
from hdril.sim.render import Camera
from hdril.sim.robot import MOVABLE_JOINTS


def playback_frames(
    generator: DemoGenerator,
    states: np.ndarray,
    joint_positions: np.ndarray,
    camera: Camera | None = None,
) -> Iterator[np.ndarray]:
    """One RGB frame per tick of a recorded demo (``generator`` built with ``visual=True``)."""
    camera = camera or Camera()
    scene, task = generator.scene, generator.task
    scene.rebuild()
    task.build(scene)
    client = scene.client
    bodies = task.object_bodies()
    for tick in range(states.shape[0]):
        for arm, panda in enumerate(scene.arms):
            for joint, q in zip(MOVABLE_JOINTS, joint_positions[tick, arm]):
                client.resetJointState(panda.body, joint, float(q))
        for k, body in enumerate(bodies):
            pose = states[tick, 7 * (2 + k) : 7 * (3 + k)]
            client.resetBasePositionAndOrientation(body, pose[:3].tolist(), pose[3:].tolist())
        yield camera.render(client)
