"""The ``detections`` fidelity: perception outputs made from ground truth.

At every frame time of every camera the true people are turned into
``safetyd.types.Blob``s as a working perception stage would report them:

- azimuth: of the person's axis in the camera frame (at the camera's height);
  incidence_top: of the head top; incidence_bottom: of the feet, clipped to
  the lens's field of view; area, bbox and centroid from the projected body;
  pattern_id = 100 * (camera index + 1) + person index + 1 (stable);
  half_width: asin(r / rho) of the body's radius r at horizontal range rho
  + N(0, (WIDTH_SIGMA_PX / r_px)^2), r_px the image radius at the blob's
  middle incidence (the pixel pipeline measures it within a few per cent:
  median 1.01-1.03 x, 95th percentile 1.02-1.12 x on approach-front and
  crouching-behind-column); NaN for a person partly hidden, whose
  visible span would be narrower (a weaker bound, never a wrong one), from
  its own random stream (the other draws are those of before).
- noise: bearings + N(0, sigma^2) (sigma = DetectionNoise.bearing_sigma_deg),
  area x (1 + N(0, area_sigma_frac^2)); a visible person is missed with
  probability miss_probability.
- occlusion: 3 x 6 points on the body surface facing the camera are tested
  against the arm's true link capsules and the other people; a person with
  under 30 % of them visible is not reported.
- latency: the output of frame k is released at frame k + latency_frames.
- health: ready after startup_s of frames; after a sudden light change (the
  level moves by more than light_step_threshold, relative, between frames)
  ready=False, rebuilding=True for rebuild_s; blackout: dark=True,
  rebuilding, no blobs; noise: rebuilding, no blobs, until rebuild_s after
  the fault ends (what the pixel pipeline does: sensor noise of 12, 20 or 40
  grey levels makes a large share of the image change at once, which its
  illumination monitor takes for a light step, every frame; measured in
  tests/test_perception_noise_fault.py); dropout: no output at all; freeze:
  the last output before the freeze is repeated unchanged (same seq and
  stamp).

Seeded per camera and frame: the same spec gives the same outputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safetyd.types import Blob, CameraHealth, PerceptionOutput

from sim.ground_truth import segment_distances

VISIBLE_FRACTION_MIN = 0.3
WIDTH_SIGMA_PX = 0.7        # noise of a blob's half width, pixels at the blob's middle incidence
_SIDE_OFFSETS = np.array([-0.7, 0.0, 0.7])
_BODY_COLUMNS: dict = {}     # (height, n_h) -> (z of each body point, its column)


@dataclass
class _CameraState:
    index: int
    first_frame_t: float | None = None
    rebuild_until: float = -math.inf
    last_level: float | None = None
    last_output: PerceptionOutput | None = None
    pending: list = None


class _Lens:
    """Per camera, what the blob sampling needs, computed once (the same values
    as FisheyeCamera.bearing_base / bearing_to_pixel, which invert X_BC and
    stack arrays on every call)."""

    def __init__(self, cam):
        self.cam = cam
        X_CB = cam.X_CB
        self.R_T, self.t = X_CB[:3, :3].T, X_CB[:3, 3]
        self.position_B = cam.position_B
        self.max_incidence = cam.max_incidence
        self._r_scale = 2.0 * cam.radius_px
        self._cx, self._cy = float(cam.cx), float(cam.cy)

    def bearing_base(self, p_B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(theta, alpha) of base-frame points (..., 3).  The (N, 3) @ (3, 3)
        product gives the same values for any N >= 2 (one matrix-matrix
        kernel); a single row, (1, 3), is a vector-matrix product that rounds
        differently: ``bearing_each`` keeps that one's values."""
        return self.cam.ray_to_bearing(p_B @ self.R_T + self.t)

    def bearing_each(self, p_B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(theta (N,), alpha (N,)) of points (N, 3), each as ``bearing_base``
        of that point alone ((1, 3)): a stacked (N, 1, 3) product runs the
        vector-matrix kernel once per point."""
        theta, alpha = self.cam.ray_to_bearing(p_B[:, None, :] @ self.R_T + self.t)
        return theta[:, 0], alpha[:, 0]

    def pixel(self, theta: float, alpha: float) -> tuple[float, float]:
        # 2 R alpha / pi, then (cx + r cos theta, cy + r sin theta): in floats, the same operations
        r = float(self._r_scale * alpha / math.pi)
        return self._cx + r * math.cos(theta), self._cy + r * math.sin(theta)


@dataclass
class _Sight:
    """One camera's view of the people in the room at one instant (index n:
    the n-th person in the room):

    vis[n]: the fraction of the 18 body points in the field of view with a
        clear sight line (not inside an arm link or another person);
    top_hidden[n]: the sight line to the head top passes through an arm link;
    alpha (n, 18), clear_of_arm (n, 18): the points' incidences, and in view
        with a sight line clear of the arm;
    theta, a_axis (3 n,): bearing and incidence of the axis at the camera's
        height, the head top and the feet, per person;
    whole[n]: none of the body points in the field of view is hidden (by an
        arm link or another person): the blob spans the body's full width.
    """

    vis: list
    top_hidden: np.ndarray
    alpha: np.ndarray
    clear_of_arm: np.ndarray
    theta: np.ndarray
    a_axis: np.ndarray
    whole: np.ndarray | None = None

    def top_seen(self, n: int) -> float | None:
        """None when the head top is in the open; else the incidence of the
        highest body point this camera sees past the arm (what the pixel
        pipeline's blob then starts at: its top cut by the arm's mask)."""
        if not self.top_hidden[n]:
            return None
        seen = self.clear_of_arm[n]
        return float(self.alpha[n][seen].min()) if seen.any() else None

    def bearings(self, n: int) -> tuple:
        """(theta of the axis, incidence of the head top, incidence of the feet) of person n."""
        return self.theta[3 * n], float(self.a_axis[3 * n + 1]), self.a_axis[3 * n + 2]


def _wrap(a: float) -> float:
    """geometry.wrap_angle for one angle (the same floor-mod, without the array round trip)."""
    w = (float(a) + math.pi) % (2.0 * math.pi) - math.pi
    return math.pi if w == -math.pi else w


class SimDetections:
    """Implements ``safetyd.hardware.DetectionSource`` for a World."""

    def __init__(self, world):
        self.world = world
        self.noise = world.spec.detection_noise
        self.camera_names = world.camera_names
        self._state = {n: _CameraState(i, pending=[]) for i, n in enumerate(world.camera_names)}
        self._lens = {n: _Lens(world.cameras[n]) for n in world.camera_names}
        self._ready: list[PerceptionOutput] = []
        world.add_frame_listener(self._on_frame)

    def read_perception(self) -> list[PerceptionOutput]:
        out, self._ready = self._ready, []
        return out

    # ------------------------------------------------------------------
    def _on_frame(self, k: int, stamp: float) -> None:
        w = self.world
        level = w.light_level()
        outs: dict[str, PerceptionOutput | None] = {}
        looking = []                      # (name, state, health) of the cameras that report blobs now
        for name in self.camera_names:
            st = self._state[name]
            kinds = w.faults.camera_faults(name, w.t)
            if "dropout" in kinds:
                outs[name] = None
            elif "freeze" in kinds and st.last_output is not None:
                outs[name] = st.last_output
            else:
                dark = "blackout" in kinds or level <= 0.02
                health = self._health(name, st, k, stamp, level, dark, noisy="noise" in kinds)
                if dark or not health.ready:
                    outs[name] = st.last_output = PerceptionOutput(health=health, blobs=())
                else:
                    looking.append((name, st, health))
        if looking:
            occ = self._occluders(w.ground_truth())
            sights = self._sights([self._lens[name] for name, _, _ in looking], occ) if occ[0] else None
            for j, (name, st, health) in enumerate(looking):
                out = self._output(name, st, k, stamp, health, occ[0], None if sights is None else sights[j])
                outs[name] = st.last_output = out
        for name in self.camera_names:
            st, out = self._state[name], outs[name]
            if out is not None:
                st.pending.append((k + int(self.noise.latency_frames), out))
            still = []
            for release, o in st.pending:
                if release <= k:
                    self._ready.append(o)
                else:
                    still.append((release, o))
            st.pending = still

    @staticmethod
    def _occluders(truth):
        """(people in the room [(index, PersonTruth)], arm (a (L, 3), b (L, 3), r (L,)),
        people (a (N, 3), b (N, 3), r (N,))) of this instant."""
        people = [(i, p) for i, p in enumerate(truth.people) if p.in_room]
        arm = (np.array([l.a for l in truth.links], dtype=float).reshape(-1, 3),
               np.array([l.b for l in truth.links], dtype=float).reshape(-1, 3),
               np.array([l.radius for l in truth.links], dtype=float))
        ppl = (np.array([q.a for _, q in people], dtype=float).reshape(-1, 3),
               np.array([q.b for _, q in people], dtype=float).reshape(-1, 3),
               np.array([q.radius_m for _, q in people], dtype=float))
        return people, arm, ppl

    def _health(self, name: str, st: _CameraState, k: int, stamp: float, level: float, dark: bool,
                noisy: bool = False) -> CameraHealth:
        nz = self.noise
        if st.first_frame_t is None:
            st.first_frame_t = stamp
        if st.last_level is not None:
            ref = max(st.last_level, level, 1e-3)
            if abs(level - st.last_level) / ref > nz.light_step_threshold:
                st.rebuild_until = stamp + nz.rebuild_s
        st.last_level = 0.0 if dark else level
        if dark or noisy:
            st.rebuild_until = max(st.rebuild_until, stamp + nz.rebuild_s)
        started = stamp - st.first_frame_t >= nz.startup_s
        rebuilding = stamp < st.rebuild_until
        return CameraHealth(camera=name, stamp=stamp, seq=k, ready=started and not rebuilding,
                            rebuilding=started and rebuilding, frozen=False, dark=dark)

    def _output(self, name, st, k, stamp, health, people, sight) -> PerceptionOutput:
        """The blobs of a ready camera: per person in the room (in order) a miss
        draw and the noise, then the blob if enough of it is visible."""
        nz = self.noise
        rng = np.random.default_rng([int(self.world.spec.seed), 0xDE7, st.index, int(k)])
        rng_w = np.random.default_rng([int(self.world.spec.seed), 0x51D, st.index, int(k)])
        sigma = math.radians(nz.bearing_sigma_deg)
        p_miss = nz.miss_probability
        lens = self._lens[name]
        blobs = []
        for n, (i, person) in enumerate(people):
            vis = sight.vis[n]
            u_miss = rng.random()
            n_bear = rng.standard_normal(3)
            n_area = rng.standard_normal()
            n_width = rng_w.standard_normal()
            if vis < VISIBLE_FRACTION_MIN or u_miss < p_miss:
                continue
            blob = self._blob(name, lens, person, stamp, 100 * (st.index + 1) + i + 1,
                              sigma * n_bear, n_area, vis, sight.top_seen(n), sight.bearings(n),
                              n_width if sight.whole is not None and sight.whole[n] else None)
            if blob is not None:
                blobs.append(blob)
        return PerceptionOutput(health=health, blobs=tuple(blobs))

    @staticmethod
    def body_points(positions: np.ndarray, people, n_h: int = 6) -> np.ndarray:
        """(C, N, 3 n_h, 3) points on the body surface of each person facing each
        camera (positions (C, 3), base frame): three columns (side offsets -0.7,
        0, 0.7 r), n_h heights each.  people: [PersonTruth] (N)."""
        xy = np.array([np.asarray(p.xy, float) for p in people])                      # (N, 2)
        r = np.array([float(p.radius_m) for p in people])[None, :, None]              # (1, N, 1)
        d = xy[None, :, :] - positions[:, None, :2]                                   # (C, N, 2)
        dist = np.hypot(d[..., 0], d[..., 1])[..., None]
        near = dist <= 1e-9
        toward = -d / np.where(near, 1.0, dist)
        if near.any():
            toward = np.where(near, np.array([1.0, 0.0]), toward)
        side = np.stack([-toward[..., 1], toward[..., 0]], axis=-1)
        base = (xy + toward * r * 0.7)[:, :, None, :] + (side * r)[:, :, None, :] * _SIDE_OFFSETS[:, None]
        pts = np.empty((len(positions), len(people), 3 * n_h, 3))                    # base: (C, N, 3, 2)
        for n, p in enumerate(people):
            key = (float(p.height_m), int(n_h))
            cols = _BODY_COLUMNS.get(key)
            if cols is None:       # per height: the point heights, three times, and the column of each point
                zs = np.linspace(0.1 * p.height_m, 0.97 * p.height_m, n_h)
                if len(_BODY_COLUMNS) > 64:
                    _BODY_COLUMNS.clear()
                cols = _BODY_COLUMNS[key] = (np.tile(zs, 3), np.repeat(np.arange(3), n_h))
            pts[:, n, :, :2] = base[:, n, cols[1]]
            pts[:, n, :, 2] = cols[0]
        return pts

    def _sights(self, lenses: list[_Lens], occ) -> list[_Sight]:
        """What each of ``lenses`` sees of the people in the room at this
        instant: one segment-distance pass for all cameras and people (each
        distance is computed element by element, so it is the value a pass per
        camera and person gives)."""
        people, (arm_a, arm_b, arm_r), (ppl_a, ppl_b, ppl_r) = occ
        C, n, L = len(lenses), len(people), len(arm_r)
        persons = [p for _, p in people]
        cams = np.array([lens.position_B for lens in lenses])                          # (C, 3)
        pts = self.body_points(cams, persons)                                          # (C, n, 18, 3)
        n_pts = pts.shape[2]
        alpha = np.array([lens.bearing_base(pts[j].reshape(-1, 3))[1] for j, lens in enumerate(lenses)])
        alpha = alpha.reshape(C, n, n_pts)
        in_view = alpha <= np.array([lens.max_incidence for lens in lenses])[:, None, None]
        # sight lines camera -> body points, then camera -> head tops, against the arm's links and
        # every person (a person's own column is ignored below)
        tops = np.array([[float(p.xy[0]), float(p.xy[1]), p.height_m] for p in persons])
        ends = np.concatenate([pts.reshape(-1, 3), np.tile(tops, (C, 1))])
        starts = np.concatenate([np.repeat(cams, n * n_pts, axis=0), np.repeat(cams, n, axis=0)])
        inside = segment_distances(starts, ends, np.concatenate([arm_a, ppl_a]), np.concatenate([arm_b, ppl_b])
                                   ) < np.concatenate([arm_r, ppl_r])[None, :]
        body = inside[:C * n * n_pts].reshape(C, n, n_pts, L + n)
        by_arm = body[..., :L].any(axis=-1)                                             # (C, n, 18)
        by_people = body[..., L:].copy()
        by_people[:, np.arange(n), :, np.arange(n)] = False                             # not by oneself
        seen = in_view & ~(by_arm | by_people.any(axis=-1))
        # float(np.mean(...)) of a person's 18 points: count / 18, one correctly rounded division
        counts = seen.sum(axis=-1).tolist()
        top_hidden = inside[C * n * n_pts:, :L].any(axis=-1).reshape(C, n)
        clear_of_arm = in_view & ~by_arm
        whole = (seen == in_view).all(axis=-1)                                          # (C, n)
        out = []
        for j, lens in enumerate(lenses):
            # the blob's three bearings per person: of the axis at the camera's height, the head top, the feet
            zc = float(lens.position_B[2])
            axis = np.array([[float(p.xy[0]), float(p.xy[1]), z] for p in persons for z in (zc, p.height_m, 0.0)])
            theta, a_axis = lens.bearing_each(axis)
            out.append(_Sight([c / n_pts for c in counts[j]], top_hidden[j], alpha[j], clear_of_arm[j],
                              theta, a_axis, whole[j]))
        return out

    def _blob(self, name, lens, person, stamp, pattern_id, n_bear, n_area, vis,
              top_seen: float | None, bearings: tuple[float, float, float],
              n_width: float | None = None) -> Blob | None:
        """bearings: (theta of the axis at the camera's height, incidence of the
        head top, incidence of the feet), noise-free; n_width: a standard
        normal draw for the half width's noise, None for a body partly
        hidden (no half width)."""
        cam = lens.cam
        x, y = float(person.xy[0]), float(person.xy[1])
        theta, a_top, a_bot = bearings
        max_inc = lens.max_incidence
        theta = _wrap(theta + n_bear[0])
        a_top = a_top if top_seen is None else max(a_top, top_seen)
        a_top = min(max(a_top + n_bear[1], 0.0), max_inc)
        a_bot = min(max(float(a_bot + n_bear[2]), 0.0), max_inc)
        if a_bot < a_top:
            a_top, a_bot = a_bot, a_top
        # projected size: radial extent x tangential width
        d_h = max(math.hypot(x - lens.position_B[0], y - lens.position_B[1]), person.radius_m)
        R = cam.radius_px
        radial_px = 2 * R / math.pi * (a_bot - a_top)
        a_mid = 0.5 * (a_top + a_bot)
        tangential_px = 2 * R / math.pi * a_mid * (2 * math.atan2(person.radius_m, d_h))
        area = max(1, int(round(radial_px * tangential_px * vis * max(0.2, 1 + self.noise.area_sigma_frac * n_area))))
        p_top = lens.pixel(theta, a_top)
        p_bot = lens.pixel(theta, a_bot)
        half_w = 0.5 * tangential_px
        x0 = int(math.floor(min(p_top[0], p_bot[0]) - half_w))
        y0 = int(math.floor(min(p_top[1], p_bot[1]) - half_w))
        x1 = int(math.ceil(max(p_top[0], p_bot[0]) + half_w))
        y1 = int(math.ceil(max(p_top[1], p_bot[1]) + half_w))
        cen = lens.pixel(theta, a_mid)
        conf = 0.9 * (0.5 + 0.5 * vis)
        half_width = math.nan
        if n_width is not None:
            r_px = max(2 * R / math.pi * a_mid, 1.0)
            half_width = max(math.asin(min(person.radius_m / d_h, 1.0)) + WIDTH_SIGMA_PX / r_px * n_width, 0.0)
        return Blob(name, stamp, theta, a_top, a_bot, area, (x0, y0, x1 - x0, y1 - y0),
                    cen, pattern_id, float(conf), top_occluded=top_seen is not None, half_width=half_width)
