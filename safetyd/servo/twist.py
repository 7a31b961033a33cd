"""Twists (screws) of rigid bodies: transformation between frames and the SE(3) exponential.

A twist V = (v, w) (6,) of a rigid body "expressed in frame B" means: the
angular velocity w in B's axes, and v the velocity, in B's axes, of the body
point that is passing through B's origin.  A body point at p_B then moves
as p_B_dot = v + w x p_B.

The twist (screw) transformation from B to A, for the pose X_AB = (R, t):

    V_A = W_AB V_B,     W_AB = [[R, [t]x R], [0, R]]        (6, 6)

(the paper's "screw transformation matrix" [10]).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from safetyd import geometry
from safetyd.types import FloatArray


def twist_transform(X_AB: FloatArray) -> FloatArray:
    """(6, 6) W_AB: a twist expressed in B to the same twist expressed in A."""
    R = X_AB[:3, :3]
    t = X_AB[:3, 3]
    W = np.zeros((6, 6))
    W[:3, :3] = R
    # v_A = R v_B + t x (R w_B)
    W[:3, 3:] = geometry.skew(t) @ R
    W[3:, 3:] = R
    return W


def exp_twist(xi: FloatArray) -> FloatArray:
    """(4, 4) exp of the twist xi = (v, w) (6,) held for unit time: the
    displacement X_{B,B'} of a frame B moving with body twist xi (expressed in B)."""
    xi = np.asarray(xi, dtype=float)
    v, w = xi[:3], xi[3:]
    th = math.sqrt(float(w @ w))
    x, y, z = w
    W = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    W2 = W @ W
    if th < 1e-9:
        a, b, c = 1.0, 0.5, 1.0 / 6.0
    else:
        s, co = math.sin(th), math.cos(th)
        a, b, c = s / th, (1.0 - co) / th ** 2, (th - s) / th ** 3
    X = np.eye(4)
    # Rodrigues: R = I + sin th/th W + (1 - cos th)/th^2 W^2
    X[:3, :3] += a * W + b * W2
    # V = I + (1 - cos th)/th^2 W + (th - sin th)/th^3 W^2
    X[:3, 3] = v + b * (W @ v) + c * (W2 @ v)
    return X


def log_pose(X: FloatArray) -> FloatArray:
    """(6,) twist xi with exp_twist(xi) == X (rotation angle < pi)."""
    w = Rotation.from_matrix(X[:3, :3]).as_rotvec()
    th = np.linalg.norm(w)
    W = geometry.skew(w)
    if th < 1e-9:
        Vinv = np.eye(3) - 0.5 * W
    else:
        # V^-1 = I - W/2 + (1/th^2)(1 - (th/2) cot(th/2)) W^2
        Vinv = np.eye(3) - 0.5 * W + (1.0 - 0.5 * th / np.tan(0.5 * th)) / th ** 2 * (W @ W)
    return np.concatenate([Vinv @ X[:3, 3], w])


def body_to_base(X_BE: FloatArray, V_E: FloatArray) -> FloatArray:
    """(6,) twist of E expressed in the base axes at E's origin (what a
    geometric arm Jacobian of the point E gives): (R v_E, R w_E)."""
    R = X_BE[:3, :3]
    return np.concatenate([R @ V_E[:3], R @ V_E[3:]])
