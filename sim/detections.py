"""The ``detections`` fidelity: perception outputs made from ground truth.

At every frame time of every camera the true people are turned into
``safetyd.types.Blob``s as a working perception stage would report them:

- azimuth: of the person's axis in the camera frame (at the camera's height);
  incidence_top: of the head top; incidence_bottom: of the feet, clipped to
  the lens's field of view; area, bbox and centroid from the projected body;
  pattern_id = 100 * (camera index + 1) + person index + 1 (stable).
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

    def bearing_base(self, p_B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.cam.ray_to_bearing(p_B @ self.R_T + self.t)

    def pixel(self, theta: float, alpha: float) -> tuple[float, float]:
        cam = self.cam
        r = 2.0 * cam.radius_px * np.asarray(alpha, dtype=float) / math.pi
        return float(cam.cx + r * np.cos(theta)), float(cam.cy + r * np.sin(theta))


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
        truth = w.ground_truth()
        occ = None
        for name in self.camera_names:
            st = self._state[name]
            kinds = w.faults.camera_faults(name, w.t)
            if "dropout" in kinds:
                out = None
            elif "freeze" in kinds and st.last_output is not None:
                out = st.last_output
            else:
                if occ is None:
                    occ = self._occluders(truth)
                out = self._output(name, st, k, stamp, level, kinds, truth, occ)
                st.last_output = out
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

    def _output(self, name, st, k, stamp, level, kinds, truth, occ=None) -> PerceptionOutput:
        w = self.world
        nz = self.noise
        dark = "blackout" in kinds or level <= 0.02
        health = self._health(name, st, k, stamp, level, dark, noisy="noise" in kinds)
        if dark or not health.ready:
            return PerceptionOutput(health=health, blobs=())
        rng = np.random.default_rng([int(w.spec.seed), 0xDE7, st.index, int(k)])
        sigma = math.radians(nz.bearing_sigma_deg)
        p_miss = nz.miss_probability
        cam = w.cameras[name]
        lens = self._lens[name]
        people, (arm_a, arm_b, arm_r), (ppl_a, ppl_b, ppl_r) = occ if occ is not None else self._occluders(truth)
        blobs = []
        for n, (i, person) in enumerate(people):
            # occluders: the arm's links, then the other people in the room (in order)
            others = [m for m in range(len(people)) if m != n]
            q0 = np.concatenate([arm_a, ppl_a[others]])
            q1 = np.concatenate([arm_b, ppl_b[others]])
            r = np.concatenate([arm_r, ppl_r[others]])
            vis = self._visible(lens, person, q0, q1, r)
            u_miss = rng.random()
            n_bear = rng.standard_normal(3)
            n_area = rng.standard_normal()
            if vis < VISIBLE_FRACTION_MIN or u_miss < p_miss:
                continue
            blob = self._blob(name, lens, person, stamp, 100 * (st.index + 1) + i + 1,
                              sigma * n_bear, n_area, vis, self._top_seen(lens, person, arm_a, arm_b, arm_r))
            if blob is not None:
                blobs.append(blob)
        return PerceptionOutput(health=health, blobs=tuple(blobs))

    # ------------------------------------------------------------------
    @staticmethod
    def body_points(cam, person, n_h: int = 6) -> np.ndarray:
        """(3 n_h, 3) points on the body surface facing the camera (base frame):
        three columns (side offsets -0.7, 0, 0.7 r), n_h heights each."""
        c = cam.position_B
        xy = np.asarray(person.xy, float)
        d = xy - c[:2]
        dist = float(np.hypot(*d))
        toward = -d / dist if dist > 1e-9 else np.array([1.0, 0.0])
        side = np.array([-toward[1], toward[0]])
        r = person.radius_m
        key = (float(person.height_m), int(n_h))
        cols = _BODY_COLUMNS.get(key)
        if cols is None:           # per height: the point heights, three times, and the column of each point
            zs = np.linspace(0.1 * person.height_m, 0.97 * person.height_m, n_h)
            if len(_BODY_COLUMNS) > 64:
                _BODY_COLUMNS.clear()
            cols = _BODY_COLUMNS[key] = (np.tile(zs, 3), np.repeat(np.arange(3), n_h))
        base = (xy + toward * r * 0.7)[None, :] + (side * r)[None, :] * _SIDE_OFFSETS[:, None]    # (3, 2)
        pts = np.empty((3 * n_h, 3))
        pts[:, :2] = base[cols[1]]
        pts[:, 2] = cols[0]
        return pts

    def _visible(self, lens: _Lens, person, q0, q1, r) -> float:
        pts = self.body_points(lens, person)
        _, alpha = lens.bearing_base(pts)
        in_view = alpha <= lens.max_incidence
        if len(r) == 0:
            return float(np.mean(in_view))
        c = np.broadcast_to(lens.position_B, pts.shape)
        # a sight line camera -> point is blocked where it passes inside an occluder capsule
        blocked = np.any(segment_distances(c, pts, q0, q1) < r[None, :], axis=1)
        return float(np.mean(in_view & ~blocked))

    def _top_seen(self, lens: _Lens, person, a, b, r) -> float | None:
        """None when the head top is in the open; else the incidence of the
        highest body point this camera sees past the arm (what the pixel
        pipeline's blob then starts at: its top cut by the arm's mask)."""
        if len(r) == 0:
            return None
        c = lens.position_B[None, :]
        top = np.array([[float(person.xy[0]), float(person.xy[1]), person.height_m]])
        if not np.any(segment_distances(c, top, a, b) < r[None, :]):
            return None
        pts = self.body_points(lens, person)
        _, alpha = lens.bearing_base(pts)
        seen = (alpha <= lens.max_incidence) & ~np.any(
            segment_distances(np.broadcast_to(c, pts.shape), pts, a, b) < r[None, :], axis=1)
        return float(alpha[seen].min()) if seen.any() else None

    def _blob(self, name, lens, person, stamp, pattern_id, n_bear, n_area, vis,
              top_seen: float | None = None) -> Blob | None:
        cam = lens.cam
        x, y = float(person.xy[0]), float(person.xy[1])
        zc = float(lens.position_B[2])
        theta, _ = lens.bearing_base(np.array([[x, y, zc]]))
        _, a_top = lens.bearing_base(np.array([[x, y, person.height_m]]))
        _, a_bot = lens.bearing_base(np.array([[x, y, 0.0]]))
        max_inc = lens.max_incidence
        theta = _wrap(theta[0] + n_bear[0])
        a_top = float(a_top[0]) if top_seen is None else max(float(a_top[0]), top_seen)
        a_top = min(max(a_top + n_bear[1], 0.0), max_inc)
        a_bot = min(max(float(a_bot[0] + n_bear[2]), 0.0), max_inc)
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
        return Blob(name, stamp, theta, a_top, a_bot, area, (x0, y0, x1 - x0, y1 - y0),
                    cen, pattern_id, float(conf), top_occluded=top_seen is not None)
