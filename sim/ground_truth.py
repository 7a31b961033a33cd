"""Ground truth of the simulated world at one instant.

People are upright capsules (segment a-b, radius) from the floor to the
head top; arm links are the URDF's capsules at the *true* joint positions
and velocities (``ArmModel.link_states``).

A link's speed has two figures here.  ``GroundTruth.link_speeds`` (what
``sim.world`` fills in) is the largest end-point speed of the capsule's
*segment*.  The scoring's speed, ``surface_speeds`` / ``arm_speed``, adds
``|omega_link| * radius``: the segment's end points miss the surface's speed
of rotation, all of it for a link turning about its own axis (a wrist roll
moves the wrist's surface at 0.28 m/s with end points at rest; a review found
it scored "not moving").  For a rigid body the velocity of a surface point
p = c + d (c on the segment, |d| <= radius) is v(c) + omega x d, so
|v(p)| <= max end-point speed + |omega| radius (v is affine along the
segment): a sound upper bound on every surface point's speed.

Non-finite values propagate (NaN speed, NaN link positions): nothing here
turns a NaN into "at rest" or "far"; ``safetyd.scoring`` counts them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

try:                         # the ufunc behind np.clip, without its per-call wrapper
    from numpy._core.umath import clip as _clip
except ImportError:          # numpy < 2
    from numpy.core.umath import clip as _clip

from safetyd.arm_model import capsule_angular_speeds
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
    links: true capsules with true end-point velocities; link_speeds: m/s per link, the
    largest *end-point* speed (no rotation about the link's axis: the scoring uses
    ``arm_speed``, which adds it)."""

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
        return _nanmax(self.link_speeds.values())


def person_truth(pid: str, xy, v, height: float, radius: float, in_room: bool) -> PersonTruth:
    x, y = float(xy[0]), float(xy[1])
    return PersonTruth(pid, np.array([x, y]), np.asarray(v, dtype=float).copy(), float(height), float(radius),
                       np.array([x, y, radius]), np.array([x, y, height - radius]),
                       np.array([x, y, 0.0]), np.array([x, y, height]), bool(in_room))


def _nanmax(values) -> float:
    """max of the values (0.0 when none); NaN when any is NaN, wherever it sits."""
    best = 0.0
    for v in values:
        if v != v:
            return math.nan
        best = v if v > best else best
    return best


def link_speeds(links, angular_speeds=None) -> dict:
    """{link name: m/s}: the largest end-point speed of the link's capsules, plus
    ``angular_speeds[k] * radius`` for capsule k when given (``surface_speeds``).  NaN propagates."""
    out: dict[str, float] = {}
    for k, l in enumerate(links):
        # |v| as np.linalg.norm computes it for a vector (sqrt of v . v), without its overhead
        s = _nanmax((math.sqrt(float(l.va.dot(l.va))), math.sqrt(float(l.vb.dot(l.vb)))))
        if angular_speeds is not None:
            s = s + float(angular_speeds[k]) * l.radius
        out[l.name] = _nanmax((out.get(l.name, 0.0), s))
    return out


def surface_speeds(model, truth: "GroundTruth") -> dict:
    """{link name: m/s}: an upper bound on the speed of every point of the link's capsule surfaces,
    max end-point speed + |omega_link| radius (module docstring)."""
    return link_speeds(truth.links, capsule_angular_speeds(model, truth.q, truth.qdot))


def arm_speed(model, truth: "GroundTruth") -> float:
    """The scoring's true arm speed (m/s): the fastest surface point of any link, bounded as in
    ``surface_speeds``; NaN when any link's is."""
    return _nanmax(surface_speeds(model, truth).values())


def segment_distances(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """(N, M) minimum distances between segments p0[i]-p1[i] (N, 3) and
    q0[j]-q1[j] (M, 3): the clamped closest-point solution, vectorised.

    The masks that select the degenerate branches (a point instead of a
    segment, parallel segments, t clamped) are applied only where some
    element needs them: np.where with an all-true mask returns the same
    values, so the result is the same as applying them all, at half the cost.

    The vectors are held as their three coordinates ((N, 1), (1, M) and
    (N, M) arrays) and every dot product is ``_dot3``: numpy's sum over a
    length-3 last axis, term by term, without the (N, M, 3) arrays.
    """
    d1 = tuple((p1 - p0).T[:, :, None])                 # x, y, z: (N, 1) each
    d2 = tuple((q1 - q0).T[:, None, :])                 # (1, M) each
    r = tuple(p0.T[:, :, None] - q0.T[:, None, :])      # (N, M) each
    a = _dot3(d1, d1)                                   # (N, 1)
    e = _dot3(d2, d2)                                   # (1, M)
    b = _dot3(d1, d2)
    c = _dot3(d1, r)
    f = _dot3(d2, r)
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
    diff = tuple(rk + s * d1k - t * d2k for rk, d1k, d2k in zip(r, d1, d2))
    return np.sqrt(_dot3(diff, diff))


def _dot3(u, v):
    """u . v of vectors given as their coordinates (three arrays each, broadcast):
    ``(u * v).sum(axis=-1)`` of the stacked (..., 3) arrays, value for value (a NaN's
    sign bit aside).  numpy sums a short contiguous axis from its identity 0.0 in order,
    ((0 + x) + y) + z, which also fixes the sign of a zero (tests/test_sim_ground_truth_dot3.py)."""
    return ((0.0 + u[0] * v[0]) + u[1] * v[1]) + u[2] * v[2]


def min_separation(truth: GroundTruth) -> float:
    """Smallest true surface distance between any person and any arm link (m);
    inf without people in the room; NaN when any distance is NaN."""
    best = np.inf
    for person in truth.people:
        if not person.in_room:
            continue
        for l in truth.links:
            d = segment_distance(l.a, l.b, person.a, person.b) - l.radius - person.radius_m
            if d != d:
                return math.nan           # not "far": safetyd.scoring counts a NaN separation
            best = min(best, max(d, 0.0))
    return float(best)
