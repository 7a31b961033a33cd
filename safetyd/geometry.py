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


def segment_distances(p0: FloatArray, p1: FloatArray, q0: FloatArray, q1: FloatArray) -> FloatArray:
    """(N, M) smallest distances between the segments p0[i]-p1[i] (N, 3) and
    q0[j]-q1[j] (M, 3), exact (the clamped closest points, Ericson 5.1.9),
    vectorised; degenerate segments (points) included."""
    p0, p1, q0, q1 = (np.asarray(v, float).reshape(-1, 3) for v in (p0, p1, q0, q1))
    return _segment_distance(p0[:, None, :], p1[:, None, :], q0[None, :, :], q1[None, :, :])


def paired_segment_distances(p0: FloatArray, p1: FloatArray, q0: FloatArray, q1: FloatArray) -> FloatArray:
    """(K,) smallest distance between segment p0[k]-p1[k] and segment
    q0[k]-q1[k] (all (K, 3)), the same computation as ``segment_distances``
    for pairs chosen by the caller."""
    p0, p1, q0, q1 = (np.asarray(v, float).reshape(-1, 3) for v in (p0, p1, q0, q1))
    return _segment_distance(p0, p1, q0, q1)


def _segment_distance(p0, p1, q0, q1) -> FloatArray:
    """Broadcasting core of the two functions above (last axis: xyz)."""
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = (d1 * d1).sum(-1)                                                     # (N, 1)
    e = (d2 * d2).sum(-1)                                                     # (1, M)
    b = (d1 * d2).sum(-1)
    c = (d1 * r).sum(-1)
    f = (d2 * r).sum(-1)
    eps = 1e-12
    a_s, e_s = np.maximum(a, eps), np.maximum(e, eps)
    den = a * e - b * b
    s = np.where(den > eps, np.clip((b * f - c * e) / np.where(den > eps, den, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / e_s
    s = np.where(t < 0.0, np.clip(-c / a_s, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / a_s, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    s = np.where(a <= eps, 0.0, s)                                  # p a point
    t = np.where(a <= eps, np.clip(f / e_s, 0.0, 1.0), t)
    t = np.where(e <= eps, 0.0, t)                                  # q a point
    s = np.where(e <= eps, np.where(a <= eps, 0.0, np.clip(-c / a_s, 0.0, 1.0)), s)
    diff = r + d1 * s[..., None] - d2 * t[..., None]
    return np.sqrt((diff * diff).sum(-1))
