"""One Franka Panda arm of the bimanual rig: loading, inverse kinematics, joint and finger commands.

The Panda ships with ``pybullet_data`` (the Baxter of the original work does not). PyBullet ignores
URDF mimic joints, so the two fingers are tied by a gear constraint and always move symmetrically.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet
import pybullet_data
from pybullet_utils.bullet_client import BulletClient

ARM_JOINTS = (0, 1, 2, 3, 4, 5, 6)
FINGER_JOINTS = (9, 10)
GRASP_LINK = 11  # panda_grasptarget: the point between the fingertips
HAND_LINK = 8
MOVABLE_JOINTS = ARM_JOINTS + FINGER_JOINTS
HOME_ARM = (0.0, -0.6, 0.0, -2.4, 0.0, 1.8, 0.785)
FINGER_OPEN = 0.04  # metres per finger: 8 cm between the pads
FINGER_CLOSED = 0.0
ARM_FORCES = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)


@dataclass(frozen=True)
class ArmLimits:
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    ranges: tuple[float, ...]


class PandaArm:
    """A fixed-base Panda whose end effector is the grasp-target link."""

    def __init__(
        self,
        client: BulletClient,
        base_position: tuple[float, float, float],
        base_yaw: float = 0.0,
        *,
        finger_force: float = 40.0,
        ik_iterations: int = 20,
        home: tuple[float, ...] = HOME_ARM,
        visual: bool = True,
    ) -> None:
        self.client = client
        client.setAdditionalSearchPath(pybullet_data.getDataPath())
        self.body = client.loadURDF(
            "franka_panda/panda.urdf",
            base_position,
            client.getQuaternionFromEuler((0.0, 0.0, base_yaw)),
            useFixedBase=True,
            flags=0 if visual else pybullet.URDF_IGNORE_VISUAL_SHAPES,
        )
        self.finger_force = finger_force
        self.ik_iterations = ik_iterations
        self.home = tuple(home)
        info = [client.getJointInfo(self.body, j) for j in MOVABLE_JOINTS]
        lower = tuple(float(i[8]) for i in info)
        upper = tuple(float(i[9]) for i in info)
        self.limits = ArmLimits(lower, upper, tuple(u - lo for lo, u in zip(lower, upper)))
        self.rest_pose = (*self.home, FINGER_OPEN, FINGER_OPEN)
        gear = client.createConstraint(
            self.body,
            FINGER_JOINTS[0],
            self.body,
            FINGER_JOINTS[1],
            jointType=pybullet.JOINT_GEAR,
            jointAxis=(1, 0, 0),
            parentFramePosition=(0, 0, 0),
            childFramePosition=(0, 0, 0),
        )
        client.changeConstraint(gear, gearRatio=-1, erp=0.1, maxForce=50)
        for link in (*FINGER_JOINTS,):
            client.changeDynamics(self.body, link, lateralFriction=1.2, spinningFriction=0.01)
        self.reset_home()

    def reset_home(self) -> None:
        for joint, q in zip(MOVABLE_JOINTS, self.rest_pose):
            self.client.resetJointState(self.body, joint, q, 0.0)
        self.command_joints(np.asarray(self.home))
        self.command_fingers(closed=False)

    def inverse_kinematics(self, position: np.ndarray, orientation: np.ndarray) -> np.ndarray:
        """Arm joint angles (7) putting the grasp link at a world pose, null-space biased home."""
        solution = self.client.calculateInverseKinematics(
            self.body,
            GRASP_LINK,
            targetPosition=[float(v) for v in position],
            targetOrientation=[float(v) for v in orientation],
            lowerLimits=self.limits.lower,
            upperLimits=self.limits.upper,
            jointRanges=self.limits.ranges,
            restPoses=self.rest_pose,
            maxNumIterations=self.ik_iterations,
            residualThreshold=1e-4,
        )
        return np.asarray(solution[: len(ARM_JOINTS)], dtype=np.float64)

    def command_joints(self, targets: np.ndarray) -> None:
        self.client.setJointMotorControlArray(
            self.body,
            ARM_JOINTS,
            pybullet.POSITION_CONTROL,
            targetPositions=[float(t) for t in targets],
            forces=ARM_FORCES,
        )

    def command_fingers(self, *, closed: bool) -> None:
        target = FINGER_CLOSED if closed else FINGER_OPEN
        self.client.setJointMotorControlArray(
            self.body,
            FINGER_JOINTS,
            pybullet.POSITION_CONTROL,
            targetPositions=(target, target),
            forces=(self.finger_force, self.finger_force),
        )

    def grasp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position and xyzw orientation of the grasp-target link, read from that link."""
        state = self.client.getLinkState(self.body, GRASP_LINK, computeForwardKinematics=True)
        return np.asarray(state[4], dtype=np.float64), np.asarray(state[5], dtype=np.float64)

    def joint_positions(self) -> np.ndarray:
        """Positions of the 7 arm joints and the 2 finger joints."""
        states = self.client.getJointStates(self.body, MOVABLE_JOINTS)
        return np.asarray([s[0] for s in states], dtype=np.float64)

    def finger_opening(self) -> float:
        """Distance between the finger pads in metres."""
        q = self.joint_positions()
        return float(q[-1] + q[-2])
