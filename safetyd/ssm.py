"""Speed and separation monitoring (ISO/TS 15066, clause 5.5.4), per link-person pair.

Protective separation distance at speed scale s in [0, 1]:

    S_p(s) = v_h * (T_r + T_s(s)) + v_r(s) * T_r + S_s(s) + C + Z_d + Z_r

    v_h     the person's speed toward the arm: max(ssm.human_speed_mps, the
            track's speed toward the arm, its velocity component toward the
            link's nearest point)                                   [m/s]
    v_r(s)  = s * v_r1, v_r1 = max(0, the link's speed toward the person at
            the nominal task speed) -- motion away costs nothing     [m/s]
    T_r     = robot.reaction_time_s + the measured pipeline latency  [s]
    T_s(s)  = T_s1 * s            (T_s1 = robot.stopping_time_s)     [s]
    S_s(s)  = S_s1 * s^2          (S_s1 = robot.stopping_distance_m) [m]
    C       = ssm.intrusion_distance_m                               [m]
    Z_d     = the track's position uncertainty (track.z_d)           [m]
    Z_r     = robot.position_uncertainty_m                           [m]

Braking model: the arm brakes along its path with a constant deceleration of
its speed scale, so from scale s it stops in a time proportional to s and over
a distance proportional to s^2; at s = 1 these are the configured (measured)
full-speed values.  The braking terms do not depend on the direction of
motion: the person keeps walking while the arm brakes (v_h * T_s) and a
braking arm may curve toward them (S_s).  Only v_r, the arm's own approach,
is direction-dependent.

S_p(s) = A s^2 + B s + K with

    A = S_s1,   B = v_h * T_s1 + v_r1 * T_r,   K = v_h * T_r + C + Z_d + Z_r,

so the largest s in [0, 1] with S_p(s) <= S (the separation) is the positive
root of A s^2 + B s + (K - S) = 0, written in the cancellation-free form

    s* = 2 (S - K) / (B + sqrt(B^2 + 4 A (S - K)))

(valid for A = 0 and B = 0 too), clipped to 1.  Where S <= K no speed is safe:
protective stop.  The warning distance is S_p(1) + ssm.warning_margin_m.

Separation.  Proximity measures d between the link and the person's capsule
inflated by Z_d, so d = S - Z_d: the separation from the person's body is
S = d + Z_d and Z_d is counted exactly once, inside S_p.  On contact (d = 0)
S is unknown in [0, Z_d]; we take S = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safetyd.config import ZoneConfig
from safetyd.proximity import ProximityResult
from safetyd.types import FloatArray, Track

# a scale below this is no usable motion: treated as "no safe speed" (STOP)
MIN_SPEED_SCALE = 1e-3


@dataclass(frozen=True)
class SsmParams:
    """The configured SSM constants (zone file)."""

    human_speed_mps: float      # K of ISO 13855, lower bound of v_h
    reaction_time_s: float      # configured part of T_r
    stopping_time_s: float      # T_s1, at full speed
    stopping_distance_m: float  # S_s1, at full speed
    intrusion_distance_m: float  # C
    robot_uncertainty_m: float  # Z_r
    warning_margin_m: float
    max_tcp_speed_mps: float    # worst-case v_r1 when the task's nominal speed is unknown

    @staticmethod
    def from_config(cfg: ZoneConfig) -> "SsmParams":
        return SsmParams(cfg.ssm.human_speed_mps, cfg.robot.reaction_time_s, cfg.robot.stopping_time_s,
                         cfg.robot.stopping_distance_m, cfg.ssm.intrusion_distance_m,
                         cfg.robot.position_uncertainty_m, cfg.ssm.warning_margin_m, cfg.robot.max_tcp_speed_mps)


def protective_distance(p: SsmParams, s, v_h, v_r1, T_r, Z_d):
    """S_p(s) (m); every argument may be an array of matching shape."""
    # S_p = v_h (T_r + T_s1 s) + s v_r1 T_r + S_s1 s^2 + C + Z_d + Z_r
    return (v_h * (T_r + p.stopping_time_s * s) + s * v_r1 * T_r + p.stopping_distance_m * s * s
            + p.intrusion_distance_m + Z_d + p.robot_uncertainty_m)


def terms(p: SsmParams, s: float, v_h: float, v_r1: float, T_r: float, Z_d: float, S: float) -> dict:
    """Every term of S_p(s) as plain floats, for logs and the decision record."""
    T_s = p.stopping_time_s * s
    S_s = p.stopping_distance_m * s * s
    v_r = s * v_r1
    S_p = v_h * (T_r + T_s) + v_r * T_r + S_s + p.intrusion_distance_m + Z_d + p.robot_uncertainty_m
    return {"S": float(S), "S_p": float(S_p), "s": float(s), "v_h": float(v_h), "v_r": float(v_r),
            "T_r": float(T_r), "T_s": float(T_s), "S_s": float(S_s), "C": p.intrusion_distance_m,
            "Z_d": float(Z_d), "Z_r": p.robot_uncertainty_m}


def max_speed_scale(p: SsmParams, S, v_h, v_r1, T_r, Z_d) -> FloatArray:
    """Largest s in [0, 1] with S_p(s) <= S, per pair; 0 where none exists.

    S, v_h, v_r1, Z_d: (P,) arrays; T_r: scalar or (P,).
    """
    S = np.asarray(S, dtype=float)
    A = p.stopping_distance_m
    # B = v_h T_s1 + v_r1 T_r ;  K = v_h T_r + C + Z_d + Z_r
    B = v_h * p.stopping_time_s + v_r1 * T_r
    K = v_h * T_r + p.intrusion_distance_m + Z_d + p.robot_uncertainty_m
    D = S - K
    Dp = np.maximum(D, 0.0)
    # s* = 2 D / (B + sqrt(B^2 + 4 A D))
    den = B + np.sqrt(B * B + 4.0 * A * Dp)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(den > 0.0, 2.0 * Dp / np.where(den > 0.0, den, 1.0), np.inf)
    s = np.minimum(s, 1.0)
    return np.where(D > 0.0, s, 0.0)


@dataclass(frozen=True)
class SsmResult:
    """SSM of every pair of a ProximityResult (same pair order).

    S: (P,) separation (m).  v_h, v_r1, Z_d: (P,) terms.  T_r: s.
    K: (P,) S_p(0).  S_p1: (P,) S_p(1).  W: (P,) warning distance.
    s: (P,) largest safe speed scale (0: none).
    """

    S: FloatArray
    v_h: FloatArray
    v_r1: FloatArray
    Z_d: FloatArray
    T_r: float
    K: FloatArray
    S_p1: FloatArray
    W: FloatArray
    s: FloatArray

    def terms(self, p: SsmParams, k: int, s: float) -> dict:
        """S_p terms of pair k evaluated at scale s."""
        return terms(p, s, self.v_h[k], self.v_r1[k], self.T_r, self.Z_d[k], self.S[k])


def evaluate(p: SsmParams, prox: ProximityResult, tracks: tuple[Track, ...], latency_s: float,
             worst_case_vr: bool = False) -> SsmResult:
    """SSM for every pair of ``prox``.

    worst_case_vr: every link approaches at ``robot.max_tcp_speed_mps`` (when
    the task's nominal velocities are unknown, or for a motion not planned by
    the task such as the REORIENT turn).
    """
    return evaluate_both(p, prox, tracks, latency_s, worst_case_vr, False)[0]


def evaluate_both(p: SsmParams, prox: ProximityResult, tracks: tuple[Track, ...], latency_s: float,
                  worst_case_task: bool, with_worst: bool) -> tuple[SsmResult, SsmResult | None]:
    """(task SSM, worst-case SSM or None) sharing the separation and v_h work."""
    ti = prox.track_index
    if len(ti):
        # per track: x, y, vx, vy, speed toward the arm, z_d
        X = np.array([(*np.asarray(t.xy, dtype=float).tolist(), *np.asarray(t.v, dtype=float).tolist(),
                       t.speed_toward_arm, t.z_d) for t in tracks], dtype=float)[ti]
    else:
        X = np.zeros((0, 6))
    Z_d = X[:, 5]
    S = np.where(prox.distance > 0.0, prox.distance + Z_d, 0.0)
    v_h = _human_speed(p, prox, X)
    # T_r = configured reaction time + measured pipeline latency
    T_r = p.reaction_time_s + float(latency_s)
    worst = None
    if with_worst or worst_case_task:
        worst = _finish(p, S, v_h, np.full(len(S), p.max_tcp_speed_mps), T_r, Z_d)
    task = worst if worst_case_task else _finish(p, S, v_h, np.maximum(prox.speed_toward, 0.0), T_r, Z_d)
    return task, (worst if with_worst else None)


def _finish(p: SsmParams, S, v_h, v_r1, T_r, Z_d) -> SsmResult:
    s = max_speed_scale(p, S, v_h, v_r1, T_r, Z_d)
    K = protective_distance(p, 0.0, v_h, v_r1, T_r, Z_d)
    S_p1 = protective_distance(p, 1.0, v_h, v_r1, T_r, Z_d)
    return SsmResult(S, v_h, v_r1, Z_d, T_r, K, S_p1, S_p1 + p.warning_margin_m, s)


def _human_speed(p: SsmParams, prox: ProximityResult, X) -> FloatArray:
    """(P,) v_h = max(K, track speed toward the arm's axis, velocity toward the link's nearest point).

    X: (P, 6) per-pair track rows (x, y, vx, vy, speed toward arm, z_d).
    """
    if len(X) == 0:
        return np.zeros(0)
    u = prox.point_on_link[:, :2] - X[:, 0:2]
    v = X[:, 2:4]
    un = np.sqrt(np.einsum("ij,ij->i", u, u))
    ok = un > 1e-9
    toward_link = np.where(ok, np.einsum("ij,ij->i", v, u) / np.where(ok, un, 1.0),
                           np.sqrt(np.einsum("ij,ij->i", v, v)))
    return np.maximum(np.maximum(X[:, 4], toward_link), p.human_speed_mps)
