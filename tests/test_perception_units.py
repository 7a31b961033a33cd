"""Perception units on synthetic frames (no simulator): the model, the
initial window, the floor, illumination changes, relighting, the ROI, the arm
mask, components, health flags and the bearings of a blob."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from safetyd.arm_model import ArmModel
from safetyd.camera.fisheye import FisheyeCamera
from safetyd.config import PerceptionConfig
from safetyd.geometry import pose_rpy
from safetyd.perception import CameraPerception
from safetyd.perception.background import GaussianBackground
from safetyd.perception.egomotion import ArmMask
from safetyd.perception.foreground import extract_blobs, union_box
from safetyd.perception.illumination import relight
from safetyd.perception.initial import MedianInitialiser, median_network
from safetyd.perception.roi import Roi
from safetyd.perception.pipeline import CROWD_QUIET_FRAMES
from safetyd.types import Frame

CFG = PerceptionConfig()


def camera(x: float = 0.35) -> FisheyeCamera:
    return FisheyeCamera("front", 640, 480, 320.0, 240.0, 235.0, math.radians(185.0),
                         pose_rpy([x, 0.0, 0.45], [0.0, 0.0, 0.0]))


class Synth:
    """Synthetic fisheye frames: a smooth random background in the lens
    circle, Gaussian noise, people as radial strokes of flat colour."""

    def __init__(self, cam: FisheyeCamera, seed: int = 0, noise: float = 2.0):
        self.cam = cam
        self.rng = np.random.default_rng(seed)
        tex = self.rng.integers(50, 200, size=(480, 640, 3)).astype(np.uint8)
        bg = cv2.GaussianBlur(tex, (0, 0), 2.0)
        self.circle = cam.circle_mask()
        bg[~self.circle] = 0
        self.bg = bg.astype(np.int16)
        # a bank of pre-drawn noise images, picked in turn (drawing noise is the slow part)
        self.noise = [np.rint(self.rng.normal(0.0, noise, bg.shape)).astype(np.int16) for _ in range(7)]
        self.seq = 0

    def stroke(self, theta: float, a_top: float, a_bot: float, half_width: float) -> np.ndarray:
        """(N, 2) int32 polygon of a person seen at azimuth theta."""
        a = np.linspace(a_top, a_bot, 12)
        left = self.cam.bearing_to_pixel(np.full_like(a, theta - half_width), a)
        right = self.cam.bearing_to_pixel(np.full_like(a, theta + half_width), a[::-1])
        return np.rint(np.concatenate([left, right])).astype(np.int32)

    def frame(self, people=(), gain: float = 1.0) -> tuple[Frame, np.ndarray]:
        """people: [(theta, a_top, a_bot, half_width, bgr)].  Returns the
        frame and the true person mask (H, W) bool.  Light: n = 6 + (n0 - 6) gain."""
        img = self.bg.copy()
        truth = np.zeros((480, 640), np.uint8)
        for theta, a_top, a_bot, hw, bgr in people:
            poly = self.stroke(theta, a_top, a_bot, hw)
            cv2.fillPoly(img, [poly], bgr)
            cv2.fillPoly(truth, [poly], 1)
        if gain != 1.0:
            img = np.rint(6.0 + (img - 6.0) * gain).astype(np.int16)
        img += self.noise[self.seq % len(self.noise)]
        out = np.clip(img, 0, 255).astype(np.uint8)
        out[~self.circle] = 0
        self.seq += 1
        return Frame("front", self.seq, self.seq / 15.0, out), (truth > 0) & self.circle


def f1(pred, truth) -> float:
    tp = np.count_nonzero(pred & truth)
    return 2 * tp / max(2 * tp + np.count_nonzero(pred & ~truth) + np.count_nonzero(~pred & truth), 1)


RED, BLUE = (40, 40, 200), (200, 80, 40)


def walker(k: int, theta0: float = -1.0, rate: float = 0.03, colour=RED):
    return (theta0 + rate * k, math.radians(60), math.radians(92), math.radians(4), colour)


def warm(P: CameraPerception, s: Synth, people_at) -> int:
    """Feed frames until the model is ready; returns the frame count."""
    k = 0
    while not P.ready:
        f, _ = s.frame(people_at(k))
        P.process(f, [])
        k += 1
        assert k < 200
    return k


# --------------------------------------------------------------------------
def test_median_network_is_the_elementwise_lower_median():
    rng = np.random.default_rng(4)
    for n in (2, 4, 8, 16):
        xs = [rng.integers(0, 256, size=(7, 9, 3), dtype=np.uint8) for _ in range(n)]
        ref = np.sort(np.stack(xs), axis=0)[(n - 1) // 2]
        assert np.array_equal(median_network([x.copy() for x in xs]), ref)


def _initial_model(sample, shape=(72, 96), seed=7, arm=lambda k: None, arrivals=False):
    """The median model of 16 samples ``sample(k, bg)`` (int16 images) of a
    smooth background with noise 2, before and after ``heal_trails`` (and,
    with ``arrivals``, ``heal_arrivals`` after it: CameraPerception's order);
    ``arm(k)``: the arm's (rows, cols) in sample k, or None.  Returns
    (bg, median, healed, pixels changed by the last heal, k sigma)."""
    rng = np.random.default_rng(seed)
    bg = cv2.GaussianBlur(rng.integers(60, 200, size=shape + (3,)).astype(np.uint8), (0, 0), 6.0).astype(np.int16)
    init = MedianInitialiser(shape, 16, 1)
    everywhere = np.full(shape, 255, np.uint8)
    for k in range(16):
        img = np.clip(sample(k, bg.copy()) + rng.normal(0.0, 2.0, bg.shape), 0, 255).astype(np.uint8)
        not_arm = everywhere.copy()
        if arm(k) is not None:
            not_arm[arm(k)] = 0
        init.add(img, not_arm, everywhere)
    median, sigma_n = init.result()
    thr = CFG.k_sigma * max(sigma_n, CFG.sigma_floor)
    healed = median.copy()
    n = init.heal_trails(healed, thr, np.zeros(shape, np.uint8))
    if arrivals:
        n = init.heal_arrivals(healed, thr, np.zeros(shape, np.uint8))
    return bg, median, healed, n, thr


_TRAIL = (slice(20, 44), slice(30, 50))


def _passer_by(k, img):
    """Someone covers the trail in samples 3-11 (9 of 16), their shading changing as they walk."""
    if 3 <= k <= 11:
        img[_TRAIL] = np.array([40, 40, 120]) + 10 * (k - 3)
    return img


def test_a_passer_by_who_covered_half_the_window_leaves_no_trail():
    bg, median, healed, n, thr = _initial_model(_passer_by)
    off = lambda m: np.abs(m.astype(int) - bg).max(axis=2)
    assert (off(median)[_TRAIL] > thr).all()                 # the median alone: the whole trail is a ghost
    assert (off(healed)[_TRAIL] <= thr).all()                # healed: the background, within k sigma
    changed = (healed != median).any(axis=2)
    trail = np.zeros(changed.shape, bool)
    trail[_TRAIL] = True
    assert n == np.count_nonzero(changed) and not (changed & ~trail).any()


def test_a_person_who_arrives_next_to_a_trail_and_stays_is_not_learned():
    """The same trail, and next to it someone who arrives and stands still for
    the last 8 samples: the last value of half the window, but not the first
    one and not a colour of the scene around.  Nothing is changed."""
    person = (40, 40, 160)

    def sample(k, img):
        img = _passer_by(k, img)
        if k >= 8:
            img[20:44, 50:64] = person
        return img
    bg, median, healed, n, thr = _initial_model(sample)
    assert n == 0 and np.array_equal(healed, median)
    assert (np.abs(healed[20:44, 50:64].astype(int) - person).max(axis=2) > thr).all()   # they are foreground


def test_a_trail_next_to_someone_standing_still_is_left_to_the_ghost_test():
    """The same trail with someone standing still next to it for the last 5
    samples (the median there is the background): healing the trail would
    split their blob when the frame level first judges whether it is an object
    (tests/data/startup-ghost.yaml's left camera), so it is left as it is;
    walking, they do not hold it back."""
    def sample(k, img, walking):
        img = _passer_by(k, img)
        if k >= 11:
            img[20:44, 50:64] = (40, 40, 160 + (12 * (k - 11) if walking else 0))
        return img
    _, median, healed, n, _ = _initial_model(lambda k, img: sample(k, img, False))
    assert n == 0 and np.array_equal(healed, median)
    _, median, healed, n, _ = _initial_model(lambda k, img: sample(k, img, True))
    assert n == 24 * 20


def _arrivals(sample, arm=lambda k: None):
    """``_initial_model`` with ``heal_arrivals``."""
    return _initial_model(sample, arm=arm, arrivals=True)


_SPOT = (slice(20, 44), slice(30, 50))


def test_someone_who_arrived_and_stood_through_most_of_the_window_is_not_in_the_model():
    """F12 (docs/campaign.md): someone walks in at sample 5 and stands until
    the end, 11 of 16 samples, so the median is them.  The first samples saw
    the background there, in colours the median has around the spot: the
    model takes those, and the person is foreground when the model is ready."""
    person = np.array([20, 20, 230])

    def sample(k, img):
        if k >= 5:
            img[_SPOT] = person
        return img
    bg, median, healed, n, thr = _arrivals(sample)
    off = lambda m, ref: np.abs(m.astype(int) - ref).max(axis=2)
    assert (off(median, person)[_SPOT] <= thr).all()          # the median alone: the person is the background
    assert n == 24 * 20 and (off(healed, bg)[_SPOT] <= thr).all()
    assert np.array_equal(healed[:20], median[:20]) and np.array_equal(healed[44:], median[44:])


def test_someone_at_the_window_start_who_left_is_not_put_back_into_the_model():
    """The mirror case: they stood on the spot in samples 0-4 and left; the
    median is the background and their colours are not the scene's: unchanged."""
    def sample(k, img):
        if k <= 4:
            img[_SPOT] = (20, 20, 230)
        return img
    bg, median, healed, n, thr = _arrivals(sample)
    assert n == 0 and np.array_equal(healed, median)
    assert (np.abs(median.astype(int) - bg).max(axis=2)[_SPOT] <= thr).all()


def test_the_arm_in_the_first_sample_is_not_taken_for_the_background():
    """The arm over the spot in samples 0-3 (the later ones keep the first
    one's value under it), a shade off the ceiling around it: the first value
    there is the arm's, not an earlier view of the background.  Unchanged."""
    def sample(k, img):
        if k <= 3:
            img[_SPOT] = img[_SPOT] + 14
        return img
    bg, median, healed, n, thr = _arrivals(sample, arm=lambda k: _SPOT if k <= 3 else None)
    assert 14 > thr and n == 0 and np.array_equal(healed, median)


def test_relit_model_needs_the_fine_texture_where_the_model_has_some():
    """A light change scales the ceiling's grid lines with the rest; a person
    over them (bright torso over the bright part, dark legs over the dark)
    correlates with the model only coarsely (tests/data/startup-ghost.yaml's
    left camera, absorbed as a ghost while standing next to the arm)."""
    from safetyd.perception.foreground import relit_model
    rng = np.random.default_rng(3)
    h, w = 80, 60
    model = np.zeros((h, w, 3), np.uint8)
    model[:40] = 200                                     # bright ceiling over a darker floor
    model[40:] = 110
    model[::8] //= 2                                     # grid lines
    model[:, ::8] //= 2
    blob = extract_blobs(np.full((h, w), 255, np.uint8), 10)[0]
    relit = np.clip(0.5 * model + rng.normal(0, 2.0, model.shape), 0, 255).astype(np.uint8)
    person = np.zeros_like(model)
    person[:40] = (60, 200, 210)                         # torso
    person[40:] = (40, 50, 50)                           # legs
    person = np.clip(person + rng.normal(0, 2.0, person.shape), 0, 255).astype(np.uint8)
    coarse = lambda f: np.corrcoef(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY).ravel().astype(float),
                                   cv2.cvtColor(model, cv2.COLOR_BGR2GRAY).ravel().astype(float))[0, 1]
    assert coarse(person) > 0.6 and coarse(relit) > 0.6    # both pass the coarse test
    assert relit_model(relit, model, blob)
    assert not relit_model(person, model, blob)


def test_roi_is_the_lens_circle_and_optional_incidence_band():
    cam = camera()
    full = Roi.from_camera(cam)
    assert full.count == int(cam.circle_mask().sum())
    band = Roi.from_camera(cam, 30.0, 92.5)
    assert band.count < full.count
    cy, cx = int(cam.cy) - band.y0, int(cam.cx) - band.x0
    assert band.mask[cy, cx] == 0                                     # the centre is not processed
    alpha = band.incidence[band.mask > 0]
    assert alpha.min() >= math.radians(30.0) - 1e-6 and alpha.max() <= math.radians(92.5) + 1e-6


def test_pixels_outside_the_roi_never_become_foreground():
    cam = camera()
    cfg = CFG.model_copy(update={"roi_min_incidence_deg": 45.0})
    s = Synth(cam, seed=1)
    P = CameraPerception(cam, cfg)
    warm(P, s, lambda k: ())
    f, _ = s.frame()
    img = f.image.copy()
    img[:40, :60] = 255                                               # outside the circle
    cv2.circle(img, (320, 240), 40, (255, 255, 255), -1)              # inside 45 deg: outside the band
    out = P.process(Frame("front", 999, 99.0, img), [])
    assert not P.last_foreground.any()
    assert out.blobs == ()


def test_person_present_from_the_first_frame_leaves_no_ghost():
    cam = camera()
    s = Synth(cam, seed=2)
    P = CameraPerception(cam, CFG)
    n = warm(P, s, lambda k: [walker(k)])
    assert n <= 50
    fs = []
    for k in range(n, n + 20):
        f, truth = s.frame([walker(k)])
        out = P.process(f, [])
        fs.append(f1(P.last_foreground, truth))
        assert len(out.blobs) == 1
    assert min(fs) >= 0.9
    # the place the person walked through during the initial window is background
    start = s.stroke(*walker(0)[:4])
    m = np.zeros((480, 640), np.uint8)
    cv2.fillPoly(m, [start], 1)
    assert np.count_nonzero(P.last_foreground & (m > 0)) == 0


def test_running_average_from_the_first_frame_would_keep_the_ghost():
    """The trap the median avoids: seeded with frame 0 (person in it), a
    selectively updated model keeps the person's old place as foreground."""
    cam = camera()
    s = Synth(cam, seed=2)
    roi = Roi.from_camera(cam)
    G = GaussianBackground(roi.shape, CFG.k_sigma, CFG.learning_rate, CFG.sigma_floor)
    f0, _ = s.frame([walker(0)])
    G.reset(roi.crop(f0.image), CFG.sigma_floor)
    raw = np.zeros(roi.shape, np.uint8)
    for k in range(1, 80):
        f, truth = s.frame([walker(k)])
        crop = roi.crop(f.image)
        G.classify(crop, roi.mask, raw)
        G.update(crop, cv2.subtract(roi.mask, raw))
    start = np.zeros((480, 640), np.uint8)
    cv2.fillPoly(start, [s.stroke(*walker(0)[:4])], 1)
    ghost = np.count_nonzero(roi.to_full(raw, (480, 640)) & (start > 0) & ~truth)
    assert ghost > 0.5 * np.count_nonzero(start)


def test_variance_floor_keeps_sensor_noise_background():
    cam = camera()
    roi = Roi.from_camera(cam)
    rng = np.random.default_rng(3)
    base = cv2.GaussianBlur(rng.integers(60, 200, size=roi.shape + (3,)).astype(np.uint8), (0, 0), 2.0)
    bank = [np.clip(base + rng.normal(0, 1.5, base.shape) + 0.5, 0, 255).astype(np.uint8) for _ in range(13)]
    result = {}
    for floor in (CFG.sigma_floor, 0.05):
        G = GaussianBackground(roi.shape, CFG.k_sigma, 0.05, floor)
        G.reset(base, 2.0)
        raw = np.zeros(roi.shape, np.uint8)
        for k in range(300):
            crop = bank[k % len(bank)]
            G.classify(crop, roi.mask, raw)
            G.update(crop, cv2.subtract(roi.mask, raw))
        result[floor] = cv2.countNonZero(raw) / roi.count
        assert G.thr[roi.mask > 0].min() >= math.ceil(CFG.k_sigma * min(floor, 100)) - 1
    assert result[CFG.sigma_floor] < 1e-3
    assert result[0.05] > 10 * max(result[CFG.sigma_floor], 1e-4)


def test_selective_update_keeps_a_person_who_stops():
    cam = camera()
    s = Synth(cam, seed=5)
    P = CameraPerception(cam, CFG)
    n = warm(P, s, lambda k: [walker(k)])
    stop = n + 10
    areas = []
    for k in range(n, n + 150):
        f, truth = s.frame([walker(min(k, stop))])
        out = P.process(f, [])
        if k > stop + 5:
            areas.append(sum(b.area_px for b in out.blobs))
    assert len(areas) > 120 and min(areas) > 0.85 * np.count_nonzero(truth)


def test_light_switch_is_detected_and_the_model_rebuilt_with_people_in_view():
    cam = camera()
    s = Synth(cam, seed=6)
    P = CameraPerception(cam, CFG)
    n = warm(P, s, lambda k: [walker(k)])
    for k in range(n, n + 5):
        P.process(s.frame([walker(k)])[0], [])
    f, truth = s.frame([walker(n + 5)], gain=0.35)
    out = P.process(f, [])
    assert P.light_changes == 1 and out.health.rebuilding and not out.health.ready
    assert f1(P.last_foreground, truth) >= 0.85                       # usable in the very frame
    ready_at = None
    for k in range(n + 6, n + 30):
        f, truth = s.frame([walker(k)], gain=0.35)
        out = P.process(f, [])
        if out.health.ready and ready_at is None:
            ready_at = k - (n + 5)
    assert ready_at is not None and ready_at <= 10
    assert f1(P.last_foreground, truth) >= 0.9 and len(out.blobs) == 1


def test_a_person_walking_in_is_not_an_illumination_change():
    cam = camera()
    s = Synth(cam, seed=7)
    P = CameraPerception(cam, CFG)
    n = warm(P, s, lambda k: ())
    for k in range(40):                                  # walks in from the border, large and close
        a_top = math.radians(max(30.0, 88.0 - 2.0 * k))
        f, _ = s.frame([(0.5, a_top, math.radians(92), math.radians(12), BLUE)])
        out = P.process(f, [])
    assert P.light_changes == 0 and out.health.ready and len(out.blobs) == 1


COLOURS = [(40, 40, 200), (200, 80, 40), (40, 160, 60), (180, 40, 180), (30, 200, 200), (200, 200, 40),
           (90, 30, 30), (30, 90, 30)]


def crowd(k: int, n: int = 16):
    """n people walking in from all round the lens edge at once (frame 0:
    their heads at 88 deg incidence, 2 deg nearer a frame) until some are
    close (heads at 45 deg), then round the lens together: about 44 % of the
    lens circle, more than ``illumination_change_fraction``."""
    return [(-math.pi + (i + 0.5) * 2 * math.pi / n + 0.004 * k,
             math.radians(max(45 + 6 * (i % 3), 88 - 2 * k)), math.radians(92), math.radians(7),
             COLOURS[i % len(COLOURS)])
            for i in range(n)]


def crowd_in_view():
    """(camera, scene, perception) with the crowd walked in and the camera ready, at frame 60."""
    cam = camera()
    s = Synth(cam, seed=6)
    P = CameraPerception(cam, CFG)
    crowd_arrives(P, s)
    for k in range(25, 60):
        P.process(s.frame(crowd(k))[0], [])
    assert P.light_changes == 0 and P.ready
    return cam, s, P


def crowd_arrives(P: CameraPerception, s: Synth, frames: int = 25) -> None:
    """An empty room until the model is ready, then the crowd walks in."""
    warm(P, s, lambda k: ())
    for k in range(frames):
        P.process(s.frame(crowd(k))[0], [])


def test_a_crowd_all_around_the_lens_is_not_an_illumination_change():
    # the raw foreground covers more than illumination_change_fraction of the image in every sector,
    # which the whole-image test took for a light switch (bench/latency.py's 20 people: the cameras
    # rebuilt on half the frames, and the supervisor stopped, blind); the pixels that were background
    # in the last frame stay background, and the test judges those
    cam = camera()
    s = Synth(cam, seed=6)
    P = CameraPerception(cam, CFG)
    crowd_arrives(P, s)
    n = 25
    ready, counts, raw = 0, [], []
    for k in range(n, n + 60):
        f, truth = s.frame(crowd(k))
        out = P.process(f, [])
        ready += out.health.ready
        counts.append(len(out.blobs))
        raw.append(P.last_raw_fraction)
    assert min(raw) > CFG.illumination_change_fraction          # the old test's trigger, every frame
    assert P.light_changes == 0 and ready == 60
    assert counts == [16] * 60
    assert f1(P.last_foreground, truth) >= 0.95


def crowd_leaves(k: int, n: int = 16):
    """The crowd of ``crowd`` walking back out past the lens edge, k frames after it starts to."""
    out = [(th, a_top + math.radians(2 * k), a_bot, hw, c) for th, a_top, a_bot, hw, c in crowd(60, n)]
    return [p for p in out if p[1] < math.radians(92)]


@pytest.mark.parametrize("gain", [0.35, 1.6])
def test_a_light_switch_with_a_crowd_in_view_is_detected_and_the_camera_waits_for_the_crowd_to_thin(gain):
    # right after a light change the model's own errors are steady foreground too, so the crowd test is
    # not trusted then (campaign run c4-0025): the camera stays rebuilding, blind (the arm stopped), while
    # the crowd covers more than the settling share, and is ready soon after it thins
    cam, s, P = crowd_in_view()
    out = P.process(s.frame(crowd(60), gain=gain)[0], [])
    assert P.light_changes >= 1 and out.health.rebuilding
    for k in range(15):
        out = P.process(s.frame(crowd(60), gain=gain)[0], [])
        assert not out.health.ready
    ready_at = None
    for k in range(40):
        f, truth = s.frame(crowd_leaves(k), gain=gain)
        out = P.process(f, [])
        if out.health.ready and ready_at is None:
            ready_at = k
    assert ready_at is not None and ready_at <= 30
    assert out.health.ready and len(out.blobs) == 0 and np.count_nonzero(P.last_foreground) < 500


def test_a_lamp_on_one_side_of_the_room_with_a_crowd_in_view_is_a_light_change():
    # review finding: three sectors brighter by half, the crowd filling the rest; the median gain over
    # the sectors stayed 1 and the camera stayed ready with the lit side as one 73,000 px blob standing
    # in for seven people. Every sector but one must keep its light for a crowd.
    cam, s, P = crowd_in_view()
    yy, xx = np.mgrid[0:480, 0:640]
    lit = (np.arctan2(yy - cam.cy, xx - cam.cx) % (2 * math.pi)) < 0.75 * math.pi
    for k in range(60, 70):
        f, _ = s.frame(crowd(k))
        img = f.image.astype(np.float32)
        img[lit] = 6.0 + (img[lit] - 6.0) * 1.5
        out = P.process(Frame(f.camera, f.seq, f.stamp, np.clip(np.rint(img), 0, 255).astype(np.uint8)), [])
        if k == 60:
            assert P.light_changes == 1 and out.health.rebuilding


@pytest.mark.parametrize("quiet", [0, CROWD_QUIET_FRAMES])
def test_a_crowd_arriving_soon_after_a_light_change_is_taken_for_another_one(quiet):
    # for CROWD_QUIET_FRAMES after a rebuild the model's own errors are large steady foreground too
    # (c4-0025's deep ramp), so is_crowd is not trusted: a crowd walking in then rebuilds the model and
    # the camera waits, blind, for it to thin; once the model has been quiet that long it does not.
    # This pins the guard's window and its cost (quiet=0: blind, the arm stopped; a documented limit,
    # docs/perception.md), not its purpose: the ramp case is the pixel campaign's c4-0025
    cam = camera()
    s = Synth(cam, seed=6)
    P = CameraPerception(cam, CFG)
    warm(P, s, lambda k: ())
    P.process(s.frame((), gain=0.5)[0], [])
    assert P.light_changes == 1
    k = 0
    while not P.ready:
        P.process(s.frame((), gain=0.5)[0], [])
        k += 1
        assert k < 20
    for _ in range(max(quiet - k, 0)):
        P.process(s.frame((), gain=0.5)[0], [])
    for k in range(35):
        out = P.process(s.frame(crowd(k), gain=0.5)[0], [])
    if quiet:
        assert P.light_changes == 1 and out.health.ready and len(out.blobs) == 16
    else:
        assert P.light_changes >= 2 and not out.health.ready        # (rebuilt again while the crowd stays)


def test_a_crowd_that_arrived_at_the_end_of_the_initial_window_is_judged_on_the_first_ready_frame():
    # the first frame of a new model has no last frame: its own raw foreground stands in for the last
    # frame's (only the gains can judge then), so a crowd standing round the lens when the model becomes
    # ready is not a light change
    cam = camera()
    s = Synth(cam, seed=6)
    P = CameraPerception(cam, CFG)
    k = 0
    while not P.ready:
        P.process(s.frame(crowd(k - 18) if k >= 18 else ())[0], [])     # arrives over the last 28 frames
        k += 1
        assert k < 200
    raws = []
    for j in range(10):
        out = P.process(s.frame(crowd(k - 18 + j))[0], [])
        raws.append(P.last_raw_fraction)
    assert raws[0] > CFG.illumination_change_fraction           # the whole-image test fires on the first frame
    assert P.light_changes == 0 and out.health.ready and len(out.blobs) == 16


def test_the_last_frames_background_decides_a_crowd_from_light_noise_or_too_little_to_judge():
    cam = camera()
    P = CameraPerception(cam, CFG)
    mon, roi, kernel = P.illumination, P.roi.mask, P._dilate
    rng = np.random.default_rng(5)
    mu = rng.uniform(60, 200, roi.shape + (3,)).astype(np.float32)
    crop = np.rint(mu).astype(np.uint8)
    half = np.zeros_like(roi)
    half[:, : roi.shape[1] // 2] = 255
    half = cv2.bitwise_and(half, roi)                    # people there last frame and now
    steady = lambda raw, prev, img: mon.is_crowd(raw, roi, prev, kernel, img, mu)
    assert steady(half, half, crop)                      # the rest unchanged, its light too: a crowd
    assert not steady(half, np.zeros_like(roi), crop)    # no last foreground: nothing to judge by
    most = roi.copy()
    most[int(0.95 * roi.shape[0]):, :] = 0               # last frame nearly all foreground: too little left
    assert not steady(half, most, crop)
    darker = np.rint(0.8 * mu).astype(np.uint8)          # the light went down 20 %
    assert not steady(half, half, darker)
    assert not steady(roi, half, crop)                   # the rest changed with its light at 1: noise
    speckle = (rng.random(roi.shape) < 0.3).astype(np.uint8) * 255
    assert not steady(cv2.bitwise_or(half, cv2.bitwise_and(speckle, roi)), half, crop)   # 30 % of it: noise too
    # the whole-image test alone cannot tell: both are sudden changes
    assert mon.is_sudden_change(roi, cv2.countNonZero(roi), roi, cv2.countNonZero(roi))


def test_relight_recovers_a_smooth_gain_about_the_black_level():
    rng = np.random.default_rng(8)
    h, w = 240, 320
    mu = cv2.GaussianBlur(rng.integers(40, 220, size=(h, w, 3)).astype(np.uint8), (0, 0), 2).astype(np.float32)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    G = (0.3 + 0.15 * np.cos(xx / 90.0) * np.cos(yy / 70.0))[..., None]
    new = 6.0 + (mu - 6.0) * G
    known = np.full((h, w), 255, np.uint8)
    known[60:180, 100:220] = 0                           # a region the new frame does not show
    frame = np.clip(new + rng.normal(0, 1.0, new.shape) + 0.5, 0, 255).astype(np.uint8)
    frame[known == 0] = 255                              # (whatever stands there)
    relit = relight(mu, frame, known)
    err = np.abs(relit - new)[known == 0]
    assert np.percentile(err, 99) < 4.0


def test_arm_mask_covers_the_arm_and_nothing_far_from_it():
    cam = camera()
    roi = Roi.from_camera(cam)
    arm = ArmModel.load("pa10")
    q = np.radians([30.0, 30.0, 0.0, 60.0, 0.0, 45.0, 0.0])
    links = arm.link_states(q, np.zeros(7))
    A = ArmMask(cam, roi)
    m = A.draw(links)
    for l in links:                                      # points on the axes and on the surfaces
        for s in np.linspace(0, 1, 9):
            c = l.a + s * (l.b - l.a)
            for off in ([0, 0, 0], [l.radius, 0, 0], [0, l.radius, 0], [0, 0, l.radius]):
                px, vis = cam.project_base(np.asarray(c + np.asarray(off))[None])
                u, v = np.rint(px[0]).astype(int) - (roi.x0, roi.y0)
                if vis[0] and 0 <= v < m.shape[0] and 0 <= u < m.shape[1] and roi.mask[v, u]:
                    assert m[v, u] == 255
    far, vis = cam.project_base(np.array([[3.0, 2.0, 1.0], [-2.5, -2.5, 0.3]]))
    for (u, v) in np.rint(far).astype(int):
        assert m[v - roi.y0, u - roi.x0] == 0
    assert 0 < cv2.countNonZero(m) < 0.5 * roi.count


def test_arm_mask_keeps_the_previous_silhouette_and_reuses_a_still_one():
    cam = camera()
    roi = Roi.from_camera(cam)
    arm = ArmModel.load("pa10")
    A = ArmMask(cam, roi)
    first = A.draw(arm.link_states(np.radians([30.0, 30.0, 0.0, 60.0, 0.0, 45.0, 0.0]), np.zeros(7))).copy()
    moved = arm.link_states(np.radians([80.0, 30.0, 0.0, 60.0, 0.0, 45.0, 0.0]), np.zeros(7))
    second = A.draw(moved).copy()
    assert np.array_equal(A.previous, first) and cv2.countNonZero(cv2.absdiff(first, second)) > 500
    assert np.array_equal(A.not_arm, cv2.bitwise_not(second))
    again = A.draw(moved)                                # not moved: the same silhouette, from the cache
    assert np.array_equal(again, second) and np.array_equal(A.previous, second)
    assert np.array_equal(A.not_arm, cv2.bitwise_not(second))
    assert cv2.countNonZero(A.draw([])) == 0 and cv2.countNonZero(A.not_arm) == roi.mask.size
    for deg in range(0, 360, 15):                        # each buffer's box holds its silhouette
        m = A.draw(arm.link_states(np.radians([deg, 40.0, 0.0, 70.0, 0.0, 45.0, 0.0]), np.zeros(7)))
        x, y, w, h = cv2.boundingRect(m)
        bx, by, bw, bh = A._box
        assert w > 0 and bx <= x and x + w <= bx + bw and by <= y and y + h <= by + bh
        assert cv2.countNonZero(cv2.absdiff(m, _reference_arm_mask(cam, roi, A, arm, deg))) == 0


def test_arm_mask_widens_the_tool_link_not_the_marks_last_ball():
    """The mark's balls follow the tool link in ``link_states``: the widening
    to ``tool_radius_m`` belongs to the tool link (w2), and the balls, inside
    it, add nothing; a ball outside the tool is drawn as its own."""
    cam = camera()
    roi = Roi.from_camera(cam)
    arm = ArmModel.load("pa10")
    q = np.radians([30.0, 30.0, 0.0, 60.0, 0.0, 45.0, 0.0])
    links = arm.link_states(q, np.zeros(7))
    assert [l.name for l in links][-6:] == ["w2", "mark0", "mark1", "mark2", "mark3", "mark4"]
    A = ArmMask(cam, roi)
    m = A.draw(links).copy()
    chain = ArmMask(cam, roi).draw([l for l in links if not l.name.startswith("mark")])
    assert np.array_equal(m, chain)                      # the balls lie inside the widened tool
    renamed = [dataclasses.replace(l, name="ball" + l.name[4:]) if l.name.startswith("mark") else l for l in links]
    assert np.array_equal(ArmMask(cam, roi).draw(renamed), chain)    # by their shape, not their names
    w2 = links[-6]
    axis = (w2.b - w2.a) / np.linalg.norm(w2.b - w2.a)
    side = np.cross(axis, [0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.cross(axis, [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    other = np.cross(axis, side)
    inside = 0
    for ang in np.radians(np.arange(0, 360, 30)):        # a ring 0.1 m around the tool axis, below the balls
        p = w2.a + 0.15 * (w2.b - w2.a) + 0.1 * (np.cos(ang) * side + np.sin(ang) * other)
        px, vis = cam.project_base(p[None])
        u, v = np.rint(px[0]).astype(int) - (roi.x0, roi.y0)
        if vis[0] and 0 <= v < m.shape[0] and 0 <= u < m.shape[1] and roi.mask[v, u]:
            assert m[v, u] == 255, np.degrees(ang)
            inside += 1
    assert inside >= 8
    away = [l if l.name != "mark4" else dataclasses.replace(l, a=l.a + [0.0, 0.0, -0.4], b=l.b + [0.0, 0.0, -0.4])
            for l in links]
    far = ArmMask(cam, roi).draw(away)
    ball = away[-1].a
    px, vis = cam.project_base(ball[None])
    u, v = np.rint(px[0]).astype(int) - (roi.x0, roi.y0)
    assert vis[0] and far[v, u] == 255 and chain[v, u] == 0     # drawn where the chain alone is not


def _reference_arm_mask(cam, roi, A, arm, deg):
    """The silhouette drawn by a fresh ArmMask (no cache, no stale buffer)."""
    return ArmMask(cam, roi).draw(arm.link_states(np.radians([deg, 40.0, 0.0, 70.0, 0.0, 45.0, 0.0]), np.zeros(7)))


def test_blobs_found_in_a_box_are_those_of_the_whole_mask():
    assert union_box([]) == union_box([(5, 5, 0, 3)]) == (0, 0, 0, 0)
    rng = np.random.default_rng(3)
    for trial in range(20):
        mask = np.zeros((120, 160), np.uint8)
        for _ in range(rng.integers(1, 6)):
            x, y = int(rng.integers(-10, 150)), int(rng.integers(-10, 110))
            cv2.ellipse(mask, (x, y), (int(rng.integers(3, 25)), int(rng.integers(3, 25))), float(rng.uniform(0, 180)),
                        0, 360, 255, -1)
        mask[rng.random(mask.shape) < 0.02] = 0              # holes
        box = cv2.boundingRect(mask)
        halves = ((box[0], box[1], box[2] // 2, box[3]), (box[0] + box[2] // 2, box[1], box[2] - box[2] // 2, box[3]))
        assert union_box([(0, 0, 0, 0), *halves]) == box          # empty boxes count for nothing
        whole, boxed = extract_blobs(mask, 30), extract_blobs(mask, 30, box)
        assert len(whole) == len(boxed) > 0
        for a, b in zip(whole, boxed):
            assert (a.x, a.y, a.w, a.h, a.area, a.cx, a.cy) == (b.x, b.y, b.w, b.h, b.area, b.cx, b.cy)
            assert np.array_equal(a.mask, b.mask) and np.array_equal(a.contour, b.contour)


def test_light_gains_sampled_from_the_full_frame_equal_those_from_the_crop():
    cam = camera()
    synth = Synth(cam)
    p = CameraPerception(cam, CFG)
    frame, _ = synth.frame()
    crop = p.roi.crop(frame.image)
    rng = np.random.default_rng(1)
    mu = (crop.astype(np.float32) * rng.uniform(0.7, 1.3, crop.shape[:2])[..., None]).astype(np.float32)
    valid = p.roi.mask.copy()
    valid[:, :valid.shape[1] // 3] = 0
    g_frame = p.illumination.sector_gains(crop, mu, valid, frame.image)
    g_crop = p.illumination.sector_gains(crop, mu, valid)
    strided_mu = np.zeros(mu.shape[:2] + (4,), np.float32)[..., :3]   # neither is contiguous: the fancy-index path
    strided_mu[...] = mu
    strided_valid = np.zeros((valid.shape[0], 2 * valid.shape[1]), np.uint8)[:, ::2]
    strided_valid[...] = valid
    assert not (strided_mu.flags.c_contiguous or strided_valid.flags.c_contiguous)
    g_slow = p.illumination.sector_gains(crop, strided_mu, strided_valid)
    assert np.array_equal(g_frame, g_crop) and np.array_equal(g_crop, g_slow)
    assert np.ptp(g_frame) > 0.05                        # the gains do vary: the comparison is not vacuous


def test_small_blobs_are_dropped_and_areas_counted():
    mask = np.zeros((100, 120), np.uint8)
    mask[10:30, 10:40] = 255                             # 600 px
    mask[60:65, 60:65] = 255                             # 25 px
    mask[15:20, 20:25] = 0                               # a hole
    blobs = extract_blobs(mask, 60)
    assert len(blobs) == 1
    assert blobs[0].area == 600 - 25 and (blobs[0].x, blobs[0].y, blobs[0].w, blobs[0].h) == (10, 10, 30, 20)


def test_blob_bearings_come_from_the_camera_model_beyond_90_degrees():
    cam = camera()
    s = Synth(cam, seed=9)
    P = CameraPerception(cam, CFG)
    person = (2.0, math.radians(62), math.radians(92), math.radians(5), RED)
    n = warm(P, s, lambda k: [(2.0 + 0.02 * k, *person[1:])])
    out = None
    for k in range(n, n + 6):
        out = P.process(s.frame([(2.0 + 0.02 * k, *person[1:])])[0], [])
    (b,) = out.blobs
    theta = 2.0 + 0.02 * (n + 5)
    assert abs(math.remainder(b.azimuth - theta, 2 * math.pi)) < math.radians(1.5)
    assert abs(b.incidence_top - math.radians(62)) < math.radians(1.5)
    assert abs(b.incidence_bottom - math.radians(92)) < math.radians(1.0)
    assert b.incidence_bottom > math.pi / 2                           # not mirrored back below 90 deg


def test_frozen_and_dark_images_are_flagged_and_give_no_blobs():
    cam = camera()
    s = Synth(cam, seed=10)
    P = CameraPerception(cam, CFG)
    warm(P, s, lambda k: [walker(k)])
    f, _ = s.frame([walker(60)])
    assert not P.process(f, []).health.frozen
    again = P.process(Frame("front", f.seq + 1, f.stamp + 0.07, f.image), [])
    assert again.health.frozen and again.blobs == ()
    black = P.process(Frame("front", f.seq + 2, f.stamp + 0.13, np.zeros_like(f.image)), [])
    assert black.health.dark and black.blobs == () and not black.health.frozen


def test_dark_test_samples_the_full_frame_as_it_samples_the_crop():
    cam = camera()
    P = CameraPerception(cam, CFG)
    rng = np.random.default_rng(4)
    for level in (3, 40, 200):
        img = np.clip(rng.normal(level, 5.0, (480, 640, 3)), 0, 255).astype(np.uint8)
        crop = P.roi.crop(img)
        m_full, s_full = P.signal.mean_std(crop, img)
        m_crop, s_crop = P.signal.mean_std(crop)
        assert np.array_equal(m_full, m_crop) and np.array_equal(s_full, s_crop)
        assert abs(float(m_full.mean()) - level) < 2.0 and P.signal.is_dark(crop, img) == (level == 3)


def test_wrong_image_size_is_refused_with_a_clear_message():
    P = CameraPerception(camera(), CFG)
    with pytest.raises(ValueError, match="expected a 640x480"):
        P.process(Frame("front", 1, 0.0, np.zeros((240, 320, 3), np.uint8)), [])
