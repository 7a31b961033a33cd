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
