"""The unseen-space stage computes exactly what it computed before it was made fast: the same
possibly occupied cells after every update and seed, and the same stand-ins, bit for bit, against a
verbatim copy of the old code (``ReferenceUnseenSpace`` below, as of commit 796942e), over random arm
poses, people (some standing on cell edges, some over a camera), tracks, camera layouts and subsets,
time steps, seeds and garbage input."""

from __future__ import annotations

import math
import types
from collections.abc import Iterable, Sequence

import cv2
import numpy as np
import pytest

from safetyd.arm_model import ArmModel
from safetyd.camera.fisheye import FisheyeCamera
from safetyd.config import load_zones
from safetyd.geometry import paired_segment_distances, pose_rpy, segment_distances
from safetyd.types import FloatArray, LinkState, Track, TrackStatus
from safetyd.unseen_space import UnseenSpace

AXIS_FRACTIONS = (0.3, 0.6, 0.9)
MAX_GROW_CELLS = 64
_KERNELS = (cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3)), np.ones((3, 3), np.uint8))
_ZERO2 = np.zeros(2)


# ----------------------------------------------------------------------
# the reference: the old code, unchanged

class ReferenceUnseenSpace:
    """UnseenSpace as of 796942e (before the vectorised rewrite), verbatim but for the name."""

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


# ----------------------------------------------------------------------
# the comparison

ARM = ArmModel.load("pa10")
LAB = [FisheyeCamera.from_config(c) for c in load_zones("zones/lab.yaml").cameras]
FOUR = [FisheyeCamera.from_config(c) for c in load_zones("zones/four_cameras.yaml").cameras]
TRACK_FIELDS = ("id", "status", "stamp", "xy", "v", "cov", "speed_toward_arm", "z_d", "radius_m", "height_m")


def camera(name, xyz, rpy_deg=(0.0, 0.0, 0.0), fov_deg=185.0):
    """What UnseenSpace reads of a camera."""
    X = pose_rpy(np.asarray(xyz, float), np.radians(rpy_deg))
    return types.SimpleNamespace(name=name, position_B=X[:3, 3].copy(), X_BC=X, max_incidence=0.5 * math.radians(fov_deg))


def same_tracks(x, y) -> bool:
    if len(x) != len(y):
        return False
    for s, t in zip(x, y):
        for f in TRACK_FIELDS:
            u, v = getattr(s, f), getattr(t, f)
            if isinstance(u, np.ndarray) or isinstance(v, np.ndarray):
                if not (np.shape(u) == np.shape(v) and np.array_equal(u, v)):
                    return False
            elif u != v or type(u) is not type(v):
                return False
    return True


class Pair:
    """The new and the reference stage, driven alike, compared after every call."""

    def __init__(self, cams, *args, **kw):
        self.new, self.ref = UnseenSpace(cams, *args, **kw), ReferenceUnseenSpace(cams, *args, **kw)
        self.calls = 0

    def check(self, what):
        n, r = self.new, self.ref
        assert np.array_equal(n.occupied, r.occupied), (what, int((n.occupied != r.occupied).sum()))
        assert n.occupied.dtype == r.occupied.dtype and n.occupied.shape == r.occupied.shape, what
        assert n._t == r._t and n._carry == r._carry, what
        assert np.array_equal(n.occupied_xy(), r.occupied_xy()), what

    def update(self, *args):
        self.new.update(*args)
        self.ref.update(*args)
        self.calls += 1
        self.check(("update", self.calls))

    def seed(self, xy, radius):
        self.new.seed(xy, radius)
        self.ref.seed(xy, radius)
        self.check(("seed", xy, radius))

    def virtual_people(self, links=None):
        a, b = self.new.virtual_people(links), self.ref.virtual_people(links)
        assert same_tracks(a, b), ("virtual_people", self.calls, a, b)
        return a


def random_cameras(rng, cell):
    kind = rng.integers(4)
    if kind == 0:
        return LAB
    if kind == 1:
        return FOUR
    cams = []
    for i in range(int(rng.integers(1, 6))):
        xy = rng.uniform(-0.7, 0.7, 2)
        if rng.random() < 0.3:
            xy = np.round(xy / cell) * cell                  # over a cell centre
        z = rng.uniform(0.2, 0.9)
        rpy = (rng.normal(0, 10), rng.normal(0, 10), rng.uniform(-180, 180)) if rng.random() < 0.5 else (0, 0, 0)
        name = f"c{i}" if rng.random() < 0.9 else "c0"      # now and then a name twice
        cams.append(camera(name, (xy[0], xy[1], z), rpy, rng.uniform(120, 200)))
    return cams


def random_point(rng, cell, cams, far=4.0):
    """A floor point: anywhere, on a cell centre, on a cell edge or corner, or over a camera."""
    u = rng.random()
    if u < 0.1 and cams:
        p = np.asarray(cams[int(rng.integers(len(cams)))].position_B, float)[:2].copy()
        return p + (rng.normal(0, 0.1, 2) if rng.random() < 0.5 else 0.0)
    p = rng.uniform(-far, far, 2)
    if u < 0.3:
        return np.round(p / cell) * cell
    if u < 0.5:
        return (np.floor(p / cell) + 0.5) * cell
    if u < 0.6:
        return np.array([(np.floor(p[0] / cell) + 0.5) * cell, p[1]])
    return p


def random_links(rng, q):
    # the mark's 3 cm balls left out: the new class does not count them as occluders
    # (safetyd.line_of_sight.occluding_links, 9f89ace), the verbatim old one had no such rule
    from safetyd.arm_model import MARK_LINKS
    links = [l for l in ARM.link_states(q, rng.normal(0, 0.5, len(q))) if l.name not in MARK_LINKS]
    u = rng.random()
    if u < 0.03:                                             # garbage
        i = int(rng.integers(len(links)))
        l = links[i]
        links[i] = LinkState(l.name, np.array([np.nan, l.a[1], l.a[2]]), l.b, l.radius, l.va, l.vb)
    elif u < 0.06:                                           # a point capsule (a sphere)
        i = int(rng.integers(len(links)))
        l = links[i]
        links[i] = LinkState(l.name, l.a.copy(), l.a.copy(), l.radius, l.va, l.vb)
    elif u < 0.08:
        links = []
    elif u < 0.10:                                           # a link far away
        l = links[-1]
        links.append(LinkState("far", np.array([30.0, 2.0, 1.0]), np.array([31.0, 2.5, 0.2]), 0.1, l.va, l.vb))
    return links


def run_random(seed, steps=25):
    rng = np.random.default_rng(seed)
    cell = float(rng.choice([0.15, 0.15, 0.2, 0.1]))
    cams = random_cameras(rng, cell)
    kw = dict(watch_radius_m=float(rng.choice([3.5, 2.5, 1.8])), cell_m=cell,
              min_clear_points=int(rng.choice([2, 2, 1, 3])))
    pr = float(rng.uniform(0.15, 0.3))
    pair = Pair(cams, float(rng.uniform(1.5, 1.9)), pr, float(rng.choice([2.0, 1.6])), **kw)
    names = [c.name for c in cams] + ["nobody"]
    q = rng.uniform(-1.5, 1.5, ARM.n) if rng.random() < 0.7 else np.zeros(ARM.n)
    t = 0.0
    for _ in range(steps):
        if rng.random() < 0.7:
            q = q + rng.normal(0, 0.05, ARM.n)               # the arm moves on
        elif rng.random() < 0.3:
            q = rng.uniform(-2.0, 2.0, ARM.n)
        links = random_links(rng, q)
        ready = [str(n) for n in rng.choice(names, int(rng.integers(0, len(names) + 1)), replace=True)]
        people = []
        for _ in range(int(rng.integers(0, 6))):
            xy = random_point(rng, cell, cams)
            people.append((tuple(xy) if rng.random() < 0.5 else xy, float(rng.uniform(0.15, 0.3)) + 0.0 * pr,
                           float(rng.uniform(1.2, 1.9))))
        if people and rng.random() < 0.02:
            people[0] = ((np.nan, 0.0), 0.25, 1.75)
        tracks = [Track(i + 1, TrackStatus.CONFIRMED, t, np.asarray(p[0], float), np.zeros(2), np.eye(4), 0.0, 0.1)
                  for i, p in enumerate(people) if rng.random() < 0.8]
        for _ in range(int(rng.integers(0, 2))):
            xy = random_point(rng, cell, cams)
            if rng.random() < 0.3:                            # two radii from a cell centre, exactly
                xy = np.round(xy / cell) * cell + np.array([2.0 * pr, 0.0])
            tracks.append(Track(99, TrackStatus.COASTING, t, xy, np.zeros(2), np.eye(4), 0.0, 0.3))
        if tracks and rng.random() < 0.02:
            tracks.append(Track(98, TrackStatus.COASTING, t, np.array([np.inf, 0.0]), np.zeros(2), np.eye(4), 0.0, 0.3))
        t += float(rng.choice([0.0, 1 / 30, 1 / 15, 1 / 15, 0.1, 0.4, 40.0], p=[.05, .25, .35, .15, .1, .07, .03]))
        pair.update(t, links, ready, people, tracks)
        if rng.random() < 0.15:
            pair.seed(random_point(rng, cell, cams), float(rng.choice([0.0, 0.3, 1.2, np.nan])))
        pair.virtual_people(links)
        if rng.random() < 0.3:
            pair.virtual_people()
        if rng.random() < 0.2:
            pair.virtual_people(random_links(rng, q + rng.normal(0, 0.2, ARM.n)))
    return pair


@pytest.mark.parametrize("seed", range(60))
def test_random_sequences_give_the_same_cells_and_stand_ins(seed):
    run_random(seed)


def test_the_upright_arm_with_one_camera_ties_and_all():
    """The arm upright over the base: cells at equal floor distances from the links (the stand-ins'
    argmin takes the first of equals), a column shadow, a person on a cell edge, one over a camera."""
    for cams, ready in ((LAB, ["left"]), (LAB, ["right"]), (LAB, ["left", "right"]), (FOUR, ["front"]), (LAB, [])):
        pair = Pair(cams, 1.75, 0.25, 2.0)
        up = tuple(ARM.link_states(np.zeros(7), np.zeros(7)))
        t = 0.0
        for k in range(40):
            t = round(t + 1 / 15, 6)
            people = [((0.225, 1.05), 0.25, 1.75)] if k % 3 else [((-0.35, 0.0), 0.25, 1.75), ((1.5, 0.075), 0.2, 1.6)]
            pair.update(t, up, ready, people)
            pair.virtual_people(up)


def test_no_cameras_no_links_no_people():
    pair = Pair([], 1.75, 0.25, 2.0)
    pair.update(0.0, (), ["left"])
    pair.virtual_people()
    up = tuple(ARM.link_states(np.zeros(7), np.zeros(7)))
    pair.update(0.1, up, [], [((1.0, 0.0), 0.25, 1.75)])
    pair.virtual_people()
    pair = Pair(LAB, 1.75, 0.25, 2.0)
    pair.seed((1.0, 0.0), 0.5)                                # before the first update: nothing to do
    pair.update(0.0, (), ["left", "right"], [((1.0, 0.0), 0.25, 1.75)])
    pair.update(0.5, (), ["left", "right"], [((-0.35, 0.0), 0.25, 1.75)])   # a person over a camera
    pair.virtual_people(up)
    pair.update(0.6, up, ["left", "right"], [], [Track(1, TrackStatus.CONFIRMED, 0.6, np.array([np.nan, 0.0]),
                                                        np.zeros(2), np.eye(4), 0.0, 0.1)])
    pair.virtual_people()


def test_the_arm_cells_of_safetyd_check_coverage():
    """safetyd.coverage calls _occluders and _inside_arm (all cells) directly."""
    rng = np.random.default_rng(7)
    new, ref = UnseenSpace(LAB, 1.75, 0.25, 2.0), ReferenceUnseenSpace(LAB, 1.75, 0.25, 2.0)
    for _ in range(20):
        links = ARM.link_states(rng.uniform(-2, 2, 7), np.zeros(7))
        a, b, r = new._occluders(links, [])
        assert np.array_equal(new._inside_arm(a, b, r - new.margin), ref._inside_arm(a, b, r - ref.margin))
        sel = rng.random(len(new._w)) < 0.5
        assert np.array_equal(new._inside_arm(a, b, r - new.margin, sel), ref._inside_arm(a, b, r - ref.margin, sel))


def test_the_nearest_points_of_near_ties_are_the_old_argmin():
    """Stand-ins: the first of the points nearest to a link, with points a few roundings apart (where a
    plain dot product and the old matrix product could order them differently) and exact ties."""
    from safetyd.unseen_space import _nearest_points

    rng = np.random.default_rng(3)
    for _ in range(400):
        k = int(rng.integers(1, 12))
        base = rng.uniform(-3, 3, 2)
        pts = base + rng.normal(0, 1e-15 if rng.random() < 0.5 else 1e-9, (k, 2)) * rng.integers(0, 3, (k, 1))
        if rng.random() < 0.3:
            pts = np.r_[pts, rng.uniform(-3, 3, (4, 2))]
        links = []
        for _ in range(int(rng.integers(1, 8))):
            a = np.r_[rng.uniform(-1, 1, 2), 0.5]
            b = a + (np.r_[rng.normal(0, 0.5, 2), 0.3] if rng.random() < 0.8 else rng.normal(0, 1e-10, 3))
            links.append(LinkState("l", a, b, 0.1, np.zeros(3), np.zeros(3)))
        expect = []
        for l in links:
            i = int(np.argmin(_point_segment_2d(pts, l.a[:2], l.b[:2])))
            if i not in expect:
                expect.append(i)
        assert _nearest_points(pts, np.array([l.a[:2] for l in links]), np.array([l.b[:2] for l in links])) == expect


def test_a_matrix_product_rounds_each_row_alike_over_any_two_rows_or_more():
    """What _behind_people and _nearest_points rely on to be exact: numpy's (K, 2) @ (2,) gives every
    row the same value over any set of two rows or more as over all of them (one row is the case the
    old code could also meet, and the new code then multiplies that one row, as it did)."""
    rng = np.random.default_rng(5)
    c = rng.normal(size=(3000, 2)) * rng.uniform(0.01, 5, (3000, 1))
    d = rng.normal(size=2)
    full = c @ d
    for k in list(range(2, 40)) + [63, 64, 65, 127, 128, 129, 700]:
        idx = np.sort(rng.choice(len(c), k, replace=False))
        assert np.array_equal(c[idx] @ d, full[idx])
        assert np.array_equal(c[5:5 + k] @ d, full[5:5 + k])


def test_the_written_out_segment_distances_are_geometrys_to_the_bit():
    """_line_segment_distances (sight lines against link axes, the lines' part fixed at construction)
    against geometry.paired_segment_distances: every clamping case, near-parallel pairs, crossing and
    touching segments, magnitudes from centimetres to tens of metres."""
    from safetyd.unseen_space import _line_segment_distances

    rng = np.random.default_rng(11)
    n = 20000
    p0 = rng.normal(0, 1, (n, 3)) * rng.choice([0.05, 1.0, 10.0], (n, 1))
    p1 = p0 + rng.normal(0, 1, (n, 3)) * rng.choice([0.01, 1.0, 5.0], (n, 1))
    q0 = rng.normal(0, 1, (n, 3)) * rng.choice([0.05, 1.0, 10.0], (n, 1))
    q1 = q0 + rng.normal(0, 1, (n, 3)) * rng.choice([0.01, 0.3, 2.0], (n, 1))
    par = rng.random(n) < 0.2                                 # (nearly) parallel
    q1[par] = q0[par] + (p1[par] - p0[par]) * rng.uniform(-2, 2, (int(par.sum()), 1)) \
        + rng.normal(0, 1e-9, (int(par.sum()), 3)) * (rng.random((int(par.sum()), 1)) < 0.5)
    cross = rng.random(n) < 0.1                               # through a point of the line
    m = p0[cross] + (p1[cross] - p0[cross]) * rng.uniform(0, 1, (int(cross.sum()), 1))
    q0[cross] = m - (q1[cross] - q0[cross]) * 0.5
    q1[cross] = 2 * m - q0[cross]
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = (d1 * d1).sum(-1), (d2 * d2).sum(-1), (d2 * r).sum(-1)
    ok = (a > 1e-12) & (e > 1e-12)
    expect = paired_segment_distances(p0, p1, q0, q1)
    got = _line_segment_distances(d1.T, a, r.T, d2.T, e, f)
    assert ok.mean() > 0.99
    assert np.array_equal(got[ok], expect[ok])
