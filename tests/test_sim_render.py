"""The CPU fisheye renderer agrees with the camera model the daemon uses."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from safetyd.camera.fisheye import FisheyeCamera
from safetyd.config import CameraConfig
from sim.fisheye_render import FisheyeRenderer
from sim.room import build_room, load_arm


@pytest.fixture(scope="module")
def client():
    c = p.connect(p.DIRECT)
    yield c
    p.disconnect(c)


def _camera(rpy=(0, 0, 0), pos=(-0.35, 0.0, 0.45)) -> FisheyeCamera:
    return FisheyeCamera.from_config(CameraConfig(name="c", position_m=list(pos), rpy_deg=list(rpy)))


# (azimuth, incidence) in the camera frame, incidence up to the lens's 92.5 deg
BEARINGS = [(0.3, 0.05), (1.0, 0.7), (2.0, 1.2), (-2.5, 1.45), (0.7, math.radians(89.5)),
            (-1.0, math.radians(91.5)), (2.6, math.radians(92.0)), (math.pi / 4, math.pi / 4)]


@pytest.mark.parametrize("rpy,face_px,k", [((0, 0, 0), 160, 1), ((12, -7, 35), 160, 1), ((0, 0, 0), 96, 1),
                                           ((12, -7, 35), 160, 2), ((0, 0, 0), 96, 3)])
def test_marker_lands_within_2px_of_projection(client, rpy, face_px, k):
    cam = _camera(rpy)
    r = FisheyeRenderer(cam, face_px, supersample=k)
    r.capture_background(client)                 # empty scene
    vs = p.createVisualShape(p.GEOM_SPHERE, radius=0.025, rgbaColor=[1, 1, 1, 1], physicsClientId=client)
    marker = p.createMultiBody(0, -1, vs, [0, 0, -50], physicsClientId=client)
    try:
        errors = []
        for th, al in BEARINGS:
            p_B = cam.X_BC[:3, :3] @ (cam.bearing_to_ray(th, al) * 2.0) + cam.X_BC[:3, 3]
            p.resetBasePositionAndOrientation(marker, p_B.tolist(), [0, 0, 0, 1], physicsClientId=client)
            img, body = r.render(client)
            ys, xs = np.nonzero(body == marker)
            assert len(xs) >= 3, (th, al)
            # brightness-weighted centroid of the marker's pixels
            wgt = img[ys, xs].astype(float).sum(axis=1)
            c = np.array([np.average(xs, weights=wgt), np.average(ys, weights=wgt)])
            px, ok = cam.project_base(p_B[None])
            assert ok[0]
            errors.append(float(np.linalg.norm(c - px[0])))
        assert max(errors) < 2.0, errors
        assert np.mean(errors) < 0.8, errors
    finally:
        p.removeBody(marker, physicsClientId=client)


def test_outside_the_lens_circle_is_black(client):
    cam = _camera()
    r = FisheyeRenderer(cam, 128)
    room = build_room(client)
    try:
        r.capture_background(client)
        img, body = r.render(client)
        outside = ~cam.circle_mask()
        assert img[outside].max() == 0
        assert np.all(body[outside] == -1)
        inside = cam.circle_mask(max_incidence=cam.max_incidence - 0.02)
        assert img[inside].mean() > 60            # the room is seen, not a void
    finally:
        for b in room.static_ids:
            p.removeBody(b, physicsClientId=client)


def test_compositing_over_the_parked_room_equals_rendering_everything(client):
    cam = _camera()
    full = FisheyeRenderer(cam, 128)
    fast = FisheyeRenderer(cam, 128)
    room = build_room(client)
    fast.capture_background(client)
    room.park()
    arm = load_arm(client)
    try:
        for j, q in enumerate([0.6, 0.7, 0.0, 1.1, 0.0, 0.6, 0.0]):
            p.resetJointState(arm, j, q, physicsClientId=client)
        img_fast, body_fast = fast.render(client)
        room.unpark()
        full.capture_background(client)            # everything in one pass
        img_full = full._bg_rgb
        # compare in the atlas (before the remap): identical pixels
        assert np.mean(np.any(fast._atlas_rgb != img_full, axis=2)) < 1e-3
        assert np.sum(body_fast == arm) > 1000     # the arm is in view
    finally:
        p.removeBody(arm, physicsClientId=client)
        for b in room.static_ids:
            p.removeBody(b, physicsClientId=client)


def test_supersampling_averages_the_samples_and_keeps_the_geometry(client):
    """supersample = k renders the faces at k x and averages each k x k block:
    the atlas is the block mean of the samples, and a sphere's image lands
    where a finely point-sampled render puts it (the remap's half-sample
    shift: with the wrong sign it would be ~0.5 face pixel, > 1 image pixel, off)."""
    cam = _camera((12, -7, 35))
    fine = FisheyeRenderer(cam, 384)
    two, four = FisheyeRenderer(cam, 96, supersample=2), FisheyeRenderer(cam, 96, supersample=4)
    assert two.sample_shape == (2 * two.atlas_shape[0], 2 * two.atlas_shape[1])
    rs = (fine, two, four)
    for r in rs:
        r.capture_background(client)             # empty scene
    vs = p.createVisualShape(p.GEOM_SPHERE, radius=0.1, rgbaColor=[1, 1, 1, 1], physicsClientId=client)
    ball = p.createMultiBody(0, -1, vs, [0, 0, -50], physicsClientId=client)
    try:
        empty = [r.render(client)[0].astype(float) for r in rs]
        p_B = cam.X_BC[:3, :3] @ (cam.bearing_to_ray(1.0, 0.7) * 1.5) + cam.X_BC[:3, 3]
        p.resetBasePositionAndOrientation(ball, p_B.tolist(), [0, 0, 0, 1], physicsClientId=client)
        out = [r.render(client) for r in rs]
        body2 = out[1][1]
        assert np.sum(body2 == ball) > 100 and np.all((body2 == ball) | (body2 == -1))
        s = two._samples_rgb.astype(float)
        mean = (s[0::2, 0::2] + s[0::2, 1::2] + s[1::2, 0::2] + s[1::2, 1::2]) / 4
        assert np.max(np.abs(two._atlas_rgb - mean)) <= 0.5 + 1e-9
        # contrast-weighted centroids (the shading biases them alike)
        cents, levels = [], []
        for (img, _), e in zip(out, empty):
            g = np.abs(img - e).sum(axis=2)
            ys, xs = np.nonzero(g > 0)
            cents.append(np.array([np.average(xs, weights=g[ys, xs]), np.average(ys, weights=g[ys, xs])]))
            levels.append(np.unique(g[g > 0]).size)
        assert np.linalg.norm(cents[1] - cents[0]) < 0.25, cents
        assert np.linalg.norm(cents[2] - cents[0]) < 0.25, cents
    finally:
        p.removeBody(ball, physicsClientId=client)
