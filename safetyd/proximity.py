"""Proximity: minimum distance between every arm link and every person (FCL).

Each arm link is an FCL capsule built from the arm model's capsules (the same
URDF collision elements the simulator loads, in the base frame via
``ArmModel.link_states``); each tracked person is an upright FCL capsule from
the floor to ``height_m`` with radius ``radius_m``, inflated by the track's
position uncertainty ``z_d`` (SPEC section 1).  For every link-person pair we
return the minimum distance d, the nearest points, and the link's speed
toward the person at the nominal (scale 1) task speed.

Known FCL traps, each covered by a test in tests/test_proximity.py:

- A ``DistanceResult`` keeps its minimum across calls: ``fcl.distance`` writes
  ``min(old, new)`` into it, so a reused result reports a stale, too-small (or,
  after the objects come closer, simply wrong nearest points) answer.  We make
  a fresh result for every pair.
- A broad-phase collision manager caches AABBs: after objects move it must be
  ``update()``d or it misses contacts.  ``broadphase_min_distance`` rebuilds
  its manager every call; the per-pair path uses no manager at all.
- FCL quaternions are (w, x, y, z); pybullet and scipy use (x, y, z, w).  The
  link orientation is built directly in FCL order (``quat_wxyz_z_to``, named
  for its order), and ``transform_from_xyzw`` converts through
  ``safetyd.geometry`` for callers that hold pybullet poses.
- Overlapping shapes return a negative distance (-1 in some FCL builds, the
  negated penetration depth in others); NaN has been seen for degenerate
  shapes.  Both count as distance 0 (contact).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from collections.abc import Sequence

import fcl
import numpy as np

from safetyd import geometry
from safetyd.types import FloatArray, LinkState, PairDistance, Track

_REQUEST = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=False)
_EPS = 1e-9
NDArrayInt = np.ndarray
_IDENTITY_WXYZ = np.array([1.0, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class ProximityResult:
    """All link-person pairs of one cycle, as arrays (pair k = person k // n_links,
    link k % n_links).

    distance: (P,) m, >= 0, distance between the link capsule and the person's
        capsule inflated by z_d (0 on contact).
    point_on_link, point_on_person: (P, 3) m, base frame.
    speed_toward: (P,) m/s at the nominal task speed, positive when closing:
        the largest component along the link-to-person direction n of any point
        of the link's axis (the maximum of a linear function on a segment is at
        an end, so max(va . n, vb . n)).
    track_index, link_index: (P,) int indices into the inputs.
    """

    distance: FloatArray
    point_on_link: FloatArray
    point_on_person: FloatArray
    speed_toward: FloatArray
    track_index: NDArrayInt
    link_index: NDArrayInt
    track_ids: tuple[int, ...]
    link_names: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.distance)

    def pair(self, k: int) -> PairDistance:
        """Pair k as a plain ``PairDistance`` record."""
        return PairDistance(self.track_ids[self.track_index[k]], self.link_names[self.link_index[k]],
                            float(self.distance[k]), self.point_on_link[k].copy(), self.point_on_person[k].copy(),
                            float(self.speed_toward[k]))

    def pairs(self) -> "PairSequence":
        """All pairs as a read-only sequence of ``PairDistance`` (built on first access)."""
        return PairSequence(self)


class PairSequence(Sequence):
    """A tuple-like, lazily built view of a ProximityResult's pairs.

    Building 80 frozen records costs about as much as the 80 FCL queries, and
    most cycles never look at them; indexing, iterating and ``len`` behave like
    the tuple of ``PairDistance`` it stands for.
    """

    __slots__ = ("_result", "_items")

    def __init__(self, result: ProximityResult):
        self._result = result
        self._items: tuple[PairDistance, ...] | None = None

    def _all(self) -> tuple[PairDistance, ...]:
        if self._items is None:
            self._items = tuple(self._result.pair(k) for k in range(len(self._result)))
        return self._items

    def __len__(self) -> int:
        return len(self._result)

    def __getitem__(self, i):
        return self._all()[i]

    def __iter__(self):
        return iter(self._all())

    def __repr__(self) -> str:
        return f"PairSequence({len(self)} pairs)"



def clean_distance(d: float) -> float:
    """FCL's answer as a separation: negative (overlap, -1) or NaN -> 0."""
    if not (d > 0.0):           # also catches NaN
        return 0.0
    return float(d)


def rotation_z_to(u: Sequence[float]) -> FloatArray:
    """(3, 3) rotation taking +z onto the unit vector u (shortest arc).

    FCL capsules lie along their local z axis.
    """
    ux, uy, uz = float(u[0]), float(u[1]), float(u[2])
    if uz < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    # Rodrigues for the rotation z -> u:  R = I + [k]x + [k]x^2 / (1 + c),  k = z x u = (-uy, ux, 0), c = uz
    f = 1.0 / (1.0 + uz)
    return np.array([[1.0 - ux * ux * f, -ux * uy * f, ux],
                     [-ux * uy * f, 1.0 - uy * uy * f, uy],
                     [-ux, -uy, uz]])


def quat_wxyz_z_to(ux: float, uy: float, uz: float) -> FloatArray:
    """(4,) FCL-order quaternion (w, x, y, z) of the shortest rotation taking +z onto unit u.

    Half-angle form: q = normalize(1 + z.u, z x u) with z x u = (-uy, ux, 0);
    the antiparallel case (u = -z) is a half turn about x.
    """
    w = 1.0 + uz
    if w < 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])
    n = math.sqrt(w * w + ux * ux + uy * uy)
    return np.array([w / n, -uy / n, ux / n, 0.0])


def link_object(a: FloatArray, b: FloatArray, radius: float) -> fcl.CollisionObject:
    """FCL capsule with segment a-b (base frame) and the given radius.

    FCL capsules lie along their local z axis, centred on the origin.
    """
    ax, ay, az = np.asarray(a, dtype=float).tolist()
    bx, by, bz = np.asarray(b, dtype=float).tolist()
    dx, dy, dz = bx - ax, by - ay, bz - az
    L = math.sqrt(dx * dx + dy * dy + dz * dz)
    q = _IDENTITY_WXYZ if L < _EPS else quat_wxyz_z_to(dx / L, dy / L, dz / L)
    c = np.array([ax + 0.5 * dx, ay + 0.5 * dy, az + 0.5 * dz])
    return fcl.CollisionObject(fcl.Capsule(float(radius), L), fcl.Transform(q, c))


def person_segment(track: Track) -> tuple[FloatArray, FloatArray]:
    """End points (3,) of the person's capsule axis: the body capsule of radius
    r spans the floor to ``height_m``, so its axis runs z in [r, h - r]
    (a sphere at h/2 when h < 2r)."""
    r, h = track.radius_m, track.height_m
    z0, z1 = (r, h - r) if h > 2.0 * r else (0.5 * h, 0.5 * h)
    x, y = float(track.xy[0]), float(track.xy[1])
    return np.array([x, y, z0]), np.array([x, y, z1])


def person_object(track: Track) -> fcl.CollisionObject:
    """Upright FCL capsule of the person, inflated by the track's z_d."""
    r, h = track.radius_m, track.height_m
    lz = max(h - 2.0 * r, 0.0)
    x, y = np.asarray(track.xy, dtype=float).tolist()
    c = np.array([x, y, 0.5 * h])
    return fcl.CollisionObject(fcl.Capsule(float(r + track.z_d), lz), fcl.Transform(c))


def transform_from_xyzw(q_xyzw: Sequence[float], p: Sequence[float]) -> fcl.Transform:
    """FCL transform from a pybullet/scipy pose (quaternion x, y, z, w).

    ``fcl.Transform(q, p)`` reads q as (w, x, y, z); passing a pybullet
    quaternion straight in silently rotates the shape wrongly.
    """
    return fcl.Transform(geometry.quat_xyzw_to_wxyz(q_xyzw), np.asarray(p, dtype=float))


def compute(links: Sequence[LinkState], tracks: Sequence[Track]) -> ProximityResult:
    """Distances, nearest points and closing speeds for every link-person pair.

    links: L capsules in the base frame; tracks: N people.  Returns P = N * L pairs.
    Pure: FCL objects are built fresh from the inputs on every call.
    """
    nL, nT = len(links), len(tracks)
    link_objs = [link_object(l.a, l.b, l.radius) for l in links]
    dist: list[float] = []
    near: list = []
    for t in tracks:
        po = person_object(t)
        for lo in link_objs:
            res = fcl.DistanceResult()          # fresh: a reused result keeps its old minimum
            dist.append(fcl.distance(lo, po, _REQUEST, res))
            near.extend(res.nearest_points)
    d = np.array(dist, dtype=float)
    pts = np.array(near, dtype=float).reshape(-1, 2, 3) if near else np.zeros((0, 2, 3))
    # FCL: -1 / negative on overlap, NaN on degenerate input -> contact
    d = np.where(d > 0.0, d, 0.0)
    ti = np.repeat(np.arange(nT), nL)
    li = np.tile(np.arange(nL), nT)
    p_link, p_person = pts[:, 0], pts[:, 1]
    speed = _speed_toward(links, tracks, ti, li, p_link, p_person, d)
    return ProximityResult(d, p_link, p_person, speed, ti, li,
                           tuple(t.id for t in tracks), tuple(l.name for l in links))


def _speed_toward(links, tracks, ti, li, p_link, p_person, dist) -> FloatArray:
    """(P,) closing speed of each link toward its person at nominal speed.

    n = (p_person - p_link) / |...| is the unit direction from the link to the
    person.  On contact (d = 0) the nearest points coincide; n is then the
    horizontal direction from the link's nearest axis point to the person's
    axis, and where even that is degenerate the link's full speed counts.
    """
    if len(ti) == 0:
        return np.zeros(0)
    E = np.array([(l.a, l.b, l.va, l.vb) for l in links], dtype=float)[li]     # (P, 4, 3)
    A, B, VA, VB = E[:, 0], E[:, 1], E[:, 2], E[:, 3]
    n = p_person - p_link
    norm = np.sqrt(np.einsum("ij,ij->i", n, n))
    contact = (dist <= 0.0) | (norm < _EPS)
    if contact.any():
        # nearest axis point of the link to the person's axis (xy of the track)
        xy = np.array([t.xy for t in tracks])[ti]
        AB = B - A
        L2 = np.einsum("ij,ij->i", AB, AB)
        target = np.column_stack([xy, p_link[:, 2]])
        u = np.clip(np.einsum("ij,ij->i", target - A, AB) / np.maximum(L2, _EPS), 0.0, 1.0)
        axis_pt = A + u[:, None] * AB
        h = np.column_stack([xy - axis_pt[:, :2], np.zeros(len(xy))])
        hn = np.sqrt(np.einsum("ij,ij->i", h, h))
        n = np.where(contact[:, None], h, n)
        norm = np.where(contact, hn, norm)
    ok = norm >= _EPS
    n = n / np.where(ok, norm, 1.0)[:, None]
    # v(p) is affine along the rigid link, so max over the axis of v . n is at an end point
    toward = np.maximum(np.einsum("ij,ij->i", VA, n), np.einsum("ij,ij->i", VB, n))
    worst = np.sqrt(np.maximum(np.einsum("ij,ij->i", VA, VA), np.einsum("ij,ij->i", VB, VB)))
    return np.where(ok, toward, worst)


def broadphase_min_distance(links: Sequence[LinkState], tracks: Sequence[Track]) -> float:
    """Smallest link-person distance through an FCL broad-phase manager.

    A cross-check for ``compute`` (and the place the manager trap lives): the
    managers are built, ``setup()`` and ``update()``d on every call, so no AABB
    is ever stale.  Returns inf when either side is empty; contact -> 0.
    """
    if not links or not tracks:
        return math.inf
    arm = fcl.DynamicAABBTreeCollisionManager()
    arm.registerObjects([link_object(l.a, l.b, l.radius) for l in links])
    arm.setup()
    people = fcl.DynamicAABBTreeCollisionManager()
    people.registerObjects([person_object(t) for t in tracks])
    people.setup()
    arm.update()
    people.update()
    cdata = fcl.CollisionData()
    arm.collide(people, cdata, fcl.defaultCollisionCallback)
    if cdata.result.is_collision:
        return 0.0
    ddata = fcl.DistanceData(request=fcl.DistanceRequest())
    arm.distance(people, ddata, fcl.defaultDistanceCallback)
    return clean_distance(ddata.result.min_distance)
