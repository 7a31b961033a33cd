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

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Mapping, Sequence

import numpy as np

from safetyd.servo import interaction
from safetyd.servo.twist import exp_twist
from safetyd.types import FloatArray


@dataclass(frozen=True)
class EstimatorSettings:
    max_iterations: int = 30
    step_tol: float = 1e-6              # |xi| (m, rad) that counts as converged (1 um, 1 urad)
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


class _Problem:
    """The observed points of every camera, stacked once per estimate:
    P (M, 3) tool-frame points, each row's camera rotation and translation
    (X_CB), pixel scale k and observed (u, v) = (col - cx, row - cy), and the
    square root of its weight."""

    def __init__(self, cameras, obs, points_tool, weights):
        P, R, t, k, s, sw = [], [], [], [], [], []
        for c, (cam, ob) in enumerate(zip(cameras, obs)):
            names = [n for n in ob if n in points_tool]
            if not names:
                continue
            X_CB = cam.X_CB
            kc = interaction.pixel_scale(cam.radius_px)
            for n in names:
                P.append(points_tool[n])
                R.append(X_CB[:3, :3])
                t.append(X_CB[:3, 3])
                k.append(kc)
                px = np.asarray(ob[n], dtype=float)
                s.append((px[0] - cam.cx, px[1] - cam.cy))
                sw.append(1.0 if weights is None else float(weights[c].get(n, 1.0)))
        self.n = len(P)
        if self.n:
            self.P, self.R_CB, self.t_CB = np.array(P, float), np.array(R, float), np.array(t, float)
            self.k, self.s_obs, self.sw = np.array(k, float), np.array(s, float), np.sqrt(np.array(sw, float))

    def residual_and_jacobian(self, X_BT: FloatArray) -> tuple[FloatArray, FloatArray]:
        """e (2M,) pixels and J (2M, 6) for the tool body twist, each point's
        rows scaled by the square root of its weight.

        With p_C = R_CB (R P + t) + t_CB and the body twist V = (v, w) of the
        tool, p_C_dot = R_CT (v + w x P), so  J = L_v R_CT [I, -[P]x]  where
        L_v = d(u, v)/d p_C is the translational block of the (u, v)
        interaction matrix (safetyd.servo.interaction.interaction_uv: the
        same matrix times the twist transformation W_CT, written per row)."""
        if self.n == 0:
            return np.zeros(0), np.zeros((0, 6))
        R, t = X_BT[:3, :3], X_BT[:3, 3]
        R_CT = self.R_CB @ R                                            # (M, 3, 3)
        p_C = np.einsum("mij,mj->mi", self.R_CB, self.P @ R.T + t) + self.t_CB
        x, y, z = p_C[:, 0], p_C[:, 1], p_C[:, 2]
        q = np.hypot(x, y)
        a = np.arctan2(q, z)
        rho = np.sqrt(q * q + z * z)
        with np.errstate(invalid="ignore", divide="ignore"):
            a_over_q = np.where(q > 0, a / q, 1.0 / np.maximum(z, 1e-12))
        w = np.stack([x * a_over_q, y * a_over_q], axis=1)              # normalised (u, v), |w| = alpha
        k = self.k
        e = ((k[:, None] * w - self.s_obs) * self.sw[:, None]).reshape(-1)
        # L_v = k [ (1/rho)((a/sin a) I + g1 w w^T) | -(sin a/a) w/rho ]      (M, 2, 3)
        aos = interaction._a_over_sin(a)
        g1 = interaction._g1(a)
        L = np.empty((self.n, 2, 3))
        L[:, :, :2] = g1[:, None, None] * (w[:, :, None] * w[:, None, :])
        L[:, 0, 0] += aos
        L[:, 1, 1] += aos
        L[:, :, 2] = -w / aos[:, None]
        L *= (k * self.sw / rho)[:, None, None]
        A = L @ R_CT                                                    # (M, 2, 3): d s / d v
        J = np.empty((self.n, 2, 6))
        J[:, :, :3] = A
        # -A [P]x: each row a becomes P x a
        Px, Py, Pz = self.P[:, 0, None], self.P[:, 1, None], self.P[:, 2, None]
        ax, ay, az = A[:, :, 0], A[:, :, 1], A[:, :, 2]
        J[:, :, 3] = Py * az - Pz * ay
        J[:, :, 4] = Pz * ax - Px * az
        J[:, :, 5] = Px * ay - Py * ax
        return e, J.reshape(-1, 6)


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
    prob = _Problem(cameras, obs, pts, weights)
    n_obs = prob.n
    X = np.array(X_init, dtype=float)
    e, J = prob.residual_and_jacobian(X)
    if n_obs == 0:
        return X, float("inf"), False
    cost = float(e @ e)
    mu = 1e-5 * float(np.trace(J.T @ J)) / 6.0
    converged = False
    I6 = np.eye(6)
    for _ in range(settings.max_iterations):
        H = J.T @ J
        g = J.T @ e
        # xi = -(J^T J + mu I)^-1 J^T e
        try:
            xi = -np.linalg.solve(H + mu * I6, g)
        except np.linalg.LinAlgError:           # singular (degenerate points): no estimate, not an error
            break
        step = math.sqrt(float(xi @ xi))
        if step < settings.step_tol:            # converged: the step would move X by < step_tol
            converged = True
            break
        X_new = X @ exp_twist(xi)
        e_new, J_new = prob.residual_and_jacobian(X_new)
        cost_new = float(e_new @ e_new)
        if cost_new <= cost:
            X, e, J, cost = X_new, e_new, J_new, cost_new
            mu *= 0.1
        else:
            mu *= 10.0
            if mu > 1e12:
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
