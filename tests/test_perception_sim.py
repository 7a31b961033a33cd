"""Perception evidence on frames rendered by sim/ (the issue's numbers),
scored against the simulator's person masks.

Each scene (tests/perception_scenes.py) is rendered and run through one
CameraPerception once per module; the tests read the recorded run.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import cv2
import numpy as np
import pytest

pytest.importorskip("pybullet")

import perception_scenes as ps  # noqa: E402

from safetyd.camera.fisheye import FisheyeCamera  # noqa: E402
from safetyd.perception import CameraPerception  # noqa: E402


@dataclass
class Run:
    scene: ps.Scene
    outputs: list = field(default_factory=list)
    f: list = field(default_factory=list)              # per-frame F-measure
    counts: list = field(default_factory=list)         # per-frame (tp, fp, fn)
    light_changes: list = field(default_factory=list)  # cumulative count after each frame

    def ready_frame(self) -> int:
        return next(k for k, o in enumerate(self.outputs) if o.health.ready)

    def pooled_f(self, frames) -> float:
        tp, fp, fn = np.sum([self.counts[k] for k in frames], axis=0)
        return 2 * tp / max(2 * tp + fp + fn, 1)

    def steps(self) -> list[int]:
        L = self.scene.light
        return [k for k in range(1, len(L)) if abs(L[k] - L[k - 1]) > 0.2]


@functools.lru_cache(maxsize=None)
def run(name: str) -> Run:
    scene = ps.render_scene(name)
    P = CameraPerception(FisheyeCamera.from_config(scene.camera_config), scene.perception_config)
    r = Run(scene)
    for frame, truth, links in zip(scene.frames, scene.masks, scene.links):
        r.outputs.append(P.process(frame, links))
        pred = P.last_foreground
        tp = np.count_nonzero(pred & truth)
        fp = np.count_nonzero(pred & ~truth)
        fn = np.count_nonzero(~pred & truth)
        r.counts.append((tp, fp, fn))
        r.f.append(2 * tp / (2 * tp + fp + fn) if tp + fp + fn else 1.0)
        r.light_changes.append(P.light_changes)
    return r


def blob_is_a_person(blob, truth: np.ndarray, share: float = 0.3) -> bool:
    x, y, w, h = blob.bbox_px
    return np.count_nonzero(truth[y:y + h, x:x + w]) >= share * blob.area_px


# --------------------------------------------------------------------------
def test_steady_light_two_people_and_the_arm_sweeping_f_at_least_085():
    r = run("steady")
    k0 = r.ready_frame()
    assert k0 <= 50
    assert r.pooled_f(range(k0 + 1, len(r.scene))) >= 0.85


def test_light_switch_off_and_on_is_detected_within_two_frames():
    r = run("light")
    steps = r.steps()
    assert len(steps) == 2
    for i, s in enumerate(steps):
        detected = next(k for k in range(len(r.light_changes)) if r.light_changes[k] >= i + 1)
        assert 0 <= detected - s <= 2
        assert not r.outputs[detected].health.ready and r.outputs[detected].health.rebuilding


def test_after_a_light_switch_f_is_back_above_080_within_15_frames():
    r = run("light")
    for s in r.steps():
        assert r.f[s + 15] >= 0.80
        assert r.pooled_f(range(s + 15, s + 40)) >= 0.80
        assert r.outputs[s + 15].health.ready


def test_fifteen_frames_after_a_light_switch_every_detection_is_a_person():
    r = run("light")
    steps = r.steps() + [len(r.scene)]
    checked = 0
    for s, nxt in zip(steps[:-1], steps[1:]):
        for k in range(s + 15, nxt):
            for b in r.outputs[k].blobs:
                assert blob_is_a_person(b, r.scene.masks[k]), (k, b)
                checked += 1
    assert checked > 100


def test_a_person_walking_in_is_not_an_illumination_change():
    r = run("light")
    assert r.light_changes[-1] == 2                      # only the two switches
    entering = [k for k in range(160, len(r.scene)) if np.count_nonzero(r.scene.masks[k]) > 0]
    counts = [len([b for b in r.outputs[k].blobs if blob_is_a_person(b, r.scene.masks[k])]) for k in range(195, 215)]
    assert entering and min(counts) >= 2                 # the newcomer is detected, as a person
    assert all(r.outputs[k].health.ready for k in range(160, len(r.scene)))


def test_two_people_from_frame_zero_ready_and_f_080_within_100_frames():
    r = run("frame0")
    assert int(np.count_nonzero(r.scene.masks[0])) > 1000          # both in view at frame 0
    assert r.ready_frame() < 100
    assert r.pooled_f(range(r.ready_frame() + 10, 100)) >= 0.80
    assert min(r.f[85:100]) >= 0.80


def test_arm_sweeping_and_nobody_gives_no_detection_after_ready():
    r = run("arm_only")
    k0 = r.ready_frame()
    after = r.outputs[k0:]
    assert len(after) >= 300
    assert sum(len(o.blobs) for o in after) == 0
    assert all(o.health.ready for o in after)


def test_person_passing_behind_the_arm_keeps_its_pattern_id_every_pass():
    r = run("occlusion")
    visible = np.array([np.count_nonzero(m) for m in r.scene.masks]) > 1000
    k0 = r.ready_frame() + 1
    # the scripted passes: hidden stretches after ready, each at most 20 frames
    hidden, run_len = [], 0
    for k in range(k0, len(r.scene)):
        if not visible[k]:
            run_len += 1
        elif run_len:
            hidden.append(run_len)
            run_len = 0
    assert len(hidden) >= 2 and max(hidden) <= 20
    ids = set()
    for k in range(k0, len(r.scene)):
        if visible[k]:
            people = [b for b in r.outputs[k].blobs if blob_is_a_person(b, r.scene.masks[k])]
            assert people, k
            ids.add(max(people, key=lambda b: b.area_px).pattern_id)
    assert len(ids) == 1


def test_valid_pixels_written_in_boxes_equal_the_whole_image_subtraction():
    """``_valid`` is rewritten only inside the boxes of the last arm mask and
    unknown strip and of this frame's arm; a pipeline that subtracts the arm
    from the whole ROI every frame gives the same masks, model and outputs,
    on a scene with light switches (rebuilds widen the provisional strip)
    and the arm sweeping."""
    class WholeImage(CameraPerception):
        def _valid_pixels(self):
            return cv2.subtract(self.roi.mask, self.arm.mask, self._valid)

    scene = ps.render_scene("light")
    cam = FisheyeCamera.from_config(scene.camera_config)
    a, b = CameraPerception(cam, scene.perception_config), WholeImage(cam, scene.perception_config)
    with_strip = 0
    for frame, links in zip(scene.frames, scene.links):
        oa, ob = a.process(frame, links), b.process(frame, links)
        assert repr(oa) == repr(ob)
        assert np.array_equal(a._valid, b._valid) and np.array_equal(a._fg, b._fg)
        assert np.array_equal(a.model.mu, b.model.mu) and np.array_equal(a.model.lo, b.model.lo)
        with_strip += a._provisional_count > 0 and a.ready
    assert with_strip >= 20 and a.light_changes == 2


def test_a_blob_s_half_width_is_the_body_s_azimuth_span():
    # the outline's azimuth span against asin(r / rho) of the true body (the torso capsule, radius r),
    # for the blobs that are one person clear of the arm: within a few per cent (measured 2026-12-21:
    # 131 blobs, 5th / 50th / 95th percentile 1.003 / 1.047 / 1.094; the localiser's width bound has
    # r_max / r = 1.36 of headroom for these people)
    from sim.people import path_state
    r = run("steady")
    cam = FisheyeCamera.from_config(r.scene.camera_config)
    c = cam.position_B
    people = ps._humans("steady")
    ratios = []
    for k in range(r.ready_frame(), len(r.outputs)):
        t = r.scene.frames[k].stamp
        for b in r.outputs[k].blobs:
            if b.confidence < 1.0 or not np.isfinite(b.half_width):
                continue                     # cut by the arm's mask (or small): its span is not the body's
            best = None
            for h in people:
                xy, _ = path_state(h.path, t)
                th, _ = cam.bearing_base(np.array([[xy[0], xy[1], c[2]]]))
                d = abs((b.azimuth - th[0] + np.pi) % (2 * np.pi) - np.pi)
                if best is None or d < best[0]:
                    best = (d, np.hypot(xy[0] - c[0], xy[1] - c[1]), h.radius_m)
            if best[0] < np.radians(3.0):
                ratios.append(b.half_width / np.arcsin(best[2] / best[1]))
    ratios = np.array(ratios)
    assert len(ratios) > 100
    assert 0.97 < np.median(ratios) < 1.06
    assert np.percentile(ratios, 95) < 1.15 and np.percentile(ratios, 5) > 0.85
