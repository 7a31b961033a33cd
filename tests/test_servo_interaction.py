"""Interaction matrices against finite differences of the equidistant projection,
over the whole 185 degree field, and the printed eqs. (2), (3) against both."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from safetyd.geometry import wrap_angle
from safetyd.servo import interaction as I

R_PX = 235.0
K_PX = I.pixel_scale(R_PX)
FOV_HALF = math.radians(92.5)


def field_points(n_alpha=40, n_theta=24, alpha_min=1e-3):
    """Camera-frame points covering incidence [alpha_min, 92.5 deg], every azimuth, several distances."""
    pts = []
    for i, a in enumerate(np.linspace(alpha_min, FOV_HALF, n_alpha)):
        for j, t in enumerate(np.linspace(-math.pi, math.pi, n_theta, endpoint=False) + 0.05):
            rho = 0.3 + 2.7 * ((i * 7 + j * 3) % 11) / 10.0
            pts.append(rho * np.array([math.sin(a) * math.cos(t), math.sin(a) * math.sin(t), math.cos(a)]))
    return np.array(pts)


def moved(p, j, h):
    """Point p moved by the object twist h e_j (exact: pure translation or pure rotation about the origin)."""
    if j < 3:
        d = np.zeros(3)
        d[j] = h
        return p + d
    w = np.zeros(3)
    w[j - 3] = h
    return Rotation.from_rotvec(w).apply(p)


def fd_matrix(feature, p, h, angle_row=None):
    """(2, 6) central finite differences of feature(p) (2,) under object twists;
    the step shrinks with the incidence so that it stays small against the
    point's distance from the optical axis."""
    L = np.zeros((2, 6))
    a = I.spherical(p)[0][0]
    rho = np.linalg.norm(p)
    for j in range(6):
        hj = h * min(1.0, max(a, 1e-3)) * (rho if j < 3 else 1.0)
        d = feature(moved(p, j, hj)) - feature(moved(p, j, -hj))
        if angle_row is not None:
            d[angle_row] = wrap_angle(d[angle_row])
        L[:, j] = d / (2 * hj)
    return L


def assert_close(L, Lfd, rel=1e-6):
    """Every entry within rel of the finite difference (relative to the entry, or to
    the row's largest entry where the entry itself is zero)."""
    scale = np.maximum(np.abs(Lfd), 1e-3 * np.abs(Lfd).max(axis=1, keepdims=True))
    err = np.abs(L - Lfd) / scale
    assert err.max() <= rel, (err.max(), L, Lfd)
    return err.max()


@pytest.mark.parametrize("k", [1.0, K_PX], ids=["normalised", "pixels"])
def test_uv_matches_finite_differences_over_whole_field(k):
    worst = 0.0
    for p in field_points():
        s = I.features_uv(p, k)
        _, _, rho = I.spherical(p)
        L = I.interaction_uv(s, rho, k)[0]
        Lfd = fd_matrix(lambda q: I.features_uv(q, k)[0], p, 1e-4)
        worst = max(worst, assert_close(L, Lfd))
    assert worst < 1e-6


@pytest.mark.parametrize("k", [1.0, K_PX], ids=["normalised", "pixels"])
def test_rtheta_matches_finite_differences_over_whole_field(k):
    for p in field_points(alpha_min=math.radians(1.0)):
        s = I.features_rtheta(p, k)
        a, _, rho = I.spherical(p)
        L = I.interaction_rtheta(s, rho, k)[0]
        Lfd = fd_matrix(lambda q: I.features_rtheta(q, k)[0], p, 1e-4, angle_row=1)
        assert_close(L, Lfd)


def test_camera_twist_is_the_negative():
    p = np.array([[0.3, -0.2, 1.1]])
    a, t, rho = I.spherical(p)
    s = I.features_uv(p)
    np.testing.assert_array_equal(I.interaction_uv(s, rho, camera_twist=True), -I.interaction_uv(s, rho))
    # camera moving by +h e_x sees the point at p - h e_x
    h = 1e-6
    d = (I.features_uv(p - [h, 0, 0]) - I.features_uv(p + [h, 0, 0])) / (2 * h)
    np.testing.assert_allclose(I.interaction_uv(s, rho, camera_twist=True)[0, :, 0], d[0], rtol=1e-7)


def test_uv_on_the_optical_axis_is_the_pinhole_limit():
    rho = 1.7
    L0 = I.interaction_uv(np.zeros((1, 2)), rho)[0]
    expected = np.array([[1 / rho, 0, 0, 0, 1, 0], [0, 1 / rho, 0, -1, 0, 0]])
    np.testing.assert_allclose(L0, expected, atol=1e-15)
    # and finite differences at the axis agree (u, v are smooth there)
    Lfd = fd_matrix(lambda q: I.features_uv(q)[0], np.array([0.0, 0.0, rho]), 1e-2)
    np.testing.assert_allclose(L0, Lfd, atol=1e-8)
    # continuous approach: no jump between the series branch and the closed form
    for a in (1e-9, 1e-4, 0.999e-3, 1.001e-3, 1e-2):
        La = I.interaction_uv(np.array([[a * 0.6, a * 0.8]]), rho)[0]
        np.testing.assert_allclose(La, expected, atol=3 * a)


def test_rtheta_has_no_limit_on_the_axis():
    rho = 1.0
    # theta row grows as 1/alpha
    rows = [I.interaction_rtheta(np.array([[a, 0.3]]), rho, min_incidence=0.0)[0, 1, 1] for a in (1e-2, 1e-3)]
    assert rows[1] / rows[0] == pytest.approx(10.0, rel=1e-3)
    # r row limit depends on the direction of approach
    r_row = lambda t: I.interaction_rtheta(np.array([[1e-8, t]]), rho, min_incidence=0.0)[0, 0]
    np.testing.assert_allclose(r_row(0.0)[:2], [1, 0], atol=1e-12)
    np.testing.assert_allclose(r_row(math.pi / 2)[:2], [0, 1], atol=1e-12)
    # guarded: NaN theta row inside min_incidence, NaN r row exactly on the axis
    L = I.interaction_rtheta(np.array([[1e-4, 0.0], [0.0, 0.0]]), rho)
    assert np.isnan(L[0, 1]).all() and np.isfinite(L[0, 0]).all()
    assert np.isnan(L[1]).all()


def test_printed_eq2_is_right_with_normalised_r_and_object_twist():
    for p in field_points(n_alpha=12, n_theta=8, alpha_min=0.05):
        a, t, rho = I.spherical(p)
        u, v = a[0] * math.cos(t[0]), a[0] * math.sin(t[0])
        P = I.printed_eq2(u, v, a[0], a[0], rho[0])
        Lfd = fd_matrix(lambda q: I.features_uv(q)[0], p, 1e-4)
        assert_close(P, Lfd)


def test_printed_eq2_is_wrong_with_pixel_r():
    p = np.array([0.4, 0.3, 1.0])
    a, t, rho = I.spherical(p)
    r = K_PX * a[0]
    u, v = r * math.cos(t[0]), r * math.sin(t[0])
    P = I.printed_eq2(u, v, r, a[0], rho[0])
    Lfd = fd_matrix(lambda q: I.features_uv(q, K_PX)[0], p, 1e-4)
    ratio = P / Lfd
    # the w_z column (-v, u) does not mix r with trigonometric terms: right in any unit
    np.testing.assert_allclose(ratio[:, 5], 1.0, rtol=1e-6)
    # the v_z column is short by exactly the factor k = 2R/pi
    np.testing.assert_allclose(ratio[:, 2], 1.0 / K_PX, rtol=1e-6)
    # the r csc(alpha), r cot(alpha) terms are plainly wrong (here by factors 0.35 to 12.7, one sign flipped)
    assert np.all(np.abs(ratio[:, :2] - 1.0) > 0.3) and np.all(np.abs(ratio[:, 3:5] - 1.0) > 0.3)


def test_printed_eq3_is_right_with_normalised_r_depth_z_and_object_twist():
    for p in field_points(n_alpha=12, n_theta=8, alpha_min=0.05):
        a, t, rho = I.spherical(p)
        if abs(p[2]) < 1e-3:        # z = 0 at 90 degrees: eq. (3) is 0/0 there
            continue
        P = I.printed_eq3(a[0], t[0], p[2])
        Lfd = fd_matrix(lambda q: I.features_rtheta(q)[0], p, 1e-4, angle_row=1)
        assert_close(P, Lfd)


def test_printed_eq3_with_z_read_as_distance_is_wrong_off_axis():
    p = np.array([0.8, 0.0, 0.6])          # alpha = 53 deg
    a, t, rho = I.spherical(p)
    P = I.printed_eq3(a[0], t[0], rho[0])
    Lfd = fd_matrix(lambda q: I.features_rtheta(q)[0], p, 1e-6, angle_row=1)
    # translational part off by cos(alpha)
    assert P[0, 0] / Lfd[0, 0] == pytest.approx(math.cos(a[0]), rel=1e-6)
    assert P[1, 1] / Lfd[1, 1] == pytest.approx(math.cos(a[0]), rel=1e-6)
