"""Several fixed cameras watching one target on the end-effector (eye-to-hand).

For camera c with pose X_BC, the end-effector E at X_BE and the target's
points P_E (N, 3) in E:

    p_C   = X_CE P_E,        X_CE = X_CB X_BE
    s_c   = features of p_C                         (2N,)
    J_c   = L_c(s_c, rho) W_CE                      (2N, 6),   W_CE = twist_transform(X_CE)

so that s_c_dot = J_c V_E with V_E the end-effector's twist expressed in E
(body twist: its own axes, its own origin).  Stacking every camera,

    s = [s_1; ...; s_m],   J = [J_1; ...; J_m]         s_dot = J V_E.

Rows whose point is outside the camera's field of view, or whose matrix is
undefined (the theta row within ``min_incidence`` of the optical axis) are
marked invalid and dropped by ``safetyd.servo.control``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Mapping, Sequence

import numpy as np

from safetyd import geometry
from safetyd.servo import interaction
from safetyd.servo.twist import twist_transform
from safetyd.types import FloatArray

Kind = Literal["uv", "rtheta"]


@dataclass(frozen=True)
class Stack:
    """Stacked features of all cameras; M = 2 * (points) * (cameras) rows."""
    s: FloatArray            # (M,) features
    J: FloatArray            # (M, 6) s_dot = J V_E (body twist of E)
    valid: np.ndarray        # (M,) bool: row usable
    is_angle: np.ndarray     # (M,) bool: row is a theta (wrap its error)
    camera: np.ndarray       # (M,) int: camera index of the row
    point: np.ndarray        # (M,) int: point index of the row
    rho: FloatArray          # (M,) distance of the row's point from its camera (m)


def camera_features(X_CE: FloatArray, P_E: FloatArray, kind: Kind, k: float = 1.0,
                    max_incidence: float = np.pi, min_incidence: float = interaction.MIN_INCIDENCE,
                    ) -> tuple[FloatArray, FloatArray, np.ndarray, FloatArray]:
    """One camera: features (N, 2), J (N, 2, 6) for the body twist of E, valid (N, 2), rho (N,)."""
    p_C = geometry.transform_points(X_CE, np.atleast_2d(P_E))
    a, _, rho = interaction.spherical(p_C)
    if kind == "uv":
        s = interaction.features_uv(p_C, k)
        L = interaction.interaction_uv(s, rho, k)
    elif kind == "rtheta":
        s = interaction.features_rtheta(p_C, k)
        L = interaction.interaction_rtheta(s, rho, k, min_incidence=min_incidence)
    else:
        raise ValueError(f"unknown feature kind {kind!r} (expected 'uv' or 'rtheta')")
    # J_c = L W_CE
    J = L @ twist_transform(X_CE)
    valid = np.isfinite(J).all(axis=2) & (a <= max_incidence)[:, None]
    return s, np.where(valid[:, :, None], J, 0.0), valid, rho


def stack(X_BCs: Sequence[FloatArray], X_BE: FloatArray, P_E: FloatArray, kind: Kind,
          k: float | Sequence[float] = 1.0, max_incidence: float | Sequence[float] = np.pi,
          min_incidence: float = interaction.MIN_INCIDENCE) -> Stack:
    """Stack every camera's features and Jacobian (see module docstring)."""
    m = len(X_BCs)
    ks = np.broadcast_to(np.asarray(k, dtype=float), (m,))
    amax = np.broadcast_to(np.asarray(max_incidence, dtype=float), (m,))
    P_E = np.atleast_2d(np.asarray(P_E, dtype=float))
    n = P_E.shape[0]
    parts = []
    for c, X_BC in enumerate(X_BCs):
        X_CE = geometry.invert(X_BC) @ X_BE
        s, J, valid, rho = camera_features(X_CE, P_E, kind, ks[c], amax[c], min_incidence)
        parts.append((s.reshape(-1), J.reshape(-1, 6), valid.reshape(-1), np.repeat(rho, 2)))
    s = np.concatenate([p[0] for p in parts])
    J = np.concatenate([p[1] for p in parts])
    valid = np.concatenate([p[2] for p in parts])
    rho = np.concatenate([p[3] for p in parts])
    is_angle = np.tile([False, kind == "rtheta"], n * m)
    camera = np.repeat(np.arange(m), 2 * n)
    point = np.tile(np.repeat(np.arange(n), 2), m)
    return Stack(s, J, valid, is_angle, camera, point, rho)


def stack_observed(cameras: Sequence, X_BE: FloatArray, points_E: Mapping[str, FloatArray],
                   observations: Sequence[Mapping[str, FloatArray]], kind: Kind,
                   names: Sequence[str] | None = None) -> Stack:
    """Stack with *measured* features: observations[c] = {point name: (col, row)}
    seen by cameras[c] (FisheyeCamera).  Features are normalised (k = 1); each
    row's interaction matrix is taken at the measured feature with the depth of
    the point at the pose X_BE (the encoder pose).  Points a camera does not
    see give invalid rows, so every camera always contributes 2 len(names) rows
    in the same order (stack a goal the same way and subtract)."""
    names = list(points_E) if names is None else list(names)
    n = len(names)
    P_E = np.stack([np.asarray(points_E[nm], dtype=float) for nm in names])
    s_all, J_all, v_all, rho_all = [], [], [], []
    for cam, ob in zip(cameras, observations):
        X_CE = cam.X_CB @ X_BE
        p_C = geometry.transform_points(X_CE, P_E)
        _, _, rho = interaction.spherical(p_C)
        s = np.full((n, 2), np.nan)
        seen = np.array([nm in ob for nm in names])
        for i, nm in enumerate(names):
            if seen[i]:
                theta, alpha = cam.pixel_to_bearing(np.asarray(ob[nm], dtype=float))
                s[i] = (alpha * np.cos(theta), alpha * np.sin(theta)) if kind == "uv" else (alpha, theta)
        s_eval = np.where(np.isfinite(s), s, 0.0)
        if kind == "uv":
            L = interaction.interaction_uv(s_eval, rho)
        elif kind == "rtheta":
            L = interaction.interaction_rtheta(np.where(np.isfinite(s), s, [1.0, 0.0]), rho)
        else:
            raise ValueError(f"unknown feature kind {kind!r} (expected 'uv' or 'rtheta')")
        J = L @ twist_transform(X_CE)
        valid = np.isfinite(J).all(axis=2) & seen[:, None]
        s_all.append(s.reshape(-1))
        J_all.append(np.where(valid[:, :, None], J, 0.0).reshape(-1, 6))
        v_all.append(valid.reshape(-1))
        rho_all.append(np.repeat(rho, 2))
    m = len(cameras)
    return Stack(np.concatenate(s_all), np.concatenate(J_all), np.concatenate(v_all),
                 np.tile([False, kind == "rtheta"], n * m), np.repeat(np.arange(m), 2 * n),
                 np.tile(np.repeat(np.arange(n), 2), m), np.concatenate(rho_all))
