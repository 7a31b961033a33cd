"""The simulated world: people, lighting, faults, ground truth, determinism."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from safetyd.config import load_zones
from safetyd.types import Command, CommandMode
from sim.ground_truth import min_separation
from sim.hardware import SimHardware
from sim.lighting import level_at
from sim.people import path_state
from sim.spec import FaultSpec, HumanSpec, LightEvent, WorldSpec
from sim.world import World

ROOT = Path(__file__).resolve().parents[1]
FACE = 96            # small faces: these tests are about behaviour, not image quality


@pytest.fixture(scope="module")
def lab():
    return load_zones(ROOT / "zones" / "lab.yaml")


@pytest.fixture(scope="module")
def one():
    return load_zones(ROOT / "zones" / "one_camera.yaml")


WALKER = HumanSpec("h1", 1.75, 0.22, (180, 40, 40), ((0.0, 3.0, 0.0), (2.0, 1.5, 1.0), (4.0, 1.5, -1.0)))


def _run(world: World, t_end: float, scale: float = 1.0, hw: SimHardware | None = None):
    frames = []
    t = world.t
    while t < t_end - 1e-9:
        t = min(t_end, t + 1 / 30)
        world.apply(Command(t, CommandMode.MOVE, scale))
        world.step_to(t)
        if hw is not None:
            frames += hw.read_frames()
    return frames


def test_person_follows_the_path_and_is_clamped_outside_it(one):
    w = World(WorldSpec(zones=one, humans=(WALKER,), arm_task="idle", face_px=FACE))
    for t, xy, v in [(1.0, (2.25, 0.5), (-0.75, 0.5)), (3.0, (1.5, 0.0), (0.0, -1.0)), (6.0, (1.5, -1.0), (0, 0))]:
        _run(w, t)
        p = w.ground_truth().people[0]
        assert np.allclose(p.xy, xy, atol=1e-9) and np.allclose(p.v, v, atol=1e-9)
        assert p.top[2] == 1.75 and p.a[2] == pytest.approx(0.22) and p.b[2] == pytest.approx(1.75 - 0.22)
    assert np.allclose(path_state(WALKER.path, -1.0)[0], (3.0, 0.0))
    w.close()


def test_person_mask_marks_the_person_and_a_person_outside_the_room_is_not_rendered(one):
    inside = HumanSpec("in", path=((0.0, 1.6, 0.8),))
    outside = HumanSpec("out", rgb=(20, 200, 20), path=((0.0, 7.0, 0.0),))       # room is 10 x 10
    w = World(WorldSpec(zones=one, humans=(inside, outside), arm_task="idle", face_px=FACE))
    w.step_to(0.1)
    mask = w.person_masks()["front"]
    cam = w.cameras["front"]
    assert mask.sum() > 500
    # the mask is where the camera model puts the person
    px, _ = cam.project_base(np.array([[1.6, 0.8, 1.0]]))
    assert mask[int(round(px[0, 1])), int(round(px[0, 0]))]
    gt = w.ground_truth()
    assert [p.in_room for p in gt.people] == [True, False]
    ids = w._person_ids("front")
    assert set(np.unique(ids)) == {0, 1}          # only the person in the room shows
    w.close()


def test_lighting_step_scales_the_image_by_about_the_level(one):
    assert level_at([LightEvent(2.0, 0.4)], 1.9) == 1.0
    assert level_at([LightEvent(2.0, 0.4)], 2.0) == 0.4
    assert level_at([LightEvent(2.0, 0.2, 1.0)], 2.5) == pytest.approx(0.6)
    w = World(WorldSpec(zones=one, lighting=(LightEvent(0.5, 0.4),), arm_task="idle", face_px=FACE))
    circle = w.cameras["front"].circle_mask()
    w.step_to(0.4)
    a = w.render("front").astype(float)
    w.step_to(0.6)
    b = w.render("front").astype(float)
    ratio = (b[circle].mean() - 6) / (a[circle].mean() - 6)
    assert ratio == pytest.approx(0.4, abs=0.08)
    # not a pure global multiply: the per-pixel ratio varies across the image
    per_px = (b[circle].mean(axis=1) + 1) / (a[circle].mean(axis=1) + 1)
    assert np.std(per_px) > 0.03
    # sensor noise is always there: two frames of a static scene differ
    w.step_to(0.7)
    c = w.render("front").astype(float)
    d = (c - b)[circle]
    assert 1.5 < d.std() < 4.5
    w.close()


def test_sensor_noise_never_repeats_between_nearby_frames():
    from sim.lighting import SensorModel

    sm = SensorModel((48, 64), seed=9, camera_index=0, sigma=2.0)
    scene = np.full((48, 64, 3), 120, dtype=np.uint8)
    frames = [sm.apply(scene, 1.0, 16 * n) for n in range(400)]      # 16 physics steps per frame
    for a, b in zip(frames, frames[1:]):
        assert not np.array_equal(a, b)
    # zero-mean, sigma ~ 2 grey levels
    d = np.stack(frames).astype(float) - 120
    assert abs(d.mean()) < 0.05 and 1.8 < d.std() < 2.2


def _hw(zones, faults, humans=()):
    w = World(WorldSpec(zones=zones, faults=faults, humans=humans, arm_task="idle", face_px=FACE))
    return w, SimHardware(w)


def test_dropout_delivers_no_frames_from_that_camera(lab):
    w, hw = _hw(lab, (FaultSpec(1.0, "dropout", camera="left", duration_s=0.5),))
    frames = _run(w, 2.0, hw=hw)
    left = [f for f in frames if f.camera == "left"]
    right = [f for f in frames if f.camera == "right"]
    assert not any(1.0 <= f.stamp < 1.5 for f in left)
    assert sum(1.0 <= f.stamp < 1.5 for f in right) == 8
    assert any(f.stamp >= 1.5 for f in left)          # and it comes back
    w.close()


def test_freeze_repeats_the_same_frame_with_the_same_seq_and_stamp(one):
    w, hw = _hw(one, (FaultSpec(1.0, "freeze", camera="front", duration_s=0.5),), humans=(WALKER,))
    frames = _run(w, 2.0, hw=hw)
    last_good = max(f.stamp for f in frames if f.stamp < 1.0)
    frozen = [f for f in frames if f.stamp == last_good]
    assert len(frozen) == 1 + 8                  # the original, then once per frame time in [1.0, 1.5)
    assert all(f.seq == frozen[0].seq and np.array_equal(f.image, frozen[0].image) for f in frozen)
    assert not any(1.0 <= f.stamp < 1.5 for f in frames)
    after = [f for f in frames if f.stamp >= 1.5]
    assert after and after[0].seq > frozen[0].seq and not np.array_equal(after[0].image, frozen[0].image)
    w.close()


def test_noise_and_blackout_change_the_image(one):
    w, hw = _hw(one, (FaultSpec(1.0, "noise", camera="front", duration_s=0.3, value_deg=40),
                      FaultSpec(1.5, "blackout", camera="front", duration_s=0.3)))
    frames = {round(f.stamp, 3): f for f in _run(w, 2.0, hw=hw)}
    circle = w.cameras["front"].circle_mask()
    clean_a, clean_b = frames[0.8].image.astype(float), frames[0.867].image.astype(float)
    noisy = frames[1.133].image.astype(float)
    assert (clean_b - clean_a)[circle].std() < 5
    assert (noisy - clean_a)[circle].std() > 25
    assert frames[1.6].image.max() == 0
    assert frames[1.867].image[circle].mean() > 50      # recovered
    w.close()


def test_encoder_bias_offsets_the_reading_not_the_arm(one):
    w = World(WorldSpec(zones=one, faults=(FaultSpec(1.0, "encoder_bias", joint=2, value_deg=5.0),),
                        arm_task="idle", face_px=FACE))
    _run(w, 0.9)
    before = w.joint_state().positions - w.ground_truth().q
    _run(w, 1.2)
    js, gt = w.joint_state(), w.ground_truth()
    assert np.allclose(before, 0)
    assert math.degrees(js.positions[1] - gt.q[1]) == pytest.approx(5.0, abs=1e-9)
    assert np.allclose(np.delete(js.positions - gt.q, 1), 0)
    assert js.stamp == pytest.approx(1.2, abs=1 / 240 + 1e-9)
    w.close()


def test_same_spec_and_seed_give_identical_frames_and_truth(lab):
    spec = WorldSpec(zones=lab, humans=(WALKER,), arm_task="sweep", seed=3, face_px=FACE,
                     lighting=(LightEvent(0.3, 0.6),))
    runs = []
    for _ in range(2):
        w = World(spec)
        hw = SimHardware(w)
        frames = _run(w, 0.5, hw=hw)
        gt = w.ground_truth()
        runs.append((frames, gt))
        w.close()
    (fa, ga), (fb, gb) = runs
    assert len(fa) == len(fb) == 2 * 8
    for a, b in zip(fa, fb):
        assert (a.camera, a.seq, a.stamp) == (b.camera, b.seq, b.stamp)
        assert np.array_equal(a.image, b.image)
    assert np.array_equal(ga.q, gb.q) and np.array_equal(ga.qdot, gb.qdot)
    assert all(np.array_equal(x.a, y.a) for x, y in zip(ga.links, gb.links))
    # a different seed gives different sensor noise
    w = World(WorldSpec(zones=lab, humans=(WALKER,), arm_task="sweep", seed=4, face_px=FACE,
                        lighting=(LightEvent(0.3, 0.6),)))
    fc = _run(w, 0.5, hw=SimHardware(w))
    assert not np.array_equal(fc[0].image, fa[0].image)
    w.close()


def test_ground_truth_links_match_the_daemon_arm_model(lab):
    w = World(WorldSpec(zones=lab, humans=(HumanSpec("near", path=((0.0, 1.2, 0.0),)),), arm_task="idle",
                        face_px=FACE))
    w.step_to(0.1)
    gt = w.ground_truth()
    # the idle arm reaches 0.85 m forward at ~0.96 m height: a person at 1.2 m is ~0.1 m away
    assert 0.0 < min_separation(gt) < 0.25
    w.close()


def test_importing_the_simulator_prints_nothing_and_keeps_stderr():
    """pybullet's banner is kept off the user's terminal, and stderr still works after the import."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", "import sim, sys; print('after', file=sys.stderr)"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout == "" and r.stderr == "after\n", r.stderr
