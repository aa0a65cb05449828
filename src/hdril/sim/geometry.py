"""Small pose and interpolation helpers on numpy arrays (xyz positions, xyzw quaternions)."""

from __future__ import annotations

import math

import numpy as np

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def canonical_quaternion(q: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Pick the sign of ``q`` (q and -q are the same rotation) on ``reference``'s hemisphere.

    PyBullet returns either sign; a learner needs one continuous convention, so every recorded
    quaternion is flipped to lie within 90 degrees (in the 4-d sense) of a fixed reference.
    """
    q = np.asarray(q, dtype=np.float64)
    return -q if float(np.dot(q, reference)) < 0.0 else q


def min_jerk(s: float) -> float:
    """Minimum-jerk time scaling on [0, 1]: zero velocity and acceleration at both ends."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def lerp(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    return np.asarray(a) + (np.asarray(b) - np.asarray(a)) * s


def yaw_quaternion(yaw: float) -> np.ndarray:
    """Rotation about world z by ``yaw`` radians, as xyzw."""
    return np.array([0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)])


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a*b of xyzw quaternions (apply b, then a)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vector ``v`` by unit quaternion ``q`` (xyzw)."""
    qv = np.array([v[0], v[1], v[2], 0.0])
    conj = np.array([-q[0], -q[1], -q[2], q[3]])
    return quaternion_multiply(quaternion_multiply(q, qv), conj)[:3]


def tilt_angle(q: np.ndarray) -> float:
    """Angle in radians between the body's z axis and world z."""
    z = rotate(np.asarray(q, dtype=np.float64), np.array([0.0, 0.0, 1.0]))
    return math.acos(max(-1.0, min(1.0, float(z[2]))))


def yaw_of(q: np.ndarray) -> float:
    """Heading of the body's x axis projected on the floor, in radians."""
    x = rotate(np.asarray(q, dtype=np.float64), np.array([1.0, 0.0, 0.0]))
    return math.atan2(float(x[1]), float(x[0]))
