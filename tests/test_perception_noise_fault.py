"""A camera under heavy sensor noise (the simulator's ``noise`` fault) is not
trusted: perception reports it rebuilding (not ready) while the noise lasts,
so the daemon uses none of its blobs, and ready again shortly after.  sim/detections.py emulates
exactly this for the ``detections`` fidelity, so this test is also the
measurement behind that emulation.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("pybullet")

import perception_scenes as ps  # noqa: E402

from safetyd.camera.fisheye import FisheyeCamera  # noqa: E402
from safetyd.perception import CameraPerception  # noqa: E402

NOISE_FROM, NOISE_TO = 60, 90          # frames with noise added (2 s at 15 fps)
N_FRAMES = 120


@pytest.fixture(scope="module")
def scene():
    return ps.render_scene("steady", n_frames=N_FRAMES)


@pytest.mark.parametrize("sigma", [12.0, 40.0])
def test_noisy_camera_reports_rebuilding_and_recovers(scene, sigma):
    P = CameraPerception(FisheyeCamera.from_config(scene.camera_config), scene.perception_config)
    rng = np.random.default_rng(1)
    outs = []
    for k, (frame, links) in enumerate(zip(scene.frames, scene.links)):
        if NOISE_FROM <= k < NOISE_TO:
            noisy = frame.image.astype(np.float32) + rng.normal(0.0, sigma, frame.image.shape)
            frame = dataclasses.replace(frame, image=np.clip(noisy, 0, 255).astype(np.uint8))
        outs.append(P.process(frame, links))
    assert all(o.health.ready for o in outs[50:NOISE_FROM])            # ready and seeing before the fault
    during = outs[NOISE_FROM:NOISE_TO]
    assert not any(o.health.ready for o in during)
    assert all(o.health.rebuilding for o in during)
    # (blobs of a camera that is not ready never reach localisation: safetyd/daemon.py drops them)
    back = next(k for k in range(NOISE_TO, N_FRAMES) if outs[k].health.ready)
    assert back - NOISE_TO <= 10, f"ready again {back - NOISE_TO} frames after the noise ended"
    # and it sees again every person truly in view (the scene's person-id masks), frame by frame
    for k in range(back + 5, N_FRAMES):
        in_view = int(np.count_nonzero(np.unique(scene.ids[k]) > 0))
        assert len(outs[k].blobs) >= in_view, (k, len(outs[k].blobs), in_view)
