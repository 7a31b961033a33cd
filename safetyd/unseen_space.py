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
from safetyd.line_of_sight import occluding_links
from safetyd.types import FloatArray, LinkState, Track, TrackStatus

AXIS_FRACTIONS = (0.3, 0.6, 0.9)        # sample points on a standing person's axis (fraction of the height)
MAX_GROW_CELLS = 64                     # a gap of more than this many cells' walk: anywhere unseen
_KERNELS = (cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3)), np.ones((3, 3), np.uint8))
_ZERO2 = np.zeros(2)
_EPS = 1e-12                            # geometry._segment_distance's: below it a segment is a point
try:                                    # np.clip's ufunc, without np.clip's Python wrapper (same values)
    from numpy._core.umath import clip as _clip
except ImportError:                     # pragma: no cover
    _clip = np.clip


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
        self._outside = ~self.watched
        self._w = np.flatnonzero(self.watched.ravel())            # flat indices of the watched cells
        wxy = self._xy[self._w]
        self._wxy = wxy                                           # (W, 2)
        self._cell_rho = np.hypot(wxy[:, 0], wxy[:, 1])           # floor distance from the base axis
        heights = np.array([f * self.person_height for f in AXIS_FRACTIONS])
        tgt = np.empty((len(wxy), len(heights), 3))               # (W, H, 3) the axis points, the same for all
        tgt[:, :, :2] = wxy[:, None, :]
        tgt[:, :, 2] = heights[None, :]
        self._tgt = tgt
        # fixed per-camera, per-cell geometry, stacked over the cameras (index k): what the sight-line tests
        # of every update need that depends only on the camera and the cell
        pos_k, fov_k, az_k, rho_k, dz_k, c2_k, l2_k = [], [], [], [], [], [], []
        self._cam_index: dict[str, int] = {}
        for cam in cameras:
            pos = np.asarray(cam.position_B, float).reshape(3)
            axis = np.asarray(cam.X_BC[:3, 2], float)
            d = tgt - pos
            inc = np.arccos(np.clip(d @ axis / np.maximum(np.linalg.norm(d, axis=2), 1e-12), -1.0, 1.0))
            c2 = tgt[:, 0, :2] - pos[:2]                          # (W, 2) floor vectors to the cells
            self._cam_index[cam.name] = len(pos_k)           # a repeated name: the last one, as before
            pos_k.append(pos)
            fov_k.append(inc <= float(cam.max_incidence))         # (W, H) in the field of view
            az_k.append(np.arctan2(wxy[:, 1] - pos[1], wxy[:, 0] - pos[0]))
            rho_k.append(np.hypot(wxy[:, 0] - pos[0], wxy[:, 1] - pos[1]))
            dz_k.append(tgt[:, :, 2] - pos[2])                    # (W, H)
            c2_k.append(c2)
            l2_k.append(np.einsum("ij,ij->i", c2, c2))
        W, H = len(wxy), len(heights)
        self._pos = np.array(pos_k, float).reshape(-1, 3)
        self._cam_finite = np.isfinite(self._pos).all(axis=1)
        self._fov = np.array(fov_k, bool).reshape(-1, W, H)
        self._az = np.array(az_k, float).reshape(-1, W)
        self._rho = np.array(rho_k, float).reshape(-1, W)
        self._rr = np.maximum(self._rho, 1e-9)
        self._dz = np.array(dz_k, float).reshape(-1, W, H)
        self._c2 = np.array(c2_k, float).reshape(-1, W, 2)
        self._l2 = np.maximum(np.array(l2_k, float).reshape(-1, W), 1e-18)
        # the same, flat over (camera, cell) rows: row k * W + cell
        self._W, self._H = W, H
        self._az1, self._rho1, self._rr1 = self._az.ravel(), self._rho.ravel(), self._rr.ravel()
        self._fov2, self._dz2 = self._fov.reshape(-1, H), self._dz.reshape(-1, H)
        self._c22, self._l21 = self._c2.reshape(-1, 2), self._l2.ravel()
        # and over sight lines, line (k * W + cell) * H + h: direction (3, K W H) and its squared length
        d1 = tgt[None, :, :, :] - self._pos[:, None, None, :]            # (K, W, H, 3)
        self._a1 = (d1 * d1).sum(-1).ravel()
        self._d1 = np.ascontiguousarray(d1.reshape(-1, 3).T)
        self._tgt1 = tgt.reshape(-1, 3)                                   # row cell * H + h
        self.occupied = np.ones((self.n, self.n), bool)           # before the first update: unknown
        self._t: float | None = None
        self._pending: np.ndarray | None = None   # seeds given before the first update
        self._carry = 0.0
        self._links: tuple[LinkState, ...] = ()
        self._vp_key: tuple[bytes, bytes, bytes] | None = None   # virtual_people's last question and answer
        self._vp_chosen: list[int] = []

    # ------------------------------------------------------------------
    def update(self, now: float, links: Iterable[LinkState], ready_cameras: Iterable[str],
               occluding_people: Iterable[tuple[Sequence[float], float, float]] = (),
               tracks: Iterable[Track] = ()) -> None:
        """occluding_people: (xy, radius, height) of the people detected this
        cycle (they hide what stands behind them); tracks: every track (the
        floor they stand on is theirs)."""
        links = tuple(links)
        self._links = links                       # (every link has its stand-in)
        blockers = occluding_links(links)         # (the mark's small balls hide nobody)
        people = list(occluding_people)
        occ = self._occluders(blockers, people)
        ks = sorted({self._cam_index[n] for n in ready_cameras if n in self._cam_index})
        track_xy = np.array([np.asarray(t.xy, float)[:2] for t in tracks], float).reshape(-1, 2)
        finite = occ is not None and np.isfinite(track_xy).all() and bool(self._cam_finite[ks].all())
        if not finite:
            self.occupied = np.ones((self.n, self.n), bool)
            self._t, self._carry = float(now), 0.0
            self._pending = None                     # (every cell holds them)
            return
        a, b, r = occ
        grown = None if self._t is None else self._grown(now)
        # only cells someone could have reached can become occupied (first look: all cells); of those,
        # the ones kept out (seen, a track's, the arm's) are computed, cheapest test first, each on the
        # cells the earlier ones left
        sel = np.arange(len(self._w)) if grown is None else np.flatnonzero(grown.ravel()[self._w])
        keep = np.zeros(len(sel), bool)                           # kept out, over sel
        if len(sel):
            if len(track_xy):
                wxy = self._wxy[sel]
                d = np.hypot(wxy[None, :, 0] - track_xy[:, 0, None], wxy[None, :, 1] - track_xy[:, 1, None])
                keep |= (d <= 2.0 * self.person_radius).any(axis=0)
            n_links = len(blockers)
            if n_links:
                rest = np.flatnonzero(~keep)
                keep[rest] = self._inside_arm_cells(a[:n_links], b[:n_links], r[:n_links] - self.margin,
                                                    sel[rest])
            rest = np.flatnonzero(~keep)
            if len(rest) and ks:
                keep[rest] = self._seen(np.array(ks), a, b, r, n_links, sel, rest)
        keep_out = np.zeros(self.n * self.n, bool)
        keep_out[self._w[sel[keep]]] = True
        keep_out = keep_out.reshape(self.n, self.n)
        if grown is None:
            # every unseen cell connected to the outside through unseen cells, and the seeds so far
            grown = self._flood(self._outside, ~keep_out)
            if self._pending is not None:
                grown = grown | self._pending
                self._pending = None
        self.occupied = (grown & ~keep_out) | self._outside
        self._t = float(now)

    def seed(self, xy: Sequence[float], radius: float) -> None:
        """A person could be anywhere within ``radius`` of ``xy`` (a coasting
        track handed over by the tracker, safetyd.tracking): those watched
        cells (every cell whose square meets the disc) become possibly
        occupied.  The next ``update`` grows them and empties the ones a
        ready camera sees clear, the arm fills or a track stands on, so only
        the unseen places the person could have walked to stay.  Non-finite
        input: every watched cell."""
        disc = self._disc(xy, radius)
        if self._t is None:
            # before the first update every cell is possibly occupied, but that update keeps only the
            # unseen cells connected to the outside: a seed is added to what it keeps (a shadow closed
            # off next to the column would otherwise count as empty)
            self._pending = disc if self._pending is None else self._pending | disc
            return
        self.occupied |= disc

    def _disc(self, xy: Sequence[float], radius: float) -> np.ndarray:
        """(n, n) the cells whose square meets the disc; every cell for non-finite input."""
        x, y, r = float(xy[0]), float(xy[1]), float(radius)
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(r)):
            return np.ones((self.n, self.n), bool)
        d = np.hypot(self._xy[:, 0] - x, self._xy[:, 1] - y).reshape(self.n, self.n)
        return d <= r + self.cell * (0.5 * math.sqrt(2.0))

    def _grown(self, now: float) -> np.ndarray:
        """The possibly occupied set grown by the walk since the last update
        (every cell when that walk is longer than MAX_GROW_CELLS)."""
        dt = max(0.0, float(now) - self._t)
        self._carry += self.speed * dt
        steps = int(self._carry // self.cell)
        self._carry -= steps * self.cell
        if steps > MAX_GROW_CELLS:
            return np.ones((self.n, self.n), bool)
        if steps == 0:
            return self.occupied.copy()
        grown = self.occupied.view(np.uint8)
        for k in range(steps):
            grown = cv2.dilate(grown, _KERNELS[k % 2])
        return grown.view(bool)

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
        A = np.array([np.asarray(l.a, float)[:2] for l in self._links])        # (L, 2)
        B = np.array([np.asarray(l.b, float)[:2] for l in self._links])
        key = (pts.tobytes(), A.tobytes(), B.tobytes())          # the same cells and links: the same answer
        if key != self._vp_key:
            self._vp_key, self._vp_chosen = key, _nearest_points(pts, A, B)
        chosen = self._vp_chosen
        z_d = self.cell * (1.0 + 0.5 * math.sqrt(2.0))
        cov = np.diag([z_d**2 / 4.0, z_d**2 / 4.0, 0.0, 0.0])
        return tuple(Track(-(i + 1), TrackStatus.TENTATIVE, self._t if self._t is not None else 0.0,
                           pts[k].copy(), _ZERO2.copy(), cov, 0.0, z_d, self.person_radius, self.person_height)
                     for i, k in enumerate(sorted(chosen)))

    @property
    def watched_xy(self) -> FloatArray:
        """(W, 2) centres of the watched cells, in the order ``seen_by_each`` uses."""
        return self._wxy

    def seen_by_each(self, links: Iterable[LinkState], camera_names: Sequence[str]) -> np.ndarray:
        """(len(camera_names), W) bool: which watched cells each named camera
        sees clear past the arm at ``links`` with nobody in the room (the test
        ``update`` applies to its ready cameras, camera by camera); the cells
        the arm itself fills are False for every camera.  For layout checks
        (safetyd.coverage), not the cycle."""
        links = occluding_links(links)
        occ = self._occluders(links, [])
        out = np.zeros((len(camera_names), len(self._w)), bool)
        if occ is None:
            return out
        a, b, r = occ
        every = np.arange(len(self._w))
        free = every[~self._inside_arm_cells(a, b, r - self.margin, every)] if links else every
        for i, name in enumerate(camera_names):
            k = self._cam_index.get(name)
            if k is not None and self._cam_finite[k] and len(free):
                out[i, free] = self._seen(np.array([k]), a, b, r, len(links), free, np.arange(len(free)))
        return out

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

    def _seen(self, ks, a, b, r, n_links: int, sel: np.ndarray, rest: np.ndarray) -> np.ndarray:
        """(len(rest),) are the watched cells sel[rest] seen by one of the
        ready cameras ks (indices into the stacked camera arrays)?  sel (S,):
        the cells tested this update, as local watched-cell indices (a
        person's shadow is computed over all of them, see ``_behind_people``);
        occluders 0..n_links-1 are the arm's links (exact 3-D test), the rest
        upright people."""
        cells = sel[rest]
        kc = (ks[:, None] * self._W + cells[None, :]).ravel()              # (K C,) camera-cell rows
        clear = self._fov2.take(kc, axis=0)                                              # (K C, H) sight lines still clear
        if n_links:
            self._behind_links(clear, ks, cells, kc, a[:n_links], b[:n_links], r[:n_links])
        if len(r) > n_links:
            self._behind_people(clear, ks, sel, rest, kc, a[n_links:], b[n_links:, 2] + r[n_links:], r[n_links:])
        return (clear.sum(axis=1) >= self.need).reshape(len(ks), len(cells)).any(axis=0)

    def _behind_links(self, clear, ks, cells, kc, a, b, r) -> None:
        """Clear the sight lines (K C, H) from the cameras ks to the cells
        that pass within r[j] of link capsule j (exact segment distances).
        The exact test runs on the lines a conservative prefilter lets
        through: a line qualifies when its cell is in the capsule's azimuth
        sector as seen from the camera (widened by the radius; every
        direction when the capsule is over the camera) and beyond its nearest
        floor distance, and the line's height, over the capsule's range of
        floor distances, meets the capsule's."""
        K, C, M, H = len(ks), len(cells), len(r), self._H
        pos = self._pos[ks]                                               # (K, 3)
        pa = a[None, :, :2] - pos[:, None, :2]                            # (K, M, 2)
        pb = b[None, :, :2] - pos[:, None, :2]
        ra, rb = np.hypot(pa[..., 0], pa[..., 1]), np.hypot(pb[..., 0], pb[..., 1])     # (K, M)
        ab = pb - pa
        L2 = ab[..., 0] * ab[..., 0] + ab[..., 1] * ab[..., 1]
        tt = np.where(L2 > 1e-18, _clip(-(pa[..., 0] * ab[..., 0] + pa[..., 1] * ab[..., 1])
                                        / np.maximum(L2, 1e-18), 0.0, 1.0), 0.0)
        foot = pa + tt[..., None] * ab
        dmin = np.hypot(foot[..., 0], foot[..., 1])                       # nearest floor distance of the axis
        fa, fb = np.arctan2(pa[..., 1], pa[..., 0]), np.arctan2(pb[..., 1], pb[..., 0])
        span = (fb - fa + math.pi) % (2 * math.pi) - math.pi              # the shorter arc (the axis misses pos)
        mid = fa + 0.5 * span
        half = 0.5 * np.abs(span) + np.arcsin(np.minimum(1.0, r / np.maximum(np.minimum(ra, rb), 1e-9))) + 1e-6
        # a cell is in the sector when lo <= azimuth < hi (or, across +-pi, either)
        lo = (mid - half + math.pi) % (2 * math.pi) - math.pi
        hi = (mid + half + math.pi) % (2 * math.pi) - math.pi
        near_side = dmin - r
        cell_az = self._az1[kc].reshape(K, 1, C)
        after_lo, before_hi = cell_az >= lo[..., None], cell_az < hi[..., None]
        member = np.where((lo <= hi)[..., None], after_lo & before_hi, after_lo | before_hi)     # (K, M, C)
        member &= self._rho1[kc].reshape(K, 1, C) >= near_side[..., None]
        member[(dmin <= r) | (half >= math.pi)] = True                    # the capsule is over the camera
        p = np.flatnonzero(member)                                        # (k M + j) C + c
        if len(p) == 0:
            return
        kj = p // C
        kk = kj // M
        row = kk * C + (p - kj * C)                                       # in clear
        j = kj - kk * M
        g = kc[row]
        rr = self._rr1.take(g)[:, None]
        dz = self._dz2.take(g, axis=0)                                         # (P, H)
        pz = pos[kk, 2][:, None]
        z1 = pz + dz * np.minimum(np.maximum(near_side, 0.0).ravel()[kj][:, None] / rr, 1.0)
        z2 = pz + dz * np.minimum((np.maximum(ra, rb) + r).ravel()[kj][:, None] / rr, 1.0)
        zlo = (np.minimum(a[:, 2], b[:, 2]) - r)[j, None]
        zhi = (np.maximum(a[:, 2], b[:, 2]) + r)[j, None]
        q = np.flatnonzero((np.maximum(z1, z2) >= zlo) & (np.minimum(z1, z2) <= zhi) & clear.take(row, axis=0))
        if len(q) == 0:
            return
        pi = q // H
        h = q - pi * H
        kj, j, row = kj[pi], j[pi], row[pi]
        line = g[pi] * H + h
        # the exact distances of the lines (camera -> axis point) to the capsules' axes, as
        # geometry.paired_segment_distances computes them, with the lines' part fixed at construction
        d1, aa = self._d1.take(line, axis=1), self._a1.take(line)
        d2 = (b - a).T                                                    # (3, M)
        e = (d2.T * d2.T).sum(-1)
        rv = (pos[:, None, :] - a[None, :, :]).reshape(-1, 3)             # (K M, 3): camera - capsule start
        f = (np.repeat(d2.T[None], K, axis=0).reshape(-1, 3) * rv).sum(-1)
        if (aa <= _EPS).any() or (e[j] <= _EPS).any():                     # a point: the general code
            cell = g[pi] - (g[pi] // self._W) * self._W
            d = paired_segment_distances(pos[row // C], self._tgt1[cell * H + h], a[j], b[j])
        else:
            d = _line_segment_distances(d1, aa, rv.T.take(kj, axis=1), d2.take(j, axis=1), e.take(j), f.take(kj))
        hit = d < r[j]
        clear.reshape(-1)[row[hit] * H + h[hit]] = False

    def _behind_people(self, clear, ks, sel, rest, kc, xy, top, rp) -> None:
        """Clear the sight lines (K C, H) from the cameras ks to the cells
        sel[rest] that pass within rp of an upright person at xy (from the
        floor to ``top`` - rp).  For an upright axis the distance to a sight
        line is the floor distance of the axis from the line's floor
        projection, wherever the line is between the axis's end heights
        (exact; above the head it is not blocked).  Candidates: the cells in
        the person's azimuth sector as seen from the camera and beyond the
        person's near side.  (The floor dot products come from one matrix
        product per camera and person over that sector's cells of sel: that
        is how they were rounded, so the same cells are in it.)"""
        K, S, C, H, W = len(ks), len(sel), len(rest), self._H, self._W
        pos = self._pos[ks]
        xs, ys, rps = xy[:, 0].tolist(), xy[:, 1].tolist(), rp.tolist()
        gk, gq, los, his, wrap, reach = [], [], [], [], [], []
        for i in range(K):
            px, py = float(pos[i, 0]), float(pos[i, 1])
            for q in range(len(rps)):
                d0, d1 = xs[q] - px, ys[q] - py
                dp = math.hypot(d0, d1)
                if dp <= rps[q]:                                          # the camera is inside the capsule
                    clear[i * C:(i + 1) * C] = False
                    while gk and gk[-1] == i:
                        for v in (gk, gq, los, his, wrap, reach):
                            v.pop()
                    break
                mid, half = math.atan2(d1, d0), math.asin(min(1.0, rps[q] / dp)) + 1e-6
                lo = (mid - half + math.pi) % (2 * math.pi) - math.pi
                hi = (mid + half + math.pi) % (2 * math.pi) - math.pi
                gk.append(i), gq.append(q), los.append(lo), his.append(hi), wrap.append(lo > hi)
                reach.append(dp - rps[q])
        if not gk:
            return
        gk, gq = np.array(gk), np.array(gq)
        ks_sel = (ks[gk, None] * W + sel[None, :])                        # (G, S)
        az = self._az1[ks_sel]
        after, before = az >= np.array(los)[:, None], az < np.array(his)[:, None]
        win = np.where(np.array(wrap)[:, None], after | before, after & before)
        win &= self._rho1[ks_sel] >= np.array(reach)[:, None]
        n_sector = win.sum(axis=1)                                        # the old matrix product's rows
        mine = win[:, rest]                                               # (G, C)
        e = np.flatnonzero(mine)
        if len(e) == 0:
            return
        ge = e // C
        loc = e - ge * C
        row = gk[ge] * C + loc                                            # in clear
        g = kc[row]
        c = self._c22.take(g, axis=0)                                               # (E, 2) floor vectors to the cells
        D = xy[gq, :2] - pos[gk, :2]                                      # (G, 2) to the people
        cd = np.empty(len(e))
        ends = np.cumsum(mine.sum(axis=1))
        s0 = 0
        for gi, s1 in enumerate(ends.tolist()):
            if s1 > s0:
                if s1 - s0 == 1 and n_sector[gi] > 1:                      # one row of several: as among them
                    cd[s0] = (c[[s0, s0]] @ D[gi])[0]
                else:
                    cd[s0:s1] = c[s0:s1] @ D[gi]
            s0 = s1
        s = _clip(cd / self._l21[g], 0.0, 1.0)                            # along the line, at the closest approach
        foot = c * s[:, None]
        De = D.take(ge, axis=0)
        near = np.hypot(foot[:, 0] - De[:, 0], foot[:, 1] - De[:, 1]) < rp[gq[ge]]
        z = pos[gk[ge], 2][:, None] + self._dz2.take(g, axis=0) * s[:, None]          # (E, H) the line's height there
        blocked = near[:, None] & (z <= top[gq[ge]][:, None])
        clear.reshape(-1)[(row[:, None] * H + np.arange(H)).ravel()[blocked.ravel()]] = False

    def _inside_arm(self, a, b, r, sel=None) -> np.ndarray:
        """(W,) watched cells (among ``sel``, default all) where a person's
        axis would be closer to a link than the two radii (no person stands
        there)."""
        cells = np.arange(len(self._w)) if sel is None else np.flatnonzero(sel)
        out = np.zeros(len(self._w), bool)
        out[cells] = self._inside_arm_cells(a, b, r, cells)
        return out

    def _inside_arm_cells(self, a, b, r, cells) -> np.ndarray:
        """(len(cells),) _inside_arm for the watched cells ``cells`` (local indices)."""
        out = np.zeros(len(cells), bool)
        if len(cells) == 0:
            return out
        lo, hi = AXIS_FRACTIONS[0] * self.person_height, AXIS_FRACTIONS[-1] * self.person_height
        ab = np.concatenate((a, b))
        reach = float(np.max(np.hypot(ab[:, 0], ab[:, 1]))) + float(r.max()) + self.person_radius
        inside = np.flatnonzero(self._cell_rho[cells] <= reach)
        if len(inside) == 0:
            return out
        ci = cells[inside]
        p0 = np.c_[self._wxy[ci], np.full(len(ci), lo)]
        p1 = np.c_[self._wxy[ci], np.full(len(ci), hi)]
        d = segment_distances(p0, p1, a, b)
        out[inside] = np.any(d < r[None, :] + self.person_radius, axis=1)
        return out

    @staticmethod
    def _flood(seed: np.ndarray, passable: np.ndarray) -> np.ndarray:
        """Cells of ``passable`` 8-connected to ``seed`` (seed included)."""
        grid = (seed | passable).astype(np.uint8)
        n, labels = cv2.connectedComponents(grid, connectivity=8)
        hit = np.unique(labels[seed])
        return np.isin(labels, hit[hit > 0]) if n > 1 else seed.copy()


def _line_segment_distances(d1, a, r, d2, e, f) -> FloatArray:
    """(P,) geometry._segment_distance of the segments p0-p1 and q0-q1 for
    the same arithmetic on the same numbers, where neither is a point
    (a = |d1|^2 > eps, e = |d2|^2 > eps), from d1 = p1 - p0, d2 = q1 - q0,
    r = p0 - q0 (each (3, P)), a, e and f = d2 . r (P,): the branches for
    points are no-ops then and left out, the rest is written out term by
    term in the order numpy sums a length-3 last axis."""
    b = d1[0] * d2[0] + d1[1] * d2[1] + d1[2] * d2[2]
    c = d1[0] * r[0] + d1[1] * r[1] + d1[2] * r[2]
    den = a * e - b * b
    ok = den > _EPS
    s = np.where(ok, _clip((b * f - c * e) / np.where(ok, den, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / e
    s = np.where(t < 0.0, _clip(-c / a, 0.0, 1.0), np.where(t > 1.0, _clip((b - c) / a, 0.0, 1.0), s))
    t = _clip(t, 0.0, 1.0)
    diff = r + d1 * s - d2 * t
    return np.sqrt(diff[0] * diff[0] + diff[1] * diff[1] + diff[2] * diff[2])


def _nearest_points(pts: FloatArray, A: FloatArray, B: FloatArray) -> list[int]:
    """Per link A[l]-B[l] (floor coordinates, (L, 2) each), in order, the
    index of the point of pts (K, 2) nearest to the link's axis on the floor (the first of equals), duplicates left out:
    what ``_point_segment_2d`` and argmin over all of pts give.  All links
    at once with a plain dot product first, then, where more than one point
    is within 1e-7 m of the nearest (the two roundings differ by far less),
    ``_point_segment_2d`` over those points (its matrix product rounds each
    row alike when there are two rows or more)."""
    if len(pts) == 1:
        return [0]
    if not (np.isfinite(A).all() and np.isfinite(B).all()):
        ks = [int(np.argmin(_point_segment_2d(pts, a, b))) for a, b in zip(A, B)]
    else:
        AB = B - A
        L2 = (AB * AB).sum(axis=1)
        pa = pts[None, :, :] - A[:, None, :]                               # (L, K, 2)
        g = pa[..., 0] * AB[:, 0, None] + pa[..., 1] * AB[:, 1, None]
        t = np.clip(g / np.where(L2 < 1e-18, 1.0, L2)[:, None], 0.0, 1.0)
        t[L2 < 1e-18] = 0.0
        d = np.hypot(pa[..., 0] - t * AB[:, 0, None], pa[..., 1] - t * AB[:, 1, None])
        close = d <= d.min(axis=1, keepdims=True) + 1e-7
        n_close = close.sum(axis=1)
        ks = close.argmax(axis=1).tolist()
        for l in np.flatnonzero(n_close != 1).tolist():
            idx = np.flatnonzero(close[l]) if n_close[l] else np.arange(len(pts))     # (none: overflow)
            ks[l] = int(idx[np.argmin(_point_segment_2d(pts[idx], A[l], B[l]))])
    chosen: list[int] = []
    for k in ks:
        if k not in chosen:
            chosen.append(k)
    return chosen


def _point_segment_2d(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """(K,) distances of the points p (K, 2) to the segment a-b."""
    ab = b - a
    L2 = float(ab @ ab)
    t = np.zeros(len(p)) if L2 < 1e-18 else np.clip((p - a) @ ab / L2, 0.0, 1.0)
    return np.hypot(*(p - (a + t[:, None] * ab)).T)
