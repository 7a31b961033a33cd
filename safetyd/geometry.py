"""Rigid transforms: roll-pitch-yaw, quaternions, homogeneous matrices.

Conventions (written once, used everywhere):
- ``rpy`` is URDF's fixed-axis roll (x), pitch (y), yaw (z):
  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
- Quaternions are named by their order: ``quat_xyzw`` (pybullet, scipy) and
  ``quat_wxyz`` (FCL).  Mixing them up is a silent, unsafe error, so no
  function here takes an unnamed quaternion.
- ``X_AB`` is a 4x4 pose of frame B in frame A: ``p_A = X_AB @ p_B``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from safetyd.types import FloatArray


def rot_rpy(roll: float, pitch: float, yaw: float) -> FloatArray:
    """(3, 3) rotation for URDF roll-pitch-yaw (radians)."""
    return Rotation.from_euler("xyz", [roll, pitch, yaw]).as_matrix()


def pose(R: FloatArray, p: FloatArray) -> FloatArray:
    """(4, 4) homogeneous matrix from a (3, 3) rotation and a (3,) translation."""
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = p
    return X


def pose_rpy(xyz, rpy) -> FloatArray:
    return pose(rot_rpy(*rpy), np.asarray(xyz, dtype=float))


def invert(X: FloatArray) -> FloatArray:
    """Inverse of a rigid transform: X_BA from X_AB."""
    R = X[:3, :3]
    Xi = np.eye(4)
    Xi[:3, :3] = R.T
    Xi[:3, 3] = -R.T @ X[:3, 3]
    return Xi


def transform_points(X: FloatArray, p: FloatArray) -> FloatArray:
    """Apply X (4, 4) to points p (N, 3) or (3,)."""
    p = np.asarray(p, dtype=float)
    return p @ X[:3, :3].T + X[:3, 3]


def quat_xyzw_to_matrix(q_xyzw) -> FloatArray:
    return Rotation.from_quat(np.asarray(q_xyzw, dtype=float)).as_matrix()


def matrix_to_quat_xyzw(R: FloatArray) -> FloatArray:
    return Rotation.from_matrix(R).as_quat()


def quat_xyzw_to_wxyz(q_xyzw) -> FloatArray:
    x, y, z, w = q_xyzw
    return np.array([w, x, y, z], dtype=float)


def quat_wxyz_to_xyzw(q_wxyz) -> FloatArray:
    w, x, y, z = q_wxyz
    return np.array([x, y, z, w], dtype=float)


def skew(v: FloatArray) -> FloatArray:
    """(3, 3) cross-product matrix: skew(a) @ b == a x b."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise cross product of (N, 3) arrays (or (3,) broadcast), written
    out: numpy's ``np.cross`` costs ~20 us of overhead per call."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def wrap_angle(a):
    """Wrap angles to (-pi, pi]."""
    w = np.mod(np.asarray(a, dtype=float) + np.pi, 2.0 * np.pi) - np.pi
    w = np.where(w == -np.pi, np.pi, w)
    return float(w) if np.ndim(w) == 0 else w
