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

from safetyd import geometry
from safetyd.types import Blob, CameraHealth, PerceptionOutput

from sim.ground_truth import segment_distances

VISIBLE_FRACTION_MIN = 0.3


@dataclass
class _CameraState:
    index: int
    first_frame_t: float | None = None
    rebuild_until: float = -math.inf
    last_level: float | None = None
    last_output: PerceptionOutput | None = None
    pending: list = None


class SimDetections:
    """Implements ``safetyd.hardware.DetectionSource`` for a World."""

    def __init__(self, world):
        self.world = world
        self.noise = world.spec.detection_noise
        self.camera_names = world.camera_names
        self._state = {n: _CameraState(i, pending=[]) for i, n in enumerate(world.camera_names)}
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
        for name in self.camera_names:
            st = self._state[name]
            kinds = w.faults.camera_faults(name, w.t)
            if "dropout" in kinds:
                out = None
            elif "freeze" in kinds and st.last_output is not None:
                out = st.last_output
            else:
                out = self._output(name, st, k, stamp, level, kinds, truth)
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

    def _output(self, name, st, k, stamp, level, kinds, truth) -> PerceptionOutput:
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
        arm_occ = [(l.a, l.b, l.radius) for l in truth.links]
        people = [(i, p) for i, p in enumerate(truth.people) if p.in_room]
        blobs = []
        for i, person in people:
            occ = arm_occ + [(q.a, q.b, q.radius_m) for j, q in people if j != i]
            vis = self.visible_fraction(cam, person, occ)
            u_miss = rng.random()
            n_bear = rng.standard_normal(3)
            n_area = rng.standard_normal()
            if vis < VISIBLE_FRACTION_MIN or u_miss < p_miss:
                continue
            blob = self._blob(name, cam, person, stamp, 100 * (st.index + 1) + i + 1,
                              sigma * n_bear, n_area, vis)
            if blob is not None:
                blobs.append(blob)
        return PerceptionOutput(health=health, blobs=tuple(blobs))

    # ------------------------------------------------------------------
    @staticmethod
    def body_points(cam, person, n_h: int = 6) -> np.ndarray:
        """(3 n_h, 3) points on the body surface facing the camera (base frame)."""
        c = cam.position_B
        xy = np.asarray(person.xy, float)
        d = xy - c[:2]
        dist = float(np.hypot(*d))
        toward = -d / dist if dist > 1e-9 else np.array([1.0, 0.0])
        side = np.array([-toward[1], toward[0]])
        r = person.radius_m
        zs = np.linspace(0.1 * person.height_m, 0.97 * person.height_m, n_h)
        pts = []
        for off in (-0.7, 0.0, 0.7):
            base = xy + toward * r * 0.7 + side * r * off
            for z in zs:
                pts.append([base[0], base[1], z])
        return np.array(pts)

    def visible_fraction(self, cam, person, occluders) -> float:
        """Fraction of body_points inside the lens's view and not hidden
        behind any occluder capsule (a, b, radius)."""
        pts = self.body_points(cam, person)
        _, alpha = cam.bearing_base(pts)
        in_view = alpha <= cam.max_incidence
        if not occluders:
            return float(np.mean(in_view))
        q0 = np.array([o[0] for o in occluders], dtype=float)
        q1 = np.array([o[1] for o in occluders], dtype=float)
        r = np.array([o[2] for o in occluders], dtype=float)
        c = np.broadcast_to(cam.position_B, pts.shape)
        # a sight line camera -> point is blocked where it passes inside an occluder capsule
        blocked = np.any(segment_distances(c, pts, q0, q1) < r[None, :], axis=1)
        return float(np.mean(in_view & ~blocked))

    def _blob(self, name, cam, person, stamp, pattern_id, n_bear, n_area, vis) -> Blob | None:
        x, y = float(person.xy[0]), float(person.xy[1])
        zc = float(cam.position_B[2])
        axis_mid = np.array([[x, y, zc]])
        theta, _ = cam.bearing_base(axis_mid)
        _, a_top = cam.bearing_base(np.array([[x, y, person.height_m]]))
        _, a_bot = cam.bearing_base(np.array([[x, y, 0.0]]))
        theta = float(geometry.wrap_angle(theta[0] + n_bear[0]))
        a_top = float(np.clip(a_top[0] + n_bear[1], 0.0, cam.max_incidence))
        a_bot = float(np.clip(a_bot[0] + n_bear[2], 0.0, cam.max_incidence))
        if a_bot < a_top:
            a_top, a_bot = a_bot, a_top
        # projected size: radial extent x tangential width
        d_h = max(math.hypot(x - cam.position_B[0], y - cam.position_B[1]), person.radius_m)
        R = cam.radius_px
        radial_px = 2 * R / math.pi * (a_bot - a_top)
        a_mid = 0.5 * (a_top + a_bot)
        tangential_px = 2 * R / math.pi * a_mid * (2 * math.atan2(person.radius_m, d_h))
        area = max(1, int(round(radial_px * tangential_px * vis * max(0.2, 1 + self.noise.area_sigma_frac * n_area))))
        p_top = cam.bearing_to_pixel(theta, a_top)
        p_bot = cam.bearing_to_pixel(theta, a_bot)
        half_w = 0.5 * tangential_px
        x0 = int(math.floor(min(p_top[0], p_bot[0]) - half_w))
        y0 = int(math.floor(min(p_top[1], p_bot[1]) - half_w))
        x1 = int(math.ceil(max(p_top[0], p_bot[0]) + half_w))
        y1 = int(math.ceil(max(p_top[1], p_bot[1]) + half_w))
        cen = cam.bearing_to_pixel(theta, a_mid)
        conf = 0.9 * (0.5 + 0.5 * vis)
        return Blob(name, stamp, theta, a_top, a_bot, area, (x0, y0, x1 - x0, y1 - y0),
                    (float(cen[0]), float(cen[1])), pattern_id, float(conf))
