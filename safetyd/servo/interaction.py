"""Interaction matrices of an image point under the equidistant fisheye model
(the paper's eqs. 2 and 3, derived here and checked in tests/test_servo_interaction.py).

Notation
--------
A point p = (x, y, z) in the camera frame C (optical axis +z) has

    distance   rho   = |p|                              (the paper's d)
    depth      z                                        (the paper's z in eq. 3)
    incidence  alpha = atan2(sqrt(x^2 + y^2), z)         in [0, 92.5 deg] for a 185 deg lens
    azimuth    theta = atan2(y, x)

and image features, with ``k`` the scale of the image radius:

    r = k alpha,   (u, v) = r (cos theta, sin theta)

Normalisation of r (explicit everywhere): ``k = 1`` gives *normalised*
features, r = alpha in radians (the image scaled so that R = pi/2); ``k =
2R/pi`` gives *pixels* (eq. 1, r = 2R alpha/pi).  Use ``pixel_scale(R)``.

Sign convention
---------------
Every matrix here maps the **object twist** V = (v, w) -- the velocity of the
observed rigid body, expressed in the camera frame at the camera origin, so a
point of the body moves as p_dot = v + w x p -- to the feature velocity:
s_dot = L V.  That is the convention of the printed eqs. (2) and (3) and the
natural one eye-to-hand (camera fixed, target moving).  The classic
eye-in-hand convention (twist of the camera, the scene fixed) is exactly the
negative: ``L_camera = -L``  (``camera_twist=True``).

Derivation (object twist, e_alpha, e_theta the spherical unit vectors):

    alpha_dot = e_alpha . p_dot / rho,     e_alpha = (cos a cos t, cos a sin t, -sin a)
    theta_dot = e_theta . p_dot / (rho sin a),   e_theta = (-sin t, cos t, 0)
    p_dot     = v + w x p,  and  e_alpha . (w x s) = -e_theta . w,  e_theta . (w x s) = e_alpha . w

    L_alpha = [ cos a cos t/rho,  cos a sin t/rho, -sin a/rho,  -sin t,        cos t,        0 ]
    L_theta = [-sin t/(rho sin a), cos t/(rho sin a), 0,     -cot a cos t, -cot a sin t,  1 ]

and with (u, v) = alpha (cos t, sin t), w = (u, v), n = w / |w|, J = [[0, 1], [-1, 0]]:

    L_uv[:, 0:2] = (1/rho) [ (a/sin a) I + g1(a) w w^T ],   g1 = (cos a - a/sin a)/a^2   -> -2/3
    L_uv[:, 2]   = -(sin a / a) w / rho                                                   -> -w/rho
    L_uv[:, 3:5] = [ (a cot a) I - g2(a) w w^T ] J,         g2 = (a cot a - 1)/a^2        -> -1/3
    L_uv[:, 5]   = (-v, u)

Written with u, v, r = a this is entry for entry the printed eq. (2) with d =
rho; the form above has no 0/0 on the optical axis, where

    L_uv(r -> 0) = [[1/rho, 0, 0, 0, 1, 0], [0, 1/rho, 0, -1, 0, 0]]     (the pinhole limit).

The (r, theta) pair has no limit at r = 0: the r row tends to
[cos t/rho, sin t/rho, 0, -sin t, cos t, 0], which depends on the direction
of approach, and the theta row grows as 1/r.  ``interaction_rtheta``
returns a NaN theta row for points closer than ``min_incidence`` to the axis
(and a NaN r row exactly on it); ``safetyd.servo.stacking`` drops NaN rows.

Shapes: ``p_C`` (N, 3); feature arrays (N, 2); matrices (N, 2, 6).
"""

from __future__ import annotations

import math

import numpy as np

from safetyd.types import FloatArray

_SMALL = 1e-3          # below this incidence (rad) the Taylor series is used
MIN_INCIDENCE = math.radians(0.5)


def pixel_scale(radius_px: float) -> float:
    """k = 2R/pi: pixels per radian of incidence (eq. 1)."""
    return 2.0 * radius_px / math.pi


# ----------------------------------------------------------------------
# projection
def spherical(p_C) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(alpha, theta, rho) of camera-frame points (N, 3)."""
    p = np.atleast_2d(np.asarray(p_C, dtype=float))
    q = np.hypot(p[:, 0], p[:, 1])
    return np.arctan2(q, p[:, 2]), np.arctan2(p[:, 1], p[:, 0]), np.linalg.norm(p, axis=1)


def features_uv(p_C, k: float = 1.0) -> FloatArray:
    """(N, 2) (u, v) = k alpha (cos theta, sin theta)."""
    a, t, _ = spherical(p_C)
    return np.stack([k * a * np.cos(t), k * a * np.sin(t)], axis=1)


def features_rtheta(p_C, k: float = 1.0) -> FloatArray:
    """(N, 2) (r, theta) = (k alpha, theta)."""
    a, t, _ = spherical(p_C)
    return np.stack([k * a, t], axis=1)


# ----------------------------------------------------------------------
# smooth scalar functions of the incidence
def _a_over_sin(a: FloatArray) -> FloatArray:
    small = a < _SMALL
    s = np.where(small, 1.0, np.sin(np.where(small, 1.0, a)))
    return np.where(small, 1.0 + a * a / 6.0, np.where(small, 1.0, a) / s)


def _sin_over_a(a: FloatArray) -> FloatArray:
    return 1.0 / _a_over_sin(a)


def _a_cot(a: FloatArray) -> FloatArray:
    return np.cos(a) * _a_over_sin(a)


def _g1(a: FloatArray) -> FloatArray:
    """(cos a - a/sin a)/a^2 = -2/3 + a^2/45 + O(a^4)."""
    small = a < _SMALL
    aa = np.where(small, 1.0, a)
    return np.where(small, -2.0 / 3.0 + a * a / 45.0, (np.cos(aa) - aa / np.sin(aa)) / (aa * aa))


def _g2(a: FloatArray) -> FloatArray:
    """(a cot a - 1)/a^2 = -1/3 - a^2/45 + O(a^4)."""
    small = a < _SMALL
    aa = np.where(small, 1.0, a)
    return np.where(small, -1.0 / 3.0 - a * a / 45.0, (aa * np.cos(aa) / np.sin(aa) - 1.0) / (aa * aa))


# ----------------------------------------------------------------------
# interaction matrices
def interaction_uv(uv, rho, k: float = 1.0, camera_twist: bool = False) -> FloatArray:
    """(N, 2, 6) interaction matrices of (u, v) features.

    uv: (N, 2) features in the units given by k (k = 1 normalised, k = 2R/pi pixels);
    rho: (N,) distance of each point from the camera centre (m).
    """
    uv = np.atleast_2d(np.asarray(uv, dtype=float))
    rho = np.broadcast_to(np.asarray(rho, dtype=float), (uv.shape[0],))
    w = uv / k                                        # normalised, |w| = alpha
    a = np.hypot(w[:, 0], w[:, 1])
    I = np.eye(2)
    Jr = np.array([[0.0, 1.0], [-1.0, 0.0]])
    wwT = w[:, :, None] * w[:, None, :]
    L = np.zeros((uv.shape[0], 2, 6))
    # L_v,xy = (1/rho) [(a/sin a) I + g1 w w^T]
    L[:, :, 0:2] = (_a_over_sin(a)[:, None, None] * I + _g1(a)[:, None, None] * wwT) / rho[:, None, None]
    # L_v,z = -(sin a / a) w / rho
    L[:, :, 2] = -_sin_over_a(a)[:, None] * w / rho[:, None]
    # L_w,xy = [(a cot a) I - g2 w w^T] J
    L[:, :, 3:5] = (_a_cot(a)[:, None, None] * I - _g2(a)[:, None, None] * wwT) @ Jr
    # L_w,z = (-v, u)
    L[:, 0, 5] = -w[:, 1]
    L[:, 1, 5] = w[:, 0]
    L *= k                                            # d(k w)/dt = k dw/dt
    return -L if camera_twist else L


def interaction_rtheta(rtheta, rho, k: float = 1.0, camera_twist: bool = False,
                       min_incidence: float = MIN_INCIDENCE) -> FloatArray:
    """(N, 2, 6) interaction matrices of (r, theta) features.

    rtheta: (N, 2) with r in the units given by k; theta in radians.  Points
    with alpha < min_incidence get a NaN theta row, alpha = 0 a NaN r row too
    (no limit on the axis).
    """
    rt = np.atleast_2d(np.asarray(rtheta, dtype=float))
    rho = np.broadcast_to(np.asarray(rho, dtype=float), (rt.shape[0],))
    a = rt[:, 0] / k
    t = rt[:, 1]
    ca, sa, ct, st = np.cos(a), np.sin(a), np.cos(t), np.sin(t)
    with np.errstate(divide="ignore", invalid="ignore"):
        cot = ca / sa
        L = np.zeros((rt.shape[0], 2, 6))
        # L_alpha = [cos a cos t/rho, cos a sin t/rho, -sin a/rho, -sin t, cos t, 0]   (times k for r)
        L[:, 0] = k * np.stack([ca * ct / rho, ca * st / rho, -sa / rho, -st, ct, np.zeros_like(a)], axis=1)
        # L_theta = [-sin t/(rho sin a), cos t/(rho sin a), 0, -cot a cos t, -cot a sin t, 1]
        L[:, 1] = np.stack([-st / (rho * sa), ct / (rho * sa), np.zeros_like(a), -cot * ct, -cot * st,
                            np.ones_like(a)], axis=1)
    L[a < min_incidence, 1] = np.nan                  # theta row: unbounded near the axis
    L[a <= 0.0, 0] = np.nan                          # r row: direction-dependent limit on the axis
    return -L if camera_twist else L


# ----------------------------------------------------------------------
# the equations exactly as printed in the paper (for the comparison in the docs and tests)
def printed_eq2(u: float, v: float, r: float, alpha: float, d: float) -> FloatArray:
    """(2, 6) the paper's eq. (2), transcribed literally."""
    csc, cot, c, s = 1.0 / math.sin(alpha), 1.0 / math.tan(alpha), math.cos(alpha), math.sin(alpha)
    return np.array([
        [(u * u * c + r * v * v * csc) / (d * r * r), u * v * (c - r * csc) / (d * r * r), -u * s / (d * r),
         u * v * (r * cot - 1.0) / (r * r), (u * u + r * v * v * cot) / (r * r), -v],
        [u * v * (c - r * csc) / (d * r * r), (v * v * c + r * u * u * csc) / (d * r * r), -v * s / (d * r),
         (-v * v - r * u * u * cot) / (r * r), u * v * (1.0 - r * cot) / (r * r), u],
    ])


def printed_eq3(r: float, theta: float, z: float) -> FloatArray:
    """(2, 6) the paper's eq. (3), transcribed literally (its r inside cos/cot)."""
    c, s, cot = math.cos(r), math.sin(r), 1.0 / math.tan(r)
    ct, st = math.cos(theta), math.sin(theta)
    return np.array([
        [c * c * ct / z, c * c * st / z, -c * s / z, -st, ct, 0.0],
        [-cot * st / z, cot * ct / z, 0.0, -cot * ct, -cot * st, 1.0],
    ])
