"""The visual servoing control law.

    e = s - s*             (theta entries wrapped to (-pi, pi])
    V = -lambda J^+ e      (J^+ the Moore-Penrose pseudo-inverse of the valid rows)

With s_dot = J V this gives e_dot = -lambda e where J has full row rank, and
the least-squares best exponential decrease otherwise.
"""

from __future__ import annotations

import numpy as np

from safetyd.geometry import wrap_angle
from safetyd.types import FloatArray


def feature_error(s: FloatArray, s_star: FloatArray, is_angle: np.ndarray | None = None) -> FloatArray:
    """(M,) e = s - s*, angle entries wrapped to (-pi, pi]."""
    e = np.asarray(s, dtype=float) - np.asarray(s_star, dtype=float)
    if is_angle is not None and np.any(is_angle):
        e = e.copy()
        e[is_angle] = wrap_angle(e[is_angle])
    return e


def control_law(J: FloatArray, e: FloatArray, lam: float, valid: np.ndarray | None = None,
                rcond: float = 1e-10) -> FloatArray:
    """(6,) V = -lambda J^+ e over the valid rows of J (M, 6) and e (M,)."""
    if valid is not None:
        J, e = J[valid], e[valid]
    if J.shape[0] == 0:
        return np.zeros(J.shape[1])
    # V = -lambda J^+ e
    return -lam * (np.linalg.pinv(J, rcond=rcond) @ e)


def joint_velocities(J_arm: FloatArray, V_B: FloatArray, max_velocity: FloatArray) -> tuple[FloatArray, float]:
    """Joint velocities (n,) for a tool twist V_B (6,) in the base axes at the
    tool point, through the arm's geometric Jacobian J_arm (6, n):

        qdot = J_arm^+ V_B,   then scaled by 1/max_i(|qdot_i| / qdot_max_i) if that exceeds 1

    (uniform scaling keeps the twist's direction).  Returns (qdot, scale applied <= 1)."""
    # qdot = J^+ V
    qdot = np.linalg.pinv(J_arm, rcond=1e-6) @ np.asarray(V_B, dtype=float)
    ratio = float(np.max(np.abs(qdot) / np.asarray(max_velocity, dtype=float)))
    scale = 1.0 / ratio if ratio > 1.0 else 1.0
    return qdot * scale, scale
