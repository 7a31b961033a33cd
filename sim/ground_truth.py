"""Ground truth of the simulated world at one instant.

People are upright capsules (segment a-b, radius) from the floor to the
head top; arm links are the URDF's capsules at the *true* joint positions
and velocities (``ArmModel.link_states``), with each link's speed: the
largest end-point speed (a rigid segment's fastest point is an end point).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

try:                         # the ufunc behind np.clip, without its per-call wrapper
    from numpy._core.umath import clip as _clip
except ImportError:          # numpy < 2
    from numpy.core.umath import clip as _clip

from safetyd.scoring import segment_distance  # noqa: F401  (one closed form for all ground truth)
from safetyd.types import FloatArray, LinkState


@dataclass(frozen=True)
class PersonTruth:
    """xy, v: (2,) m, m/s.  a, b: (3,) capsule segment (x, y, r) - (x, y, h - r).
    base, top: (3,) floor point and head top.  in_room: rendered at all."""

    id: str
    xy: FloatArray
    v: FloatArray
    height_m: float
    radius_m: float
    a: FloatArray
    b: FloatArray
    base: FloatArray
    top: FloatArray
    in_room: bool

    @property
    def radius(self) -> float:
        return self.radius_m


@dataclass(frozen=True)
class GroundTruth:
    """q, qdot: (n,) true joint positions and velocities (no encoder faults).
    links: true capsules with true end-point velocities; link_speeds: m/s per link."""

    t: float
    people: tuple[PersonTruth, ...]
    q: FloatArray
    qdot: FloatArray
    links: tuple[LinkState, ...]
    link_speeds: dict
    tool_position: FloatArray
    tool_azimuth: float
    light_level: float

    @property
    def arm_links(self) -> tuple[LinkState, ...]:
        return self.links

    @property
    def max_link_speed(self) -> float:
        return max(self.link_speeds.values()) if self.link_speeds else 0.0


def person_truth(pid: str, xy, v, height: float, radius: float, in_room: bool) -> PersonTruth:
    x, y = float(xy[0]), float(xy[1])
    return PersonTruth(pid, np.array([x, y]), np.asarray(v, dtype=float).copy(), float(height), float(radius),
                       np.array([x, y, radius]), np.array([x, y, height - radius]),
                       np.array([x, y, 0.0]), np.array([x, y, height]), bool(in_room))


def link_speeds(links) -> dict:
    out: dict[str, float] = {}
    for l in links:
        # |v| as np.linalg.norm computes it for a vector (sqrt of v . v), without its overhead
        s = max(math.sqrt(float(l.va.dot(l.va))), math.sqrt(float(l.vb.dot(l.vb))))
        out[l.name] = max(out.get(l.name, 0.0), s)
    return out


def segment_distances(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """(N, M) minimum distances between segments p0[i]-p1[i] (N, 3) and
    q0[j]-q1[j] (M, 3): the clamped closest-point solution, vectorised.

    The masks that select the degenerate branches (a point instead of a
    segment, parallel segments, t clamped) are applied only where some
    element needs them: np.where with an all-true mask returns the same
    values, so the result is the same as applying them all, at half the cost.
    """
    d1 = (p1 - p0)[:, None, :]                     # (N, 1, 3)
    d2 = (q1 - q0)[None, :, :]                     # (1, M, 3)
    r = p0[:, None, :] - q0[None, :, :]            # (N, M, 3)
    a = (d1 * d1).sum(axis=-1)                     # (N, 1)
    e = (d2 * d2).sum(axis=-1)                     # (1, M)
    b = (d1 * d2).sum(axis=-1)
    c = (d1 * r).sum(axis=-1)
    f = (d2 * r).sum(axis=-1)
    eps = 1e-12
    den = a * e - b * b
    den_ok = den > eps
    if den_ok.all():
        s = _clip((b * f - c * e) / den, 0.0, 1.0)
    else:
        s = np.where(den_ok, _clip((b * f - c * e) / np.where(den_ok, den, 1.0), 0.0, 1.0), 0.0)
    e_ok = e > eps
    e_all = bool(e_ok.all())
    t = (b * s + f) / e if e_all else np.where(e_ok, (b * s + f) / np.where(e_ok, e, 1.0), 0.0)
    # t outside [0, 1]: clamp it and recompute s
    a_ok = a > eps
    a_all = bool(a_ok.all())
    a_safe = a if a_all else np.where(a_ok, a, 1.0)
    t_lo = t < 0.0
    if t_lo.any():
        s = np.where(t_lo, _clip(-c / a_safe, 0.0, 1.0), s)
    t_hi = t > 1.0
    if t_hi.any():
        s = np.where(t_hi, _clip((b - c) / a_safe, 0.0, 1.0), s)
    t = _clip(t, 0.0, 1.0)
    # degenerate q (a point): t = 0, s from the projection of q0 on p; degenerate p: s = 0
    if not e_all:
        s = np.where(e_ok, s, _clip(-c / a_safe, 0.0, 1.0))
    if not a_all:
        s = np.where(a_ok, s, 0.0)
        t = np.where(a_ok, t, np.where(e_ok, _clip(f / np.where(e_ok, e, 1.0), 0.0, 1.0), 0.0))
    diff = r + s[..., None] * d1 - t[..., None] * d2
    return np.sqrt((diff * diff).sum(axis=-1))


def min_separation(truth: GroundTruth) -> float:
    """Smallest true surface distance between any person and any arm link (m);
    inf without people in the room."""
    best = np.inf
    for person in truth.people:
        if not person.in_room:
            continue
        for l in truth.links:
            d = segment_distance(l.a, l.b, person.a, person.b) - l.radius - person.radius_m
            best = min(best, max(d, 0.0))
    return float(best)
