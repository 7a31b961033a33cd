"""The chord correction of a partly hidden mark sphere (safetyd.servo.mark._chord_correction),
on exact coverage images of a disc (or a fisheye-stretched ellipse) cut by a chord."""

import math

import numpy as np
import pytest

from safetyd.servo.mark import _chord_correction, disc_cut_offset


def _cut_ellipse(radius, stretch, theta, normal, f, n=64):
    """Coverage image (20 x 20 image pixels, n x n samples each) of an ellipse centred at
    (10, 10), radius ``radius`` along the radial direction theta and ``radius * stretch``
    across it, keeping the part on the ``normal`` side (radial/tangential frame, scaled back
    to a disc) of a chord that leaves the fraction f; returns (weights (20, 20), centre)."""
    d = (np.arange(20 * n) + 0.5) / n - 0.5                   # sample positions, pixel i at i
    x, y = np.meshgrid(d, d)
    c, s = math.cos(theta), math.sin(theta)
    ru = ((x - 10) * c + (y - 10) * s) / radius
    tu = (-(x - 10) * s + (y - 10) * c) / (radius * stretch)
    # chord at distance h from the centre (in radii): a cut disc keeps f of its area
    hs = np.linspace(-1, 1, 4001)
    frac = (np.arccos(hs) - hs * np.sqrt(1 - hs ** 2)) / math.pi   # area on the far side of h
    h = float(np.interp(f, frac[::-1], hs[::-1]))
    inside = (ru ** 2 + tu ** 2 <= 1) & (ru * normal[0] + tu * normal[1] >= h)
    w = inside.reshape(20, n, 20, n).mean(axis=(1, 3))
    return w, np.array([10.0, 10.0])


def _moments(w):
    ys, xs = np.mgrid[0:w.shape[0], 0:w.shape[1]].astype(float)
    m = w.sum()
    cx, cy = (w * xs).sum() / m, (w * ys).sum() / m
    cov = np.array([[(w * (xs - cx) ** 2).sum(), (w * (xs - cx) * (ys - cy)).sum()],
                    [(w * (xs - cx) * (ys - cy)).sum(), (w * (ys - cy) ** 2).sum()]]) / m
    return np.array([cx, cy]), cov


@pytest.mark.parametrize("f,alpha,phi", [(0.5, 0.05, 0.4), (0.35, 0.05, 2.0), (0.7, 0.05, -1.2),
                                         (0.55, 1.2, 0.9), (0.45, 1.45, -2.5)])
def test_chord_correction_recovers_the_centre_with_a_wrong_predicted_direction(f, alpha, phi):
    radius, theta = 4.0, 0.7                      # ~4 px: a sphere at 1.1-1.4 m
    stretch = alpha / math.sin(alpha)
    normal = np.array([math.cos(phi), math.sin(phi)])   # the visible side, lens-normalised frame
    w, centre = _cut_ellipse(radius, stretch, theta, normal, f)
    cen, cov = _moments(w)
    area = math.pi * radius ** 2 * stretch          # the whole sphere's image
    f_obs = w.sum() / area
    assert f_obs == pytest.approx(f, abs=0.01)
    # the occlusion model's offset: the right side, but 35 degrees off
    c, s = math.cos(theta), math.sin(theta)
    Rm = np.array([[c, s], [-s, c]])
    wrong = np.array([math.cos(phi + 0.6), math.sin(phi + 0.6)])
    offset_img = Rm.T @ (wrong * np.array([1.0, stretch]))
    corr = _chord_correction(cov, offset_img, f_obs, area, theta, alpha)
    err_shape = np.linalg.norm(cen - corr - centre)
    # the same size along the predicted direction (the rule used above chord_from_shape_below)
    along = offset_img / np.linalg.norm(offset_img) * disc_cut_offset(f_obs) * math.sqrt(area / math.pi)
    err_pred = np.linalg.norm(cen - along - centre)
    assert err_shape < 0.03 * radius, (err_shape, err_pred)
    assert err_shape < 0.1 * err_pred, (err_shape, err_pred)
