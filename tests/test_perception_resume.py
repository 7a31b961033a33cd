"""The arm resuming its sweep leaves no phantom at its base (campaign F3).

Scene "resume" (tests/perception_scenes.py): nobody in the room; the arm is
held through the whole initial window (STARTUP) and sweeps from 3.5 s at
speed scale 0.3 (SLOW), is held again 6.5-9.5 s (a STOP) and sweeps again.
Pixels the arm covered through the initial window have only a guess for a
model (the arm itself); the strip within KNOWN_DILATE_PX // 2 of the arm's
mask that it has just uncovered used to be classified against that guess:
a foreground strip along the arm's side (up to 676 px a frame after STARTUP,
162 px after the STOP), which at pixel fidelity in the lab became a blob,
a tentative track at the arm's base and a false STOP protective_zone.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

pytest.importorskip("pybullet")

import perception_scenes as ps  # noqa: E402

from safetyd.camera.fisheye import FisheyeCamera  # noqa: E402
from safetyd.perception import CameraPerception  # noqa: E402

RESUME_S = (3.5, 9.5)      # the sweep resumes (after STARTUP, after the STOP): ps.HOLDS["resume"] ends
WINDOW_S = 5.0


@functools.lru_cache(maxsize=None)
def _run():
    scene = ps.render_scene("resume")
    P = CameraPerception(FisheyeCamera.from_config(scene.camera_config), scene.perception_config)
    blobs, fg, provisional, ready = [], [], [], []
    for frame, links in zip(scene.frames, scene.links):
        out = P.process(frame, links)
        blobs.append(len(out.blobs))
        fg.append(int(np.count_nonzero(P.last_foreground)))
        provisional.append(P._provisional_count)
        ready.append(out.health.ready)
    return scene, np.array(blobs), np.array(fg), np.array(provisional), np.array(ready)


def _window(t0: float) -> slice:
    k0 = int(np.ceil(t0 * ps.FPS))
    return slice(k0, k0 + int(WINDOW_S * ps.FPS))


def test_the_scene_uncovers_pixels_the_arm_hid_through_the_initial_window():
    scene, _, _, provisional, ready = _run()
    k_ready = int(np.argmax(ready))
    assert k_ready <= int(RESUME_S[0] * ps.FPS)                  # the model is built while the arm is held
    assert provisional[k_ready] > 20000                           # measured 25815 px never seen
    assert provisional[k_ready] - provisional[-1] > 8000          # measured 10693 px uncovered by the sweeps
    assert len(scene) >= _window(RESUME_S[1]).stop


def test_no_blob_and_no_foreground_in_the_5_s_after_the_arm_resumes():
    _, blobs, fg, _, ready = _run()
    for t0 in RESUME_S:
        w = _window(t0)
        assert ready[w].all()
        assert blobs[w].sum() == 0, f"blobs after the resume at {t0} s"
        # measured 0 px in every frame (classified against the guess: up to 676 and 162 px a frame)
        assert fg[w].max() <= 20, f"foreground after the resume at {t0} s: {fg[w].max()} px"


def test_nothing_at_all_after_ready():
    _, blobs, fg, _, ready = _run()
    assert blobs[ready].sum() == 0
    assert fg[ready].sum() <= 100                                 # measured 0 (classified against the guess: 17 792 px over the run)
