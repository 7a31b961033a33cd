"""Which floor places the cameras see past the arm and the people, this cycle.

This is the negative evidence that lets the tracker drop a coasting track
last seen near the arm (safetyd.tracking): when, from the moment a person was
last detected, every place they could have walked to since (a disc around
where they were last seen, growing at ``tracking.coast_reach_speed_mps``) has
been in a ready camera's clear view and nobody was detected there, the person
is not there.  As soon as the disc holds one place no ready camera sees (the
arm's shadow, another person's shadow, no ready camera at all), the argument
is lost and the track is kept until seen again, as before.  Without this
rule a person who turned while walking past the arm (a new track takes them
over) left an orphan whose growing Z_d held the arm in STOP indefinitely
(campaign F4).

A person standing at floor point (x, y) counts as seen by a camera when the
sight lines from the camera's centre to two points of the prior person's
axis, at 0.6 and 0.9 of the prior height, both pass at least ``margin_m``
outside every arm link capsule and every other person's capsule (exact
segment distances), and both points are inside the camera's field of view.
The test is geometric only; whether perception detects a visible person is
perception's job (its miss rate is what ``tracking.coast_visible_s``
allows for).  Non-finite link or camera data gives no evidence at all.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

from safetyd.geometry import segment_distances
from safetyd.types import FloatArray, LinkState

# a ball this small (a zero-length capsule: the end-effector mark's 3 cm spheres) hides no person: it is
# part of the arm for the distances, not an occluder of sight lines (with the 5 cm margin it would block
# like an 8 cm ball, and the arm, stopped, kept a cell it shaded "possibly occupied" for good)
MIN_OCCLUDING_BALL_RADIUS_M = 0.04


def occluding_links(links: Iterable[LinkState]) -> list[LinkState]:
    """The links that can hide a person: all but balls under MIN_OCCLUDING_BALL_RADIUS_M."""
    return [l for l in links if not (l.radius < MIN_OCCLUDING_BALL_RADIUS_M
                                      and np.array_equal(np.asarray(l.a), np.asarray(l.b)))]


_RINGS = ((0.0, 1), (1 / 3, 6), (2 / 3, 12), (1.0, 18))     # (fraction of the radius, points)


class LineOfSight:
    """cameras: [safetyd.camera.FisheyeCamera] (position_B, optical axis,
    max_incidence).  ``update`` once a cycle; ``sees`` and ``sees_disc``
    then answer for that cycle."""

    def __init__(self, cameras, body_heights_m: Sequence[float], person_radius_m: float = 0.25,
                 margin_m: float = 0.05):
        self._cams = {c.name: (np.asarray(c.position_B, float).reshape(3),
                               np.asarray(c.X_BC[:3, 2], float), float(c.max_incidence)) for c in cameras}
        self.heights = tuple(float(h) for h in body_heights_m)
        self.person_radius = float(person_radius_m)
        self.margin = float(margin_m)
        self._ready: list[tuple[FloatArray, FloatArray, float]] = []
        self._a = self._b = np.zeros((0, 3))
        self._r = np.zeros(0)
        self._n_links = 0

    def update(self, links: Iterable[LinkState], ready_cameras: Iterable[str],
               people: Iterable[tuple[Sequence[float], float, float]] = ()) -> None:
        """people: (xy, radius, height) of the confirmed tracks (they hide
        what stands behind them)."""
        links = occluding_links(links)
        a = [l.a for l in links] + [(p[0][0], p[0][1], 0.0) for p in people]
        b = [l.b for l in links] + [(p[0][0], p[0][1], p[2]) for p in people]
        r = [l.radius for l in links] + [p[1] for p in people]
        self._a = np.array(a, float).reshape(-1, 3)
        self._b = np.array(b, float).reshape(-1, 3)
        self._r = np.array(r, float) + self.margin
        self._n_links = len(links)
        cams = [self._cams[n] for n in ready_cameras if n in self._cams]
        finite = all(np.isfinite(c[0]).all() for c in cams) and np.isfinite(self._a).all() \
            and np.isfinite(self._b).all() and np.isfinite(self._r).all()
        self._ready = cams if finite else []

    def sees(self, xy: Sequence[float]) -> bool:
        """Does at least one ready camera see a person at floor point xy past
        the arm and the other people (a person's own capsule, within its
        radius of xy, is not an occluder)?"""
        if not self._ready or not all(math.isfinite(float(v)) for v in xy[:2]):
            return False
        x, y = float(xy[0]), float(xy[1])
        targets = np.array([[x, y, h] for h in self.heights])                      # (H, 3)
        own = np.zeros(len(self._r), bool)
        own[self._n_links:] = np.hypot(self._a[self._n_links:, 0] - x, self._a[self._n_links:, 1] - y) \
            < self.person_radius
        a, b, r = self._a[~own], self._b[~own], self._r[~own]
        for c, axis, max_inc in self._ready:
            d = targets - c
            inc = np.arccos(np.clip(d @ axis / np.maximum(np.linalg.norm(d, axis=1), 1e-12), -1.0, 1.0))
            if np.any(inc > max_inc):
                continue
            if len(r) == 0 or not np.any(segment_distances(np.broadcast_to(c, targets.shape), targets, a, b) < r):
                return True
        return False

    def inside_arm(self, xy: Sequence[float]) -> bool:
        """Is a person's axis at xy closer to some link than the two radii
        (a place no person can stand in)?"""
        if self._n_links == 0:
            return False
        pts = np.array([[float(xy[0]), float(xy[1]), h] for h in self.heights])
        d = segment_distances(pts, pts, self._a[:self._n_links], self._b[:self._n_links])
        return bool(np.any(d < self._r[:self._n_links] - self.margin + self.person_radius))

    def sees_disc(self, center: Sequence[float], radius: float) -> bool:
        """Is every place a person could stand within ``radius`` of
        ``center`` (rings of samples; places inside the arm skipped) seen?
        The same answer as ``sees`` and ``inside_arm`` asked of each sample,
        for all samples at once."""
        if not self._ready or not math.isfinite(radius):
            return False
        cx, cy = float(center[0]), float(center[1])
        pts = [(cx + frac * radius * math.cos(2 * math.pi * k / n), cy + frac * radius * math.sin(2 * math.pi * k / n))
               for frac, n in _RINGS for k in range(n)]
        if not all(math.isfinite(v) for p in pts for v in p):
            return False
        P = np.array(pts, float)                                                     # (M, 2)
        H = len(self.heights)
        T = np.empty((len(P), H, 3))                                                 # (M, H, 3) body points
        T[:, :, :2] = P[:, None, :]
        T[:, :, 2] = self.heights
        T = T.reshape(-1, 3)
        nl = self._n_links
        if nl:
            d = segment_distances(T, T, self._a[:nl], self._b[:nl]).reshape(len(P), H, nl)
            inside = np.any(d < self._r[:nl] - self.margin + self.person_radius, axis=(1, 2))
        else:
            inside = np.zeros(len(P), bool)
        todo = ~inside
        if not todo.any():
            return True
        P, T = P[todo], T.reshape(len(todo), H, 3)[todo].reshape(-1, 3)
        M = len(P)
        # a person's own capsule (within its radius of the sample) is not an occluder of it
        blocker = np.ones((M, len(self._r)), bool)
        blocker[:, nl:] = np.hypot(self._a[None, nl:, 0] - P[:, None, 0], self._a[None, nl:, 1] - P[:, None, 1]) \
            >= self.person_radius
        seen = np.zeros(M, bool)
        for c, axis, max_inc in self._ready:
            d = T - c
            inc = np.arccos(np.clip(d @ axis / np.maximum(np.linalg.norm(d, axis=1), 1e-12), -1.0, 1.0))
            in_view = ~np.any(inc.reshape(M, H) > max_inc, axis=1)
            if len(self._r):
                dist = segment_distances(np.broadcast_to(c, T.shape), T, self._a, self._b).reshape(M, H, -1)
                clear = ~np.any((dist < self._r) & blocker[:, None, :], axis=(1, 2))
            else:
                clear = np.ones(M, bool)
            seen |= in_view & clear
        return bool(seen.all())
