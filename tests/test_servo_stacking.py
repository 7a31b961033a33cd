"""Twist transformation, stacked multi-camera Jacobian against finite differences,
and the control law (wrapping of theta errors, exponential decrease)."""

import math

import numpy as np
import pytest

from safetyd import geometry
from safetyd.geometry import wrap_angle
from safetyd.servo import control, interaction, stacking
from safetyd.servo.twist import exp_twist, log_pose, twist_transform

CAMS = [geometry.pose_rpy([-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
        geometry.pose_rpy([1.0, 0.2, 0.1], [0.1, -0.2, 2.5]),       # an arbitrary tilted, turned camera
        geometry.pose_rpy([0.0, -0.8, 0.3], [0.4, 0.3, -1.0])]
P_E = np.array([[0.0, 0.0, 0.0], [0.15, 0.0, 0.0], [0.0, 0.1, 0.0], [-0.1, -0.05, 0.0], [0.05, -0.1, 0.05]])


def test_twist_transform_moves_points_consistently():
    rng = np.random.default_rng(3)
    X_AB = geometry.pose_rpy(rng.normal(size=3), rng.normal(size=3))
    V_B = rng.normal(size=6)
    p_B = rng.normal(size=3)
    # velocity of a body point: in B, p_dot = v + w x p; the same point seen in A
    pdot_B = V_B[:3] + np.cross(V_B[3:], p_B)
    V_A = twist_transform(X_AB) @ V_B
    p_A = geometry.transform_points(X_AB, p_B)
    np.testing.assert_allclose(V_A[:3] + np.cross(V_A[3:], p_A), X_AB[:3, :3] @ pdot_B, atol=1e-12)


def test_exp_and_log_are_inverse():
    xi = np.array([0.3, -0.2, 0.5, 0.7, -1.1, 0.4])
    np.testing.assert_allclose(log_pose(exp_twist(xi)), xi, atol=1e-12)
    np.testing.assert_allclose(exp_twist(np.zeros(6)), np.eye(4))


@pytest.mark.parametrize("kind,k", [("uv", 1.0), ("uv", interaction.pixel_scale(235)),
                                    ("rtheta", 1.0), ("rtheta", interaction.pixel_scale(235))])
def test_stacked_jacobian_matches_finite_differences(kind, k):
    X_BE = geometry.pose_rpy([0.2, -0.4, 1.1], [0.5, -0.3, 0.9])
    st = stacking.stack(CAMS, X_BE, P_E, kind, k)
    assert st.valid.all() and st.J.shape == (2 * 5 * 3, 6)
    h = 1e-6
    J_fd = np.zeros_like(st.J)
    for j in range(6):
        xi = np.zeros(6)
        xi[j] = h
        sp = stacking.stack(CAMS, X_BE @ exp_twist(xi), P_E, kind, k).s
        sm = stacking.stack(CAMS, X_BE @ exp_twist(-xi), P_E, kind, k).s
        J_fd[:, j] = control.feature_error(sp, sm, st.is_angle) / (2 * h)
    scale = np.maximum(np.abs(J_fd), 1e-3 * np.abs(J_fd).max(axis=1, keepdims=True))
    assert (np.abs(st.J - J_fd) / scale).max() < 1e-6


def test_points_outside_the_field_of_view_are_invalid():
    X_BE = geometry.pose(np.eye(3), [-1.0, 0.0, -0.5])            # below the left camera
    st = stacking.stack(CAMS[:1], X_BE, P_E, "uv", 1.0, max_incidence=math.radians(92.5))
    assert not st.valid.any()
    assert (st.J == 0).all()


def test_theta_row_dropped_on_the_optical_axis():
    X_BE = geometry.pose(np.eye(3), [-1.0, 0.0, 1.0])             # point 0 on the left camera's axis
    st = stacking.stack(CAMS[:1], X_BE, P_E, "rtheta", 1.0)
    assert not st.valid[1] and not st.valid[0]     # exactly on the axis: r row undefined too
    assert st.valid[2:].all()


def test_theta_error_is_wrapped():
    e = control.feature_error(np.array([0.1, math.radians(-170)]), np.array([0.0, math.radians(170)]),
                              np.array([False, True]))
    assert e[0] == pytest.approx(0.1)
    assert e[1] == pytest.approx(math.radians(20))
    assert control.feature_error(np.array([0.0]), np.array([-math.pi]), np.array([True]))[0] == pytest.approx(math.pi)


def test_control_law_gives_exponential_decrease_of_a_square_task():
    rng = np.random.default_rng(1)
    J = rng.normal(size=(6, 6))
    e = rng.normal(size=6)
    V = control.control_law(J, e, 0.5)
    np.testing.assert_allclose(J @ V, -0.5 * e, atol=1e-12)


def test_control_law_ignores_invalid_rows():
    J = np.vstack([np.eye(6), np.full((1, 6), np.nan)])
    e = np.concatenate([np.ones(6), [np.nan]])
    valid = np.array([True] * 6 + [False])
    np.testing.assert_allclose(control.control_law(J, e, 2.0, valid), -2.0 * np.ones(6))
    assert (control.control_law(J[:0], e[:0], 1.0) == 0).all()
