"""The speed work's rewrites give the previous code's results to the bit.

Each test keeps the previous implementation (``_ref_*``) and compares on
random inputs, including the corner cases the rewrite had to respect
(negative means after a relight, float64 inputs, repeated calls reusing
buffers, different shapes)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from safetyd.perception.illumination import Relighter, fill_blocks, relight


def _ref_relight(mu, crop, known, block=16, black_levels=np.arange(0.0, 33.0, 1.0)):
    h, w = known.shape
    bw, bh = max(1, w // block), max(1, h // block)
    m = (known > 0).astype(np.float32)
    n = crop.astype(np.float32)

    def mean(a):
        return cv2.resize(a, (bw, bh), interpolation=cv2.INTER_AREA).astype(np.float64)

    c = mean(m)[..., None]
    mk = m[..., None]
    S_m, S_n = mean(mu * mk), mean(n * mk)
    S_mm, S_nn, S_mn = mean(mu * mu * mk), mean(n * n * mk), mean(mu * n * mk)
    ok = (c[..., 0] > 0.2)
    if not np.any(ok):
        return mu.copy()
    b = black_levels[:, None, None, None]
    Sxx = S_mm - 2 * b * S_m + b * b * c
    Syy = S_nn - 2 * b * S_n + b * b * c
    Sxy = S_mn - b * (S_m + S_n) + b * b * c
    resid = Syy - Sxy ** 2 / np.maximum(Sxx, 1e-9)
    total = np.where(ok[None, :, :, None], resid, 0.0).sum(axis=(1, 2, 3))
    k = int(np.argmin(total))
    b0 = float(black_levels[k])
    G = (Sxy[k] / np.maximum(Sxx[k], 1e-9)).astype(np.float32)
    G = fill_blocks(G, ok)
    G_full = cv2.resize(G, (w, h), interpolation=cv2.INTER_LINEAR)
    return (b0 + G_full * (mu - b0)).astype(np.float32)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("seed", range(6))
def test_relighter_gives_relight_of_the_previous_code_to_the_bit(seed):
    rng = np.random.default_rng(seed)
    r = Relighter()
    for shape in ((120, 163), (120, 163), (64, 80), (120, 163)):        # buffers reused, reshaped, reused
        h, w = shape
        mu = cv2.GaussianBlur(rng.uniform(-20, 240, (h, w, 3)).astype(np.float32), (0, 0), 2)   # some < 0
        mu[rng.random((h, w)) < 0.05] = -0.0
        full = rng.integers(0, 256, (h, w + 7, 3), dtype=np.uint8)
        crop = full[:, 3:3 + w]                                          # a view, as the pipeline's
        known = np.where(rng.random((h, w)) < rng.uniform(0.1, 0.9), 255, 0).astype(np.uint8)
        known[: h // 2, : w // 3] = 0                                    # blocks with nothing known
        ref = _ref_relight(mu, crop, known)
        assert _same(r(mu, crop, known), ref)
        assert _same(relight(mu, crop, known), ref)
        assert np.array_equal(r.frame, crop.astype(np.float32))
        assert _same(relight(mu.astype(np.float64), crop, known), _ref_relight(mu.astype(np.float64), crop, known))
    none = np.zeros((64, 80), np.uint8)                                  # nothing known: the old mean
    mu = rng.uniform(0, 255, (64, 80, 3)).astype(np.float32)
    assert _same(r(mu, crop[:64, :80], none), mu)


def _ref_gradient_on(grey, pts, reduce=np.mean):
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
    return float(reduce(np.hypot(gx[pts[:, 1], pts[:, 0]], gy[pts[:, 1], pts[:, 0]])))


@pytest.mark.parametrize("seed", range(4))
def test_outline_gradient_from_the_neighbours_is_cv2_sobel_to_the_bit(seed):
    from safetyd.perception.foreground import _gradient_on
    rng = np.random.default_rng(seed)
    for _ in range(50):
        h, w = rng.integers(3, 60, 2)
        grey = rng.integers(0, 256, (h, w), dtype=np.uint8)
        if rng.random() < 0.5:
            grey = cv2.GaussianBlur(grey, (0, 0), 1.5)
        pts = np.stack([rng.integers(1, w - 1, 40), rng.integers(1, h - 1, 40)], axis=1)
        for reduce in (np.mean, np.median):
            assert _gradient_on(grey, pts, reduce) == _ref_gradient_on(grey, pts, reduce)
        view = rng.integers(0, 256, (h, w + 5), dtype=np.uint8)[:, 2:2 + w]          # not contiguous
        assert _gradient_on(view, pts) == _ref_gradient_on(np.ascontiguousarray(view), pts)


def test_colour_codes_of_the_masked_pixels_are_the_patch_codes_there():
    from safetyd.perception.foreground import _colour_codes
    rng = np.random.default_rng(3)
    patch = rng.integers(0, 256, (30, 41, 3), dtype=np.uint8)
    sel = rng.random((30, 41)) < 0.3
    q = (patch >> 4).astype(np.intp)
    ref = ((q[..., 0] << 8) | (q[..., 1] << 4) | q[..., 2])[sel]
    assert np.array_equal(_colour_codes(patch[sel]), ref)
    assert np.array_equal(_colour_codes(patch)[sel], ref)


def test_gate_rows_are_the_scalar_position_distances():
    import math
    from safetyd.perception.patterns import PatternTracker, TrackedPattern
    rng = np.random.default_rng(5)
    t = PatternTracker(pano=None, memory=10)
    for _ in range(200):
        o = TrackedPattern(1, float(rng.uniform(-4, 4)), float(rng.normal(0, 0.1)), lost=int(rng.integers(0, 12)))
        az = [float(a) for a in rng.uniform(-math.pi, math.pi, 7)] + [o.azimuth, o.azimuth + math.pi, -math.pi, math.pi]
        assert t._d_pos_row(o, az) == [t._d_pos(o, a) for a in az]
