"""Turning a desired gripper pose into the IK command of one tick, with lag compensation.

A tick commands joint targets and then runs the physics substeps. The arm's position motors
(PyBullet's POSITION_CONTROL at its default position gain of 0.1, which the arms use) close a
fixed fraction of the remaining joint error per substep, so over one tick the arm covers only

    alpha = 1 - (1 - 0.1) ** substeps

of the way from where it was to where it was commanded: 0.65 at 10 substeps (table lift), 0.41
at 5 (peg-in-hole). Fitting ``achieved_t - achieved_{t-1} = alpha (command_t - achieved_{t-1})``
to the expert's own commands and states gives 0.58 / 0.51 (right / left arm, table lift) and
0.39 / 0.39 (peg-in-hole), lower where an arm carries a table. The recorded states are such
achieved poses; commanding them as they are adds a second lag on top of the one already in them
(measured: 22 of 30 table-lift and 0 of 20 peg-in-hole demos then succeed).

The command law has three parts, each measured to matter (see the package's benchmark notes):

1. Proportional, the inverse of that first-order response: to land on ``target_t`` from where the
   arm is now, command the pose ``1 / alpha`` times as far away,

       command_t = target_t + (1 / alpha - 1) (target_t - achieved_{t-1})

   (for orientations: the rotation from the achieved orientation to the target's, as a rotation
   vector, scaled the same way and applied to the target). Under the model the arm lands on the
   target in one tick; where the true response is slower (load, contact) the error still shrinks
   every tick as long as the true fraction stays below ``2 alpha``.
2. Integral: ``integral`` times the error left at the end of each tick is accumulated and added
   to the command. It removes the steady offsets the proportional part leaves, chiefly the sag
   of a wrist holding a table by one handle (peg-in-hole: the tables then land where the expert
   put them). It is reset whenever the arm's gripper opens or closes, because the load changes.
3. Converged IK: PyBullet's IK starts from the arm's current joints and, at the rig's default of
   20 iterations, stops several centimetres short when the target is far from them (a lagging
   arm reaching across the table); ``ik_iterations`` raises the limit (it returns as soon as the
   residual is below 0.1 mm, so easy targets cost no more).

Both corrections are bounded (``max_position``, ``max_angle``) so that a target the arm cannot
reach (out of reach, or below a surface the fingers rest on) does not send the IK far beyond it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hdril.sim.geometry import quaternion_multiply
from hdril.sim.scene import PhysicsConfig

# PyBullet's default POSITION_CONTROL position gain, which ``PandaArm.command_joints`` keeps.
MOTOR_POSITION_GAIN = 0.1

Pose = tuple[np.ndarray, np.ndarray]  # position (3,), unit xyzw quaternion (4,)


@dataclass(frozen=True)
class Tracking:
    """How targets become commands; the defaults are the measured best (module doc).

    ``compensate=False`` commands the targets as they are (no proportional or integral part).
    ``response`` is alpha, the fraction of a commanded move the arm completes in one tick;
    ``None`` derives it from the physics (substeps per tick). ``ik_iterations=None`` keeps the
    rig's IK iteration limit (the one the expert used).
    """

    compensate: bool = True
    response: float | None = None
    integral: float = 0.6
    ik_iterations: int | None = 200
    max_position: float = 0.10  # metres of correction at most
    max_angle: float = math.radians(20.0)  # radians of correction at most

    def __post_init__(self) -> None:
        if self.response is not None and not 0.0 < self.response <= 1.0:
            raise ValueError(f"tracking response must be in (0, 1], got {self.response}")
        if self.ik_iterations is not None and self.ik_iterations < 1:
            raise ValueError(f"ik_iterations must be at least 1, got {self.ik_iterations}")
        for name in ("integral", "max_position", "max_angle"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"tracking {name} must be non-negative, got {getattr(self, name)}")

    def gain(self, physics: PhysicsConfig) -> float:
        """The proportional factor ``1 / alpha - 1`` (0 when not compensating)."""
        if not self.compensate:
            return 0.0
        alpha = self.response
        if alpha is None:
            alpha = 1.0 - (1.0 - MOTOR_POSITION_GAIN) ** physics.substeps
        return 1.0 / alpha - 1.0


def conjugate(q: np.ndarray) -> np.ndarray:
    return np.array([-q[0], -q[1], -q[2], q[3]])


def rotation_between(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The world-frame rotation r with r * source = target (unit xyzw quaternions)."""
    return quaternion_multiply(target, conjugate(source))


def rotation_vector(r: np.ndarray) -> np.ndarray:
    """Axis times angle (radians) of a unit quaternion, taking the short way round."""
    r = r if r[3] >= 0.0 else -r
    sin_half = float(np.linalg.norm(r[:3]))
    if sin_half < 1e-12:
        return 2.0 * r[:3]
    return r[:3] * (2.0 * math.atan2(sin_half, float(r[3])) / sin_half)


def from_rotation_vector(v: np.ndarray) -> np.ndarray:
    """The unit quaternion of a rotation vector (inverse of ``rotation_vector``)."""
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.array([*(0.5 * v), 1.0]) / math.sqrt(1.0 + 0.25 * angle * angle)
    return np.array([*(v * (math.sin(angle / 2.0) / angle)), math.cos(angle / 2.0)])


def _clip(v: np.ndarray, limit: float) -> np.ndarray:
    norm = float(np.linalg.norm(v))
    return v * (limit / norm) if norm > limit else v


class ArmTracker:
    """One arm's command law and the state it carries from tick to tick (the integral).

    The state lives as long as one rollout: it carries over between ``run`` calls, so executing a
    trajectory in segments commands exactly what executing it at once does.
    """

    def __init__(self, tracking: Tracking, gain: float) -> None:
        self.tracking = tracking
        self.gain = gain
        self.integral = np.zeros(6)  # position (m), rotation vector (rad)
        self._last: tuple[Pose, bool] | None = None

    def command(self, target: Pose, achieved: Pose, closed: bool) -> Pose:
        """The pose to solve IK for, so that the arm, now at ``achieved``, ends at ``target``."""
        tracking = self.tracking
        if not tracking.compensate:
            return target
        position, orientation = target
        if self._last is not None:
            (last_position, last_orientation), last_closed = self._last
            if last_closed != closed:
                self.integral = np.zeros(6)  # the load changes: the offset learnt is stale
            else:
                error = np.concatenate(
                    [
                        last_position - achieved[0],
                        rotation_vector(rotation_between(achieved[1], last_orientation)),
                    ]
                )
                self.integral = self.integral + tracking.integral * error
                self.integral[:3] = _clip(self.integral[:3], tracking.max_position)
                self.integral[3:] = _clip(self.integral[3:], tracking.max_angle)
        self._last = (target, closed)
        shift = self.gain * (position - achieved[0]) + self.integral[:3]
        shift = _clip(shift, tracking.max_position)
        turn = self.gain * rotation_vector(rotation_between(achieved[1], orientation))
        turn = _clip(turn + self.integral[3:], tracking.max_angle)
        commanded = quaternion_multiply(from_rotation_vector(turn), orientation)
        return position + shift, commanded / np.linalg.norm(commanded)
