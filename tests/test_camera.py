"""Equidistant fisheye model: round trips, known points, panorama maps."""

import math

import cv2
import numpy as np
import pytest

from safetyd.camera import FisheyeCamera, PanoramaMaps
from safetyd.config import load_zones


@pytest.fixture()
def cam() -> FisheyeCamera:
    return FisheyeCamera.from_config(load_zones("zones/lab.yaml").cameras[0])


def test_round_trip_bearing_pixel_over_the_whole_185_degree_field(cam):
    rng = np.random.default_rng(1)
    theta = rng.uniform(-math.pi, math.pi, 5000)
    alpha = rng.uniform(0.0, cam.max_incidence, 5000)
    px = cam.bearing_to_pixel(theta, alpha)
    t2, a2 = cam.pixel_to_bearing(px)
    assert np.max(np.abs(a2 - alpha)) < 1e-9
    mask = alpha > 1e-6       # azimuth is undefined on the axis
    assert np.max(np.abs(np.angle(np.exp(1j * (t2 - theta)))[mask])) < 1e-9


def test_round_trip_ray_including_beyond_90_degrees(cam):
    rng = np.random.default_rng(2)
    theta = rng.uniform(-math.pi, math.pi, 2000)
    alpha = np.concatenate([rng.uniform(0, cam.max_incidence, 1998), [math.radians(90.0), cam.max_incidence]])
    rays = cam.bearing_to_ray(theta, alpha)
    px, valid = cam.project_camera(rays * 3.7)
    assert valid.all()
    back = cam.unproject(px)
    assert np.max(np.abs(back - rays)) < 1e-9
    # a ray 2 deg below the lens plane is NOT mirrored back above it (cv2.fisheye's trap)
    assert back[-1, 2] < 0


def test_known_points(cam):
    # straight up: principal point; horizon: radius R; 92.5 deg: 92.5/90 R
    c = cam.position_B
    px, valid = cam.project_base(np.array([c + [0, 0, 2.0], c + [1.0, 0, 0], c + [0, 1.0, 0]]))
    assert np.allclose(px[0], [cam.cx, cam.cy], atol=1e-9)
    assert np.allclose(px[1], [cam.cx + cam.radius_px, cam.cy], atol=1e-9)
    assert np.allclose(px[2], [cam.cx, cam.cy + cam.radius_px], atol=1e-9)
    a = math.radians(92.5)
    px2, valid2 = cam.project_camera(np.array([[math.sin(a), 0, math.cos(a)], [math.sin(1.7), 0, math.cos(1.7)]]))
    assert px2[0, 0] - cam.cx == pytest.approx(cam.radius_px * 92.5 / 90.0, abs=1e-9)
    assert valid2.tolist() == [True, False]     # 1.7 rad = 97.4 deg is outside a 185 deg lens


def test_circle_mask_matches_field_of_view(cam):
    m = cam.circle_mask()
    r_max = cam.radius_px * 92.5 / 90
    assert m[int(cam.cy), int(cam.cx)]
    assert not m[0, 0]
    expected = math.pi * r_max ** 2
    # the circle is clipped by the 480 px image height: count only inside the image
    assert 0.80 * expected < m.sum() < expected


def test_panorama_map_matches_analytic_model(cam):
    pano = PanoramaMaps.build(cam, width=360, height=90)
    i, j = 45, 123
    theta = pano.column_to_azimuth(j)
    alpha = pano.row_to_incidence(i)
    expected = cam.bearing_to_pixel(theta, alpha)
    assert pano.map_x[i, j] == pytest.approx(expected[0], abs=1e-3)
    assert pano.map_y[i, j] == pytest.approx(expected[1], abs=1e-3)
    assert pano.azimuth_to_column(theta) == pytest.approx(j, abs=1e-9)
    assert pano.incidence_to_row(alpha) == pytest.approx(i, abs=1e-9)


def test_panorama_unwarp_keeps_an_upright_stroke_upright(cam):
    # a radial stroke in the fisheye image (a person) becomes a vertical stroke in the panorama
    img = np.zeros((cam.height, cam.width), np.uint8)
    for az in (0.3, 2.0, -2.5):
        for a in np.linspace(math.radians(40), math.radians(88), 200):
            u, v = cam.bearing_to_pixel(az, a)
            img[int(round(v)), int(round(u))] = 255
    pano = PanoramaMaps.build(cam, width=720, height=120)
    out = cv2.remap(img, pano.map_x, pano.map_y, cv2.INTER_LINEAR)
    for az in (0.3, 2.0, -2.5):
        col = pano.azimuth_to_column(az)
        cols = np.nonzero(out[:, max(int(col) - 3, 0):int(col) + 4].max(axis=0))[0]
        assert len(cols) <= 4          # the stroke is at most a few columns wide: upright
    # and the inverse map sends panorama content back where it came from
    mx, my = pano.inverse_maps(cam)
    back = cv2.remap(out, mx, my, cv2.INTER_NEAREST)
    band = cam.circle_mask(math.radians(85), math.radians(45))
    overlap = ((back > 0) & (img > 0) & band).sum() / max(((img > 0) & band).sum(), 1)
    assert overlap > 0.6
