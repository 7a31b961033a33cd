"""The end-effector's pose from its colour mark seen by one or more fisheye
cameras: virtual visual servoing (VVS) with the (u, v) interaction matrices.

Virtual visual servoing moves a *virtual* tool pose X until the mark
projected from it matches the observed pixels; with the exact interaction
matrices and lambda = 1 it is Gauss-Newton on the reprojection error:

    e  = s(X) - s_obs                       (2M,) pixels, every observed point of every camera
    J  = [L_uv(s_c(X), rho) W_CT]_c         (2M, 6),  s_dot = J V_T (body twist of the tool)
    xi = -(J^T J + mu I)^-1 J^T e           (Levenberg-Marquardt, mu -> 0 near the solution)
    X <- X exp(xi)

The residual reported is the RMS reprojection error (pixels).  ``ok`` needs
at least ``min_points`` observations over all cameras (4 by default: a
single camera gives a PnP problem that 3 points leave ambiguous), a
converged iteration, a well-conditioned J and an RMS residual below
``max_rms_px`` (a mismatched or occluded point shows there).

This is the vision side of the supervisor's pose cross-check (SPEC §3):
``pose_disagreement`` gives the position and angle between the visual and
the encoder pose.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Mapping, Sequence

import numpy as np

from safetyd import geometry
from safetyd.servo import interaction
from safetyd.servo.twist import exp_twist, twist_transform
from safetyd.types import FloatArray


@dataclass(frozen=True)
class EstimatorSettings:
    max_iterations: int = 30
    step_tol: float = 1e-9              # |xi| (m, rad) that counts as converged
    max_rms_px: float = 2.5
    min_points: int = 4
    max_condition: float = 1e7


@lru_cache(maxsize=4)
def _default_points_tool(model: str = "pa10") -> tuple[tuple[str, tuple[float, float, float]], ...]:
    from safetyd.arm_model import ArmModel
    pts = ArmModel.load(model).mark_points_tool()
    return tuple((n, tuple(float(c) for c in p)) for n, p in pts.items())


def default_points_tool(model: str = "pa10") -> dict[str, FloatArray]:
    """{mark point name: (3,) position in the tool frame} of a known arm model."""
    return {n: np.array(p) for n, p in _default_points_tool(model)}


def _as_list(cameras, observations) -> list[Mapping[str, FloatArray]]:
    if isinstance(observations, Mapping):
        return [observations.get(c.name, {}) for c in cameras]
    obs = list(observations)
    if len(obs) != len(cameras):
        raise ValueError(f"{len(obs)} observation sets for {len(cameras)} cameras")
    return obs


def _residual_and_jacobian(cameras, obs, points_tool, X_BT, weights=None):
    """e (2M,) pixels and J (2M, 6) for the tool body twist, over observed
    points, each point's rows scaled by the square root of its weight."""
    es, Js = [], []
    for c, (cam, ob) in enumerate(zip(cameras, obs)):
        names = [n for n in ob if n in points_tool]
        if not names:
            continue
        k = interaction.pixel_scale(cam.radius_px)
        X_CT = cam.X_CB @ X_BT
        p_C = geometry.transform_points(X_CT, np.stack([points_tool[n] for n in names]))
        _, _, rho = interaction.spherical(p_C)
        s = interaction.features_uv(p_C, k)
        s_obs = np.stack([np.asarray(ob[n], dtype=float) for n in names]) - (cam.cx, cam.cy)
        sw = np.sqrt(np.array([1.0 if weights is None else float(weights[c].get(n, 1.0)) for n in names]))
        # e = s(X) - s_obs
        es.append(((s - s_obs) * sw[:, None]).reshape(-1))
        # J = L_uv W_CT
        Js.append((interaction.interaction_uv(s, rho, k) @ twist_transform(X_CT) * sw[:, None, None]).reshape(-1, 6))
    if not es:
        return np.zeros(0), np.zeros((0, 6))
    return np.concatenate(es), np.concatenate(Js)


def estimate_tool_pose(cameras: Sequence, observations, X_init: FloatArray,
                       points_tool: Mapping[str, FloatArray] | None = None,
                       settings: EstimatorSettings = EstimatorSettings(),
                       weights: Sequence[Mapping[str, float]] | None = None) -> tuple[FloatArray, float, bool]:
    """Tool pose from the mark's pixels.

    cameras: FisheyeCamera list; observations: per camera (same order, or a
    dict by camera name) {mark point name: (2,) (col, row)}; X_init: (4, 4)
    starting X_B_tool (the encoder pose).  points_tool: {name: (3,)} mark
    points in the tool frame (default: the PA10 model's).  weights: optional,
    per camera {name: w in (0, 1]} (``safetyd.servo.mark.observe_weighted``).

    Returns (X_B_tool (4, 4), RMS reprojection residual in pixels, ok).
    """
    pts = default_points_tool() if points_tool is None else {n: np.asarray(p, dtype=float)
                                                              for n, p in points_tool.items()}
    obs = _as_list(cameras, observations)
    n_obs = sum(1 for ob in obs for n in ob if n in pts)
    X = np.array(X_init, dtype=float)
    e, J = _residual_and_jacobian(cameras, obs, pts, X, weights)
    if n_obs == 0:
        return X, float("inf"), False
    cost = float(e @ e)
    mu = 1e-3 * float(np.trace(J.T @ J)) / 6.0
    converged = False
    for _ in range(settings.max_iterations):
        H = J.T @ J
        g = J.T @ e
        # xi = -(J^T J + mu I)^-1 J^T e
        xi = -np.linalg.solve(H + mu * np.eye(6), g)
        X_new = X @ exp_twist(xi)
        e_new, J_new = _residual_and_jacobian(cameras, obs, pts, X_new, weights)
        cost_new = float(e_new @ e_new)
        if cost_new <= cost:
            X, e, J, cost = X_new, e_new, J_new, cost_new
            mu *= 0.1
            if np.linalg.norm(xi) < settings.step_tol:
                converged = True
                break
        else:
            mu *= 10.0
            if mu > 1e12:
                break
        if np.linalg.norm(xi) < settings.step_tol:
            converged = True
            break
    rms = float(np.sqrt(cost / max(n_obs, 1)))          # per point, 2-D
    cond = float(np.linalg.cond(J)) if J.shape[0] >= 6 else np.inf
    ok = (converged and n_obs >= settings.min_points and cond <= settings.max_condition
          and rms <= settings.max_rms_px)
    return X, rms, bool(ok)


def pose_disagreement(X_a: FloatArray, X_b: FloatArray) -> tuple[float, float]:
    """(distance (m) between the origins, rotation angle (rad) between the orientations)."""
    dp = float(np.linalg.norm(X_a[:3, 3] - X_b[:3, 3]))
    R = X_a[:3, :3].T @ X_b[:3, :3]
    return dp, float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
