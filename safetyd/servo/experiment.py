"""The paper's two-camera servoing simulation (§V, Figs. 3-9), pure kinematics.

Two fisheye cameras at (-1, 0, 0) and (1, 0, 0), optical axes up (+z), watch
a target of 5 points on the end-effector E.  E crosses the workspace from
(0, -1, H) to (0, +1, H) -- 2 m -- while turning 90 deg about X and 180 deg
about Z (R* = Rz(180) Rx(90), a 180 deg rotation about (0, 1, 1)/sqrt 2);
H is E's height above the cameras.  Each step:

    e = s(X_BE) - s*                 (theta wrapped)
    V = -lambda J^+ e                (J: both cameras stacked, current depths)
    X_BE <- X_BE exp(V dt)           (V is E's body twist)

The paper's H is not given; ``sweep`` runs several.  The desired features s*
are those seen at the goal pose, so the path's end is the goal and its
deviation from the straight segment start-goal is what the paper measures
(0.42 m for (u, v), 0.08 m for (r, theta)).

The 180 deg turn: the total rotation is exactly 180 deg, so for a target
symmetric under it, turning either way is equally good and the law can
stall on the saddle between them.  The default target is asymmetric (so the
task is not exactly symmetric); ``SYMMETRIC_TARGET`` shows the trap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from safetyd import geometry
from safetyd.servo import control, interaction, stacking
from safetyd.servo.twist import exp_twist
from safetyd.types import FloatArray

# 5 points in E (m): a planar, deliberately asymmetric layout, 0.1-0.15 m from E's origin
TARGET_E = np.array([[0.0, 0.0, 0.0], [0.15, 0.0, 0.0], [0.0, 0.10, 0.0],
                     [-0.10, -0.05, 0.0], [0.05, -0.10, 0.05]])
# a square and its centre: invariant under the half-turn about z
SYMMETRIC_TARGET = np.array([[0.0, 0.0, 0.0], [0.1, 0.1, 0.0], [-0.1, 0.1, 0.0],
                             [-0.1, -0.1, 0.0], [0.1, -0.1, 0.0]])


@dataclass(frozen=True)
class ExperimentConfig:
    features: stacking.Kind = "uv"
    height: float = 1.0                         # H: E's height above the cameras (m)
    r_units: Literal["normalised", "pixels"] = "normalised"   # scale of r (and u, v)
    lam: float = 1.0                            # lambda (1/s)
    dt: float = 0.01                            # integration step (s)
    duration: float = 15.0                      # simulated time (s)
    radius_px: float = 235.0                    # R of both cameras (for pixel features and figures)
    fov: float = math.radians(185.0)
    camera_x: float = 1.0                       # cameras at (-camera_x, 0, 0) and (+camera_x, 0, 0)
    half_span: float = 1.0                      # E from (0, -half_span, H) to (0, +half_span, H)
    goal_rpy: tuple[float, float, float] = (math.pi / 2, 0.0, math.pi)   # Rz(180) Rx(90)
    target_E: FloatArray = field(default_factory=lambda: TARGET_E.copy())

    @property
    def k(self) -> float:
        return interaction.pixel_scale(self.radius_px) if self.r_units == "pixels" else 1.0

    def cameras(self) -> list[FloatArray]:
        """X_BC of the left and right cameras (identity orientation: axes of B, optical axis up)."""
        return [geometry.pose(np.eye(3), [-self.camera_x, 0.0, 0.0]),
                geometry.pose(np.eye(3), [self.camera_x, 0.0, 0.0])]

    def start(self) -> FloatArray:
        return geometry.pose(np.eye(3), [0.0, -self.half_span, self.height])

    def goal(self) -> FloatArray:
        return geometry.pose_rpy([0.0, self.half_span, self.height], self.goal_rpy)


@dataclass(frozen=True)
class ExperimentResult:
    config: ExperimentConfig
    t: FloatArray                  # (T,)
    X_BE: FloatArray               # (T, 4, 4) end-effector poses
    s: FloatArray                  # (T, M) features
    e: FloatArray                  # (T, M) errors (theta wrapped)
    V: FloatArray                  # (T, 6) body twist commanded at each step
    image_px: FloatArray           # (T, cameras, points, 2) pixel offsets (u, v) from the principal point
    is_angle: np.ndarray           # (M,)
    camera: np.ndarray             # (M,)

    @property
    def path(self) -> FloatArray:
        """(T, 3) positions of E's origin."""
        return self.X_BE[:, :3, 3]

    @property
    def max_deviation(self) -> float:
        """Largest distance of E's path from the straight segment start-goal (m)."""
        return path_deviation(self.path, self.config.start()[:3, 3], self.config.goal()[:3, 3])

    @property
    def final_position_error(self) -> float:
        return float(np.linalg.norm(self.X_BE[-1, :3, 3] - self.config.goal()[:3, 3]))

    @property
    def final_rotation_error(self) -> float:
        """Angle (rad) between the final and the goal orientation."""
        R = self.X_BE[-1, :3, :3].T @ self.config.goal()[:3, :3]
        return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))

    @property
    def converged(self) -> bool:
        return self.final_position_error < 1e-3 and self.final_rotation_error < math.radians(0.1)


def path_deviation(path: FloatArray, a: FloatArray, b: FloatArray) -> float:
    """Largest distance (m) of the points of path (T, 3) from the segment a-b."""
    d = b - a
    tau = np.clip((path - a) @ d / (d @ d), 0.0, 1.0)
    return float(np.linalg.norm(path - (a + tau[:, None] * d), axis=1).max())


def run(cfg: ExperimentConfig) -> ExperimentResult:
    """Integrate the closed loop from the start pose for cfg.duration seconds."""
    cams = cfg.cameras()
    amax = 0.5 * cfg.fov
    goal = stacking.stack(cams, cfg.goal(), cfg.target_E, cfg.features, cfg.k, amax)
    X = cfg.start()
    n_steps = int(round(cfg.duration / cfg.dt))
    ts, Xs, ss, es, Vs, ims = [], [], [], [], [], []
    kpx = interaction.pixel_scale(cfg.radius_px)
    for i in range(n_steps + 1):
        st = stacking.stack(cams, X, cfg.target_E, cfg.features, cfg.k, amax)
        # e = s - s*  (theta wrapped)
        e = control.feature_error(st.s, goal.s, st.is_angle)
        valid = st.valid & goal.valid
        # V = -lambda J^+ e
        V = control.control_law(st.J, e, cfg.lam, valid)
        ts.append(i * cfg.dt)
        Xs.append(X)
        ss.append(st.s)
        es.append(e)
        Vs.append(V)
        ims.append(np.stack([interaction.features_uv(geometry.transform_points(geometry.invert(C) @ X, cfg.target_E), kpx)
                             for C in cams]))
        # X <- X exp(V dt)
        X = X @ exp_twist(V * cfg.dt)
    return ExperimentResult(cfg, np.array(ts), np.array(Xs), np.array(ss), np.array(es), np.array(Vs),
                            np.array(ims), goal.is_angle, goal.camera)


def sweep(heights, features=("uv", "rtheta"), **kw) -> dict[tuple[str, float], ExperimentResult]:
    """Run the experiment for every (feature set, height)."""
    out = {}
    for f in features:
        for h in heights:
            out[(f, float(h))] = run(ExperimentConfig(features=f, height=float(h), **kw))
    return out
