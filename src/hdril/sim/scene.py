"""The bimanual rig: one PyBullet client, a floor, two Pandas facing +x, and the task's objects.

A scene (one client) lives as long as its worker process; its world is rebuilt for every
demonstration so that no episode depends on the ones simulated before it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np
import pybullet
import pybullet_data
from pybullet_utils.bullet_client import BulletClient

from hdril.sim._quiet import quiet_c_stdout
from hdril.sim.robot import FINGER_JOINTS, GRASP_LINK, PandaArm

RIGHT, LEFT = 0, 1
ARM_NAMES = ("right", "left")


class GraspMode(str, Enum):
    """How a closed gripper holds an object.

    ``constraint``: once both finger pads touch the object, a fixed constraint joins hand and object
    (holds far more than the tasks need, with no slip). ``friction``: the object is held by finger
    force and friction alone (more physical, slips under load).
    """

    CONSTRAINT = "constraint"
    FRICTION = "friction"


@dataclass(frozen=True)
class PhysicsConfig:
    """Time stepping of the simulation; one recorded tick = ``substeps`` x ``time_step`` seconds."""

    time_step: float = 0.01
    substeps: int = 10
    solver_iterations: int = 30
    gravity: float = -9.81

    def __post_init__(self) -> None:
        if not self.time_step > 0.0:
            raise ValueError(f"time_step must be positive, got {self.time_step}")
        for name in ("substeps", "solver_iterations"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")

    @property
    def tick_seconds(self) -> float:
        return self.time_step * self.substeps


@dataclass(frozen=True)
class RigConfig:
    """Placement of the two arms. Right arm at -y, left arm at +y, both facing +x."""

    arm_y: float = 0.45
    arm_x: float = 0.0
    finger_force: float = 40.0
    ik_iterations: int = 20
    grasp_mode: GraspMode = GraspMode.CONSTRAINT
    grasp_max_force: float = 500.0

    def __post_init__(self) -> None:
        if self.ik_iterations < 1 or self.finger_force <= 0 or self.grasp_max_force <= 0:
            raise ValueError("ik_iterations, finger_force and grasp_max_force must be positive")
        try:
            mode = GraspMode(self.grasp_mode)
        except ValueError:
            choices = ", ".join(m.value for m in GraspMode)
            raise ValueError(f"grasp_mode {self.grasp_mode!r}: expected one of {choices}") from None
        object.__setattr__(self, "grasp_mode", mode)


@dataclass
class _Grip:
    body: int | None = None
    constraint: int | None = None


@dataclass
class BimanualScene:
    """Owns the PyBullet client of one process; nothing here touches a global connection.

    Every episode starts from ``rebuild()``: the world is emptied and the floor and arms are
    loaded again, then the task adds its bodies. PyBullet keeps hidden solver and broadphase
    state that ``restoreState`` does not reset (measured: snapshots made a demo depend on the
    demo simulated before it in the same process, by up to 1.6 mm), while a rebuilt world is
    bit-for-bit reproducible. Skipping visual shapes when nothing is rendered keeps the rebuild
    cheap (about 30 ms per Panda instead of 250 ms).
    """

    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    rig: RigConfig = field(default_factory=RigConfig)
    gui: bool = False
    visual: bool = False

    def __post_init__(self) -> None:
        with quiet_c_stdout():
            self.client = BulletClient(pybullet.GUI if self.gui else pybullet.DIRECT)
        self.client.setAdditionalSearchPath(pybullet_data.getDataPath())
        self.rebuild()

    # -- lifecycle -------------------------------------------------------------------------
    def rebuild(self) -> None:
        """Empty the world and load floor and arms; the task adds its bodies afterwards."""
        c = self.client
        c.resetSimulation()
        c.setPhysicsEngineParameter(
            fixedTimeStep=self.physics.time_step,
            numSolverIterations=self.physics.solver_iterations,
            deterministicOverlappingPairs=1,
        )
        c.setGravity(0.0, 0.0, self.physics.gravity)
        self.floor = c.loadURDF("plane.urdf")
        self.arms = tuple(
            PandaArm(
                c,
                (self.rig.arm_x, y, 0.0),
                finger_force=self.rig.finger_force,
                ik_iterations=self.rig.ik_iterations,
                visual=self.visual or self.gui,
            )
            for y in (-self.rig.arm_y, self.rig.arm_y)
        )
        self._grips = [_Grip(), _Grip()]

    def close(self) -> None:
        if self.client is not None:
            self.client.disconnect()
            self.client = None

    # -- objects -----------------------------------------------------------------------------
    def place_body(self, body: int, position: np.ndarray, orientation: np.ndarray) -> None:
        self.client.resetBasePositionAndOrientation(body, list(position), list(orientation))
        self.client.resetBaseVelocity(body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))

    def body_pose(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        position, orientation = self.client.getBasePositionAndOrientation(body)
        return np.asarray(position, dtype=np.float64), np.asarray(orientation, dtype=np.float64)

    def body_velocity(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        linear, angular = self.client.getBaseVelocity(body)
        return np.asarray(linear), np.asarray(angular)

    # -- grasping ----------------------------------------------------------------------------
    def gripped_body(self, arm: int) -> int | None:
        grip = self._grips[arm]
        return grip.body if grip.constraint is not None else None

    def fingers_touch(self, arm: int, body: int) -> bool:
        robot = self.arms[arm].body
        return all(
            len(self.client.getContactPoints(robot, body, linkIndexA=finger)) > 0
            for finger in FINGER_JOINTS
        )

    def try_attach(self, arm: int, body: int) -> bool:
        """Constraint mode: weld hand and object once both finger pads touch it."""
        grip = self._grips[arm]
        if grip.constraint is not None:
            return True
        if self.rig.grasp_mode is not GraspMode.CONSTRAINT or not self.fingers_touch(arm, body):
            return False
        c = self.client
        link = c.getLinkState(self.arms[arm].body, GRASP_LINK, computeForwardKinematics=True)
        link_pos, link_orn = link[4], link[5]
        obj_pos, obj_orn = c.getBasePositionAndOrientation(body)
        inv_pos, inv_orn = c.invertTransform(obj_pos, obj_orn)
        rel_pos, rel_orn = c.multiplyTransforms(inv_pos, inv_orn, link_pos, link_orn)
        constraint = c.createConstraint(
            self.arms[arm].body,
            GRASP_LINK,
            body,
            -1,
            pybullet.JOINT_FIXED,
            (0.0, 0.0, 0.0),
            parentFramePosition=(0.0, 0.0, 0.0),
            childFramePosition=rel_pos,
            parentFrameOrientation=(0.0, 0.0, 0.0, 1.0),
            childFrameOrientation=rel_orn,
        )
        c.changeConstraint(constraint, maxForce=self.rig.grasp_max_force)
        grip.body, grip.constraint = body, constraint
        return True

    def release(self, arm: int) -> None:
        grip = self._grips[arm]
        if grip.constraint is not None:
            self.client.removeConstraint(grip.constraint)
        grip.body, grip.constraint = None, None

    # -- stepping ----------------------------------------------------------------------------
    def command(
        self, arm: int, position: np.ndarray, orientation: np.ndarray, *, closed: bool
    ) -> None:
        """Solve IK for one arm's grasp-link target and send joint and finger targets."""
        panda = self.arms[arm]
        panda.command_joints(panda.inverse_kinematics(position, orientation))
        panda.command_fingers(closed=closed)
        if not closed:
            self.release(arm)

    def step(self, substeps: int | None = None) -> None:
        for _ in range(self.physics.substeps if substeps is None else substeps):
            self.client.stepSimulation()
