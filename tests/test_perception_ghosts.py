"""Still people and ghosts, on frames rendered by sim/ (tests/perception_scenes.py).

Two failure modes of a background model that learns only from background:

- absorption: a person who stands still must stay foreground, however long
  (a person standing next to the arm is the case that matters most);
- ghosts: where the model is wrong (it took in an object that then left) the
  revealed background is foreground, and since only background is learned it
  never heals by itself; the pipeline must heal it from the current frame's
  evidence within about a second.

"Reported" means a blob of the camera's output holds at least half of the
person's true pixels inside its box.  "At their old place" means on the
true pixels the person covered while standing, away from where any person
is now.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np
import pytest

pytest.importorskip("pybullet")

import perception_scenes as ps  # noqa: E402

from safetyd.camera.fisheye import FisheyeCamera  # noqa: E402
from safetyd.perception import CameraPerception  # noqa: E402

HEAL_FRAMES = 15           # a ghost must be gone this many frames after the person left their place
_GROW = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))


def _in_box(mask: np.ndarray, box) -> int:
    x, y, w, h = box
    return int(np.count_nonzero(mask[y:y + h, x:x + w]))


@functools.lru_cache(maxsize=None)
def run(name: str, absorb_at: int | None = None, absorb_person: int = 1):
    """(scene, outputs, foregrounds) of one scene.  absorb_at: at that frame
    the model takes in person ``absorb_person``'s true pixels (grown by 2 px),
    as a model that absorbed a standing person would have."""
    scene = ps.render_scene(name)
    P = CameraPerception(FisheyeCamera.from_config(scene.camera_config), scene.perception_config)
    outs, fgs = [], []
    for k, (frame, links) in enumerate(zip(scene.frames, scene.links)):
        if k == absorb_at:
            grown = cv2.dilate((scene.ids[k] == absorb_person).astype(np.uint8) * 255, _GROW[2:7, 2:7])
            mask = P.roi.crop(grown[:, :, None])[:, :, 0]
            P.model.absorb(P.roi.crop(frame.image), mask, 0, 0)
        outs.append(P.process(frame, links))
        fgs.append(P.last_foreground)
    return scene, outs, fgs


def _standing(scene: ps.Scene, person: int) -> tuple[int, int]:
    """First and last frame of the person's standing interval (between two
    equal waypoints of their path, or from the last waypoint on)."""
    path = ps._humans(scene.name)[person - 1].path
    for a, b in zip(path, path[1:]):
        if a[1:] == b[1:]:
            return int(np.ceil(a[0] * ps.FPS)), int(np.floor(b[0] * ps.FPS))
    return int(np.ceil(path[-1][0] * ps.FPS)), len(scene) - 1


def _heal_frames(scene, fgs, person: int) -> tuple[int, list[int]]:
    """(departure frame, old-place foreground pixels per frame from then on).
    Departure: the first frame after standing where the person covers under
    1 % of their standing pixels."""
    s0, s1 = _standing(scene, person)
    place = scene.ids[(s0 + s1) // 2] == person
    n = np.count_nonzero(place)
    d = next(k for k in range(s1, len(scene)) if np.count_nonzero(place & (scene.ids[k] == person)) < 0.01 * n)
    left = []
    for k in range(d, len(scene)):
        anyone = cv2.dilate(scene.masks[k].astype(np.uint8), _GROW) > 0
        left.append(int(np.count_nonzero(fgs[k] & place & ~anyone)))
    return d, left


def test_people_standing_still_next_to_the_arm_are_reported_in_every_frame():
    scene, outs, fgs = run("still")
    first = max(_standing(scene, p)[0] for p in (1, 2, 3))
    assert first < 55 and len(scene) - first >= 10 * ps.FPS           # >= 10 s standing, model ready
    worst = {}
    for p in (1, 2, 3):
        cover = []
        for k in range(first, len(scene)):
            truth = scene.ids[k] == p
            n = np.count_nonzero(truth)
            assert n > 300
            best = max((_in_box(truth, b.bbox_px) for b in outs[k].blobs), default=0)
            cover.append(best / n)
            assert best >= 0.5 * n, f"person {p} not reported in frame {k} ({best}/{n} px in a blob's box)"
        # and it stays foreground, not eaten away from the outside: recall of its pixels at the end
        recall_end = np.count_nonzero(fgs[-1] & (scene.ids[-1] == p)) / np.count_nonzero(scene.ids[-1] == p)
        worst[p] = (min(cover), recall_end)
        assert recall_end >= 0.85, f"person {p}: only {recall_end:.2f} of their pixels foreground after 12 s still"
    print("still people: (worst box cover, pixel recall at the end):", worst)


def test_after_people_who_stood_still_walk_away_no_blob_remains_at_their_place():
    scene, outs, fgs = run("leave")
    for p in (1, 2):
        s0, s1 = _standing(scene, p)
        assert 2.0 * ps.FPS <= s1 - s0 <= 3.0 * ps.FPS + 1 and s0 > 50
        d, left = _heal_frames(scene, fgs, p)
        healed = next(i for i, v in enumerate(left) if all(w < 20 for w in left[i:]))
        print(f"person {p}: stood {(s1 - s0) / ps.FPS:.1f} s, left their place at frame {d}, "
              f"old place clear {healed} frames later (foreground there: {left[:20]})")
        assert healed <= HEAL_FRAMES
        for k in range(d + HEAL_FRAMES, len(scene)):
            place = scene.ids[(s0 + s1) // 2] == p
            assert not any(_in_box(place, b.bbox_px) > 0.5 * b.area_px for b in outs[k].blobs), k


def test_a_ghost_of_a_person_the_model_took_in_heals_within_a_second():
    scene = ps.render_scene("leave")
    s0, s1 = _standing(scene, 1)
    scene, outs, fgs = run("leave", absorb_at=(s0 + s1) // 2)
    d, left = _heal_frames(scene, fgs, 1)
    assert max(left[:3]) > 200                    # the model really was wrong: a ghost appears when they go
    healed = next(i for i, v in enumerate(left) if all(w < 20 for w in left[i:]))
    print(f"forced ghost: departure at frame {d}, cleared {healed} frames later (foreground: {left[:20]})")
    assert healed <= HEAL_FRAMES
    place = scene.ids[(s0 + s1) // 2] == 1
    for k in range(d + HEAL_FRAMES, len(scene)):
        assert not any(_in_box(place, b.bbox_px) > 0.5 * b.area_px for b in outs[k].blobs), k
    # the other person, who was not taken in, is reported throughout their standing
    t0, t1 = _standing(scene, 2)
    for k in range(t0, t1 + 1):
        truth = scene.ids[k] == 2
        assert max((_in_box(truth, b.bbox_px) for b in outs[k].blobs), default=0) >= 0.5 * np.count_nonzero(truth)


def test_a_person_stopping_over_a_lined_ceiling_is_not_learned_from_inside_or_the_outline():
    """The lab's trap on synthetic frames: a flat-coloured person stands 20 s
    over a bright background crossed by dark lines (ceiling tiles); the
    difference to the model inside them jumps at every line.  The model must
    stay what it was under and around them, and their pixels foreground."""
    from test_perception_units import Synth, camera
    cam = camera()
    s = Synth(cam, seed=5)
    s.bg[::14, :] = 60                                     # dark grout lines, 2 px
    s.bg[1::14, :] = 60
    s.bg[:, ::14] = 60
    s.bg[~s.circle] = 0
    tan = (130, 160, 200)
    P = CameraPerception(cam, ps.load_zones(str(ps.ZONES)).perception)
    while not P.ready:
        P.process(s.frame()[0], [])
    mu0 = P.model.mu.copy()
    at = lambda k: (-1.0 + 0.03 * min(k, 10), math.radians(55), math.radians(88), math.radians(5), tan)
    recall = []
    for k in range(310):
        f, truth = s.frame([at(k)])
        out = P.process(f, [])
        n = np.count_nonzero(truth)
        assert max((_in_box(truth, b.bbox_px) for b in out.blobs), default=0) >= 0.5 * n, k
        recall.append(np.count_nonzero(P.last_foreground & truth) / n)
    grown = P.roi.crop(cv2.dilate(truth.astype(np.uint8), np.ones((5, 5), np.uint8))[:, :, None])[:, :, 0] > 0
    drift = np.abs(P.model.mu - mu0).max(axis=2)[grown]
    print(f"lined ceiling: recall after 20 s {recall[-1]:.3f} (min {min(recall[20:]):.3f}), "
          f"model drift under and 2 px around the person: max {drift.max():.1f}, 99th pct {np.percentile(drift, 99):.1f}")
    assert min(recall[20:]) >= 0.97
    assert np.percentile(drift, 99) < 8.0
