"""Where an undetected person could be: the floor no ready camera has kept in view.

The tracker answers for the people the cameras have detected.  This module
answers for the ones they could not: a person standing where no ready camera
sees them (the arm's shadow, another person's shadow, the shadow of a camera
that is down) is not detected, and "no track" is then not "nobody there"
(campaign finding F11: with one camera under a fault, a person walked up to
the arm behind its column, unseen).

A floor grid of ``coverage.cell_m`` squares covers the disc of
``coverage.watch_radius_m`` around the base axis.  Each cell is *possibly
occupied* or not:

- Beyond the watched disc, every cell is possibly occupied: anyone may come
  from there.
- Every update the possibly occupied set grows by the distance a person can
  walk since the last update (``tracking.coast_reach_speed_mps`` x dt, in
  whole cells, the remainder carried), alternating 4- and 8-neighbour
  dilations (an octagon, within 8 % of a disc, on the outside); after a gap
  longer than MAX_GROW_CELLS cells of walk, to every cell.
- Then every cell a ready camera sees clear is emptied, and so is every cell
  within two person radii of a track (that person is tracked; the SSM answers
  for them), and every cell the arm itself fills (a person's axis closer to a
  link than the two radii).

A cell is *seen* by a camera when, of three points on the axis of a person
standing there (at 0.3, 0.6 and 0.9 of ``tracking.person_height_m``), at
least ``coverage.min_clear_points`` are inside the camera's field of view and
their sight lines pass at least ``margin_m`` outside every link capsule (exact
segment distances, after a sector and height prefilter) and every detected
person's upright capsule (exact on the floor, with the line's height there):
enough of the body in the open for perception to report a blob.  Only cells
the grown set reaches are tested: no other cell can become occupied.

At the first update the possibly occupied set is every unseen cell connected
to the outside through unseen cells (a flood fill), so that a person already
in a shadow that opens to the outside is assumed to be there.  A shadow closed
on every side by seen floor (next to the arm's column, say) is assumed empty
at start-up: nobody can walk into it unseen afterwards, but the daemon cannot
tell whether someone was hiding there before it started.  That is the
integrator's start-up check (docs/supervisor.md).

``virtual_people`` turns the possibly occupied cells into stand-in people for
the SSM: for every link, the cell nearest to it (floor distance to the link's
axis), as a tentative, still track with negative id, Z_d one cell plus half a
diagonal (the grid's rounding, on the safe side).  The supervisor stops or
slows for them like for anyone else, with reason ``unseen_space``, and
releases by itself once the place is seen again.  Non-finite link or camera
data make every watched cell possibly occupied.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import cv2
import numpy as np

from safetyd.geometry import paired_segment_distances, segment_distances
from safetyd.types import FloatArray, LinkState, Track, TrackStatus

AXIS_FRACTIONS = (0.3, 0.6, 0.9)        # sample points on a standing person's axis (fraction of the height)
MAX_GROW_CELLS = 64                     # a gap of more than this many cells' walk: anywhere unseen
_KERNELS = (cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3)), np.ones((3, 3), np.uint8))
_ZERO2 = np.zeros(2)


class UnseenSpace:
    """cameras: [safetyd.camera.FisheyeCamera].  Call ``update`` once a cycle,
    then ``virtual_people`` and ``occupied_xy`` answer for that cycle."""

    def __init__(self, cameras, person_height_m: float, person_radius_m: float, speed_mps: float,
                 watch_radius_m: float = 3.5, cell_m: float = 0.15, min_clear_points: int = 2,
                 margin_m: float = 0.05):
        self.cell = float(cell_m)
        self.radius = float(watch_radius_m)
        self.person_radius = float(person_radius_m)
        self.person_height = float(person_height_m)
        self.speed = float(speed_mps)
        self.need = int(min_clear_points)
        self.margin = float(margin_m)
        n = int(math.ceil(self.radius / self.cell)) + 1          # cells from the centre to the edge, + 1 outside
        self.n = 2 * n + 1
        c = (np.arange(self.n) - n) * self.cell
        X, Y = np.meshgrid(c, c)                                  # row = y index, column = x index
        self._xy = np.stack([X.ravel(), Y.ravel()], axis=1)       # (n*n, 2) cell centres
        self.watched = (np.hypot(X, Y) <= self.radius)            # (n, n)
        self._w = np.flatnonzero(self.watched.ravel())            # flat indices of the watched cells
        wxy = self._xy[self._w]
        heights = np.array([f * self.person_height for f in AXIS_FRACTIONS])
        self._cams = {}
        for cam in cameras:
            pos = np.asarray(cam.position_B, float).reshape(3)
            axis = np.asarray(cam.X_BC[:3, 2], float)
            tgt = np.empty((len(wxy), len(heights), 3))
            tgt[:, :, :2] = wxy[:, None, :]
            tgt[:, :, 2] = heights[None, :]
            d = tgt - pos
            inc = np.arccos(np.clip(d @ axis / np.maximum(np.linalg.norm(d, axis=2), 1e-12), -1.0, 1.0))
            az = np.arctan2(wxy[:, 1] - pos[1], wxy[:, 0] - pos[0])
            order = np.argsort(az, kind="stable")
            rho = np.hypot(wxy[:, 0] - pos[0], wxy[:, 1] - pos[1])
            self._cams[cam.name] = (pos, tgt, (inc <= float(cam.max_incidence)), (order, az[order], az), rho)
        self.occupied = np.ones((self.n, self.n), bool)           # before the first update: unknown
        self._t: float | None = None
        self._carry = 0.0
        self._links: tuple[LinkState, ...] = ()

    # ------------------------------------------------------------------
    def update(self, now: float, links: Iterable[LinkState], ready_cameras: Iterable[str],
               occluding_people: Iterable[tuple[Sequence[float], float, float]] = (),
               tracks: Iterable[Track] = ()) -> None:
        """occluding_people: (xy, radius, height) of the people detected this
        cycle (they hide what stands behind them); tracks: every track (the
        floor they stand on is theirs)."""
        links = tuple(links)
        self._links = links
        people = list(occluding_people)
        occ = self._occluders(links, people)
        cams = [self._cams[n] for n in ready_cameras if n in self._cams]
        track_xy = np.array([np.asarray(t.xy, float)[:2] for t in tracks], float).reshape(-1, 2)
        finite = occ is not None and np.isfinite(track_xy).all() and all(np.isfinite(c[0]).all() for c in cams)
        if not finite:
            self.occupied = np.ones((self.n, self.n), bool)
            self._t, self._carry = float(now), 0.0
            return
        a, b, r = occ
        outside = ~self.watched
        grown = None if self._t is None else self._grown(now)
        if grown is None:                       # first look: all cells
            sel = np.ones(len(self._w), bool)
        else:                                   # only cells someone could have reached can become occupied
            sel = grown.ravel()[self._w]
        W = np.zeros(self.n * self.n, bool)
        seen = W.copy()
        seen[self._w] = self._seen(cams, a, b, r, len(links), sel)
        free = seen
        if len(track_xy):
            near = np.zeros(len(self._w), bool)
            wxy = self._xy[self._w]
            for t in track_xy:
                near |= np.hypot(wxy[:, 0] - t[0], wxy[:, 1] - t[1]) <= 2.0 * self.person_radius
            free[self._w[near]] = True
        arm = W.copy()
        n_links = len(links)
        if n_links:
            arm[self._w] = self._inside_arm(a[:n_links], b[:n_links], r[:n_links] - self.margin, sel)
        keep_out = (free | arm).reshape(self.n, self.n)
        if grown is None:
            # every unseen cell connected to the outside through unseen cells
            grown = self._flood(outside, ~keep_out)
        self.occupied = (grown & ~keep_out) | outside
        self._t = float(now)

    def seed(self, xy: Sequence[float], radius: float) -> None:
        """A person could be anywhere within ``radius`` of ``xy`` (a coasting
        track handed over by the tracker, safetyd.tracking): those watched
        cells (every cell whose square meets the disc) become possibly
        occupied.  The next ``update`` grows them and empties the ones a
        ready camera sees clear, the arm fills or a track stands on, so only
        the unseen places the person could have walked to stay.  Non-finite
        input: every watched cell."""
        if self._t is None:
            return                                  # before the first update every cell is possibly occupied
        x, y, r = float(xy[0]), float(xy[1]), float(radius)
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(r)):
            self.occupied[...] = True
            return
        d = np.hypot(self._xy[:, 0] - x, self._xy[:, 1] - y).reshape(self.n, self.n)
        self.occupied |= d <= r + self.cell * (0.5 * math.sqrt(2.0))

    def _grown(self, now: float) -> np.ndarray:
        """The possibly occupied set grown by the walk since the last update
        (every cell when that walk is longer than MAX_GROW_CELLS)."""
        dt = max(0.0, float(now) - self._t)
        self._carry += self.speed * dt
        steps = int(self._carry // self.cell)
        self._carry -= steps * self.cell
        if steps > MAX_GROW_CELLS:
            return np.ones((self.n, self.n), bool)
        grown = self.occupied.astype(np.uint8)
        for k in range(steps):
            grown = cv2.dilate(grown, _KERNELS[k % 2])
        return grown.astype(bool)

    def occupied_xy(self) -> FloatArray:
        """(K, 2) centres of the watched cells possibly occupied now."""
        idx = self._w[self.occupied.ravel()[self._w]]
        return self._xy[idx]

    def virtual_people(self, links: Iterable[LinkState] | None = None) -> tuple[Track, ...]:
        """Stand-in people for the SSM: per link (``links``, default those of
        the last update), the possibly occupied watched cell nearest to the
        link's axis on the floor (duplicates merged)."""
        if links is not None:
            self._links = tuple(links)
        pts = self.occupied_xy()
        if len(pts) == 0 or not self._links:
            return ()
        chosen: list[int] = []
        for l in self._links:
            a, b = np.asarray(l.a, float)[:2], np.asarray(l.b, float)[:2]
            d = _point_segment_2d(pts, a, b)
            k = int(np.argmin(d))
            if k not in chosen:
                chosen.append(k)
        z_d = self.cell * (1.0 + 0.5 * math.sqrt(2.0))
        cov = np.diag([z_d**2 / 4.0, z_d**2 / 4.0, 0.0, 0.0])
        return tuple(Track(-(i + 1), TrackStatus.TENTATIVE, self._t if self._t is not None else 0.0,
                           pts[k].copy(), _ZERO2.copy(), cov, 0.0, z_d, self.person_radius, self.person_height)
                     for i, k in enumerate(sorted(chosen)))

    # ------------------------------------------------------------------
    def _occluders(self, links, people):
        a = [l.a for l in links] + [(p[0][0], p[0][1], 0.0) for p in people]
        b = [l.b for l in links] + [(p[0][0], p[0][1], p[2]) for p in people]
        r = [l.radius for l in links] + [p[1] for p in people]
        a = np.array(a, float).reshape(-1, 3)
        b = np.array(b, float).reshape(-1, 3)
        r = np.array(r, float) + self.margin
        if not (np.isfinite(a).all() and np.isfinite(b).all() and np.isfinite(r).all()):
            return None
        return a, b, r

    def _seen(self, cams, a, b, r, n_links: int, sel: np.ndarray) -> np.ndarray:
        """(W,) watched cells seen by some ready camera, among the cells
        ``sel`` (W,) (False elsewhere); occluders 0..n_links-1 are the arm's
        links (exact 3-D test), the rest upright people."""
        out = np.zeros(len(self._w), bool)
        la, lb, lr = a[:n_links], b[:n_links], r[:n_links]
        people = [(a[j, :2], r[j], b[j, 2]) for j in range(n_links, len(r))]
        for pos, tgt, in_fov, az, rho in cams:
            clear = in_fov & sel[:, None]                                 # (W, H)
            if len(lr):
                j, ci, hi = self._near_lines(pos, az, rho, tgt, la, lb, lr, sel)
                keep = clear[ci, hi]
                j, ci, hi = j[keep], ci[keep], hi[keep]
                if len(j):
                    t = tgt[ci, hi]
                    d = paired_segment_distances(np.broadcast_to(pos, t.shape), t, la[j], lb[j])
                    hit = d < lr[j]
                    clear[ci[hit], hi[hit]] = False
            for xy, rp, height in people:
                self._behind_person(clear, pos, az, rho, tgt, xy, rp, height, sel)
            out |= clear.sum(axis=1) >= self.need
        return out

    @staticmethod
    def _behind_person(clear, pos, az, rho, tgt, xy, rp, height, sel) -> None:
        """Clear sight lines that pass within rp of an upright person at xy
        (from the floor to ``height``) are no longer clear.  For an upright
        axis the distance to a sight line is the floor distance of the axis
        from the line's floor projection, wherever the line is between the
        axis's end heights (exact; above the head it is not blocked)."""
        d = np.asarray(xy, float) - pos[:2]
        dp = math.hypot(d[0], d[1])
        order, az_sorted, _ = az
        if dp <= rp:                                                      # the camera is inside the capsule
            clear[:] = False
            return
        mid, half = math.atan2(d[1], d[0]), math.asin(min(1.0, rp / dp)) + 1e-6
        lo = (mid - half + math.pi) % (2 * math.pi) - math.pi
        hi = (mid + half + math.pi) % (2 * math.pi) - math.pi
        i0, i1 = np.searchsorted(az_sorted, (lo, hi))
        idx = order[i0:i1] if lo <= hi else np.concatenate([order[i0:], order[:i1]])
        idx = idx[(rho[idx] >= dp - rp) & sel[idx]]
        if len(idx) == 0:
            return
        c = tgt[idx, 0, :2] - pos[:2]                                     # (K, 2) floor vectors to the cells
        L2 = np.einsum("ij,ij->i", c, c)
        s = np.clip(c @ d / np.maximum(L2, 1e-18), 0.0, 1.0)              # along the line, at the closest approach
        foot = c * s[:, None]
        near = np.hypot(foot[:, 0] - d[0], foot[:, 1] - d[1]) < rp
        z = pos[2] + (tgt[idx, :, 2] - pos[2]) * s[:, None]               # (K, H) the line's height there
        clear[idx] &= ~(near[:, None] & (z <= height + rp))

    @staticmethod
    def _near_lines(pos, az, rho, tgt, a, b, r, sel):
        """(occluder, cell, height) index arrays of the sight lines from
        ``pos`` to the targets that may pass within r[j] of capsule j: a
        conservative prefilter of the exact test.  A line qualifies when its
        cell is in the capsule's azimuth sector as seen from the camera
        (widened by the radius; every direction when the capsule is over the
        camera) and beyond its nearest floor distance, and the line's height,
        over the capsule's range of floor distances, meets the capsule's."""
        pa, pb = a[:, :2] - pos[:2], b[:, :2] - pos[:2]                 # (M, 2)
        ra, rb = np.hypot(pa[:, 0], pa[:, 1]), np.hypot(pb[:, 0], pb[:, 1])
        ab = pb - pa
        L2 = np.einsum("ij,ij->i", ab, ab)
        tt = np.where(L2 > 1e-18, np.clip(-np.einsum("ij,ij->i", pa, ab) / np.maximum(L2, 1e-18), 0.0, 1.0), 0.0)
        foot = pa + tt[:, None] * ab
        dmin = np.hypot(foot[:, 0], foot[:, 1])                          # nearest floor distance of the axis
        fa, fb = np.arctan2(pa[:, 1], pa[:, 0]), np.arctan2(pb[:, 1], pb[:, 0])
        span = (fb - fa + math.pi) % (2 * math.pi) - math.pi             # the shorter arc (the axis misses pos)
        mid = fa + 0.5 * span
        half = 0.5 * np.abs(span) + np.arcsin(np.minimum(1.0, r / np.maximum(np.minimum(ra, rb), 1e-9))) + 1e-6
        # a cell is in capsule m's sector when lo <= azimuth < hi (or, across +-pi, either), the rule of
        # np.searchsorted on the sorted azimuths; all capsules at once, as an (M, W) membership table (the
        # pairs come out in another order than one capsule at a time, and nothing downstream depends on it)
        lo = (mid - half + math.pi) % (2 * math.pi) - math.pi
        hi = (mid + half + math.pi) % (2 * math.pi) - math.pi
        cell_az = az[2]
        after_lo, before_hi = cell_az[None, :] >= lo[:, None], cell_az[None, :] < hi[:, None]
        member = np.where((lo <= hi)[:, None], after_lo & before_hi, after_lo | before_hi)
        member &= rho[None, :] >= (dmin - r)[:, None]
        over = (dmin <= r) | (half >= math.pi)                             # the capsule is over the camera
        member[over] = True
        member &= sel[None, :]
        j, ci = np.nonzero(member)
        if len(j) == 0:
            return np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros(0, np.intp)
        s_lo = np.maximum(dmin - r, 0.0)[j, None]
        s_hi = (np.maximum(ra, rb) + r)[j, None]
        rr = np.maximum(rho[ci], 1e-9)[:, None]
        dz = tgt[ci, :, 2] - pos[2]                                      # (P, H)
        z1 = pos[2] + dz * np.minimum(s_lo / rr, 1.0)
        z2 = pos[2] + dz * np.minimum(s_hi / rr, 1.0)
        zlo = (np.minimum(a[:, 2], b[:, 2]) - r)[j, None]
        zhi = (np.maximum(a[:, 2], b[:, 2]) + r)[j, None]
        k, hi = np.nonzero((np.maximum(z1, z2) >= zlo) & (np.minimum(z1, z2) <= zhi))
        return j[k], ci[k], hi

    def _inside_arm(self, a, b, r, sel=None) -> np.ndarray:
        """(W,) watched cells (among ``sel``, default all) where a person's
        axis would be closer to a link than the two radii (no person stands
        there)."""
        wxy = self._xy[self._w]
        out = np.zeros(len(wxy), bool)
        lo, hi = AXIS_FRACTIONS[0] * self.person_height, AXIS_FRACTIONS[-1] * self.person_height
        reach = float(np.max(np.hypot(np.r_[a[:, 0], b[:, 0]], np.r_[a[:, 1], b[:, 1]]))) + float(r.max()) \
            + self.person_radius
        inside = np.hypot(wxy[:, 0], wxy[:, 1]) <= reach
        ci = np.flatnonzero(inside if sel is None else inside & sel)
        if len(ci) == 0:
            return out
        p0 = np.c_[wxy[ci], np.full(len(ci), lo)]
        p1 = np.c_[wxy[ci], np.full(len(ci), hi)]
        d = segment_distances(p0, p1, a, b)
        out[ci] = np.any(d < r[None, :] + self.person_radius, axis=1)
        return out

    @staticmethod
    def _flood(seed: np.ndarray, passable: np.ndarray) -> np.ndarray:
        """Cells of ``passable`` 8-connected to ``seed`` (seed included)."""
        grid = (seed | passable).astype(np.uint8)
        n, labels = cv2.connectedComponents(grid, connectivity=8)
        hit = np.unique(labels[seed])
        return np.isin(labels, hit[hit > 0]) if n > 1 else seed.copy()


def _point_segment_2d(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """(K,) distances of the points p (K, 2) to the segment a-b."""
    ab = b - a
    L2 = float(ab @ ab)
    t = np.zeros(len(p)) if L2 < 1e-18 else np.clip((p - a) @ ab / L2, 0.0, 1.0)
    return np.hypot(*(p - (a + t[:, None] * ab)).T)
