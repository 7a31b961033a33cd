"""sim.ground_truth.segment_distances on coordinates (``_dot3``) is the stacked-array
computation it replaced, value for value (signs of zeros included)."""

import itertools

import numpy as np

from sim.ground_truth import _clip, _dot3, segment_distances


def _stacked(p0, p1, q0, q1):
    """The previous segment_distances, verbatim: (N, M, 3) arrays and sums over the last axis."""
    d1 = (p1 - p0)[:, None, :]
    d2 = (q1 - q0)[None, :, :]
    r = p0[:, None, :] - q0[None, :, :]
    a = (d1 * d1).sum(axis=-1)
    e = (d2 * d2).sum(axis=-1)
    b = (d1 * d2).sum(axis=-1)
    c = (d1 * r).sum(axis=-1)
    f = (d2 * r).sum(axis=-1)
    eps = 1e-12
    den = a * e - b * b
    den_ok = den > eps
    if den_ok.all():
        s = _clip((b * f - c * e) / den, 0.0, 1.0)
    else:
        s = np.where(den_ok, _clip((b * f - c * e) / np.where(den_ok, den, 1.0), 0.0, 1.0), 0.0)
    e_ok = e > eps
    e_all = bool(e_ok.all())
    t = (b * s + f) / e if e_all else np.where(e_ok, (b * s + f) / np.where(e_ok, e, 1.0), 0.0)
    a_ok = a > eps
    a_all = bool(a_ok.all())
    a_safe = a if a_all else np.where(a_ok, a, 1.0)
    t_lo = t < 0.0
    if t_lo.any():
        s = np.where(t_lo, _clip(-c / a_safe, 0.0, 1.0), s)
    t_hi = t > 1.0
    if t_hi.any():
        s = np.where(t_hi, _clip((b - c) / a_safe, 0.0, 1.0), s)
    t = _clip(t, 0.0, 1.0)
    if not e_all:
        s = np.where(e_ok, s, _clip(-c / a_safe, 0.0, 1.0))
    if not a_all:
        s = np.where(a_ok, s, 0.0)
        t = np.where(a_ok, t, np.where(e_ok, _clip(f / np.where(e_ok, e, 1.0), 0.0, 1.0), 0.0))
    diff = r + s[..., None] * d1 - t[..., None] * d2
    return np.sqrt((diff * diff).sum(axis=-1))


def _identical(x, y):
    """The same values, the same zeros (signs) and NaNs in the same places (a NaN's sign bit, which
    depends on which operand's NaN an addition passes on, is not compared: nothing reads it)."""
    num = ~np.isnan(x)
    return (x.shape == y.shape and x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True)
            and np.array_equal(np.signbit(x[num]), np.signbit(y[num])))


def test_dot3_is_numpys_sum_over_a_length_3_axis():
    vals = [-0.0, 0.0, 1.5, -2.25, 3e-310, -1e-320, 1e308, -1e308, np.inf, -np.inf, np.nan]
    X = np.array(list(itertools.product(vals, repeat=3)))
    rng = np.random.default_rng(3)
    R = rng.standard_normal((20000, 3)) * 10.0 ** rng.integers(-12, 12, (20000, 3))
    with np.errstate(all="ignore"):
        for A in (X, R, np.ascontiguousarray(np.broadcast_to(R[:50, None, :], (50, 7, 3)))):
            assert _identical(_dot3(np.moveaxis(A, -1, 0), np.ones(3)), A.sum(axis=-1))
            B = A[::-1].copy()
            assert _identical(_dot3(np.moveaxis(A, -1, 0), np.moveaxis(B, -1, 0)), (A * B).sum(axis=-1))


def test_segment_distances_identical_to_the_stacked_computation():
    rng = np.random.default_rng(11)
    for trial in range(300):
        n, m = int(rng.integers(1, 40)), int(rng.integers(1, 15))
        scale = 10.0 ** rng.integers(-3, 3)
        p0, p1 = rng.normal(size=(n, 3)) * scale, rng.normal(size=(n, 3)) * scale
        q0, q1 = rng.normal(size=(m, 3)) * scale, rng.normal(size=(m, 3)) * scale
        # degenerate cases: points, spheres, parallel and collinear segments, shared end points,
        # exact zeros (signed), axis-aligned segments, and now and then a NaN or an inf
        if n > 2:
            p1[0] = p0[0]
            p0[1] = q0[0]
            p1[2] = p0[2] + (q1[0] - q0[0])
        if m > 1:
            q1[1] = q0[1]
        if trial % 5 == 0:
            p0[:, 2] = -0.0
            q0[:, 2] = 0.0
            q1[:, :2] = q0[:, :2]
        if trial % 17 == 0:
            p0[-1, 0] = np.nan
        if trial % 23 == 0:
            q1[-1, 1] = np.inf
        with np.errstate(all="ignore"):
            assert _identical(segment_distances(p0, p1, q0, q1), _stacked(p0, p1, q0, q1)), trial
