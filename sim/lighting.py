"""Global illumination and the camera's sensor response.

The illumination level L(t) (1.0 nominal) follows the scenario's events:
a step jumps to the new level at t, a ramp moves linearly over duration_s.

A frame rendered at nominal light, n0 (grey levels), is turned into the
delivered frame as

    n = clip(b + (n0 - b) * L^(gamma_x) + noise,  0, 255)
    gamma_x = 1 + g * m(x)          m: smooth per-camera field in [-1, 1]

so a light switched off darkens the image, but unevenly (regions nearer a
switched lamp lose more), with a black level b; Gaussian sensor noise of
sigma grey levels is always present.  Noise comes from a per-camera bank
of pre-drawn noise images picked with a seeded generator, so frames are
reproducible bit for bit and generating noise costs no more than an add.
"""

from __future__ import annotations

import math

import cv2
import numpy as np


BLACK_LEVEL = 6.0
GAIN_VARIATION = 0.35
NOISE_BANK = 4
NOISE_ROWS = 48


def level_at(events, t: float, initial: float = 1.0) -> float:
    """Illumination level at time t from events sorted by time."""
    level = float(initial)
    for ev in sorted(events, key=lambda e: e.t):
        if t < ev.t:
            break
        if ev.duration_s and ev.duration_s > 0 and t < ev.t + ev.duration_s:
            w = (t - ev.t) / ev.duration_s
            return level + w * (ev.level - level)
        level = float(ev.level)
    return level


class SensorModel:
    """Lighting response and noise of one camera.

    apply(n0 (H, W, 3) uint8, level, frame_index, extra_sigma) -> (H, W, 3) uint8

    The noise bank holds NOISE_BANK images of N(0, sigma^2) a few rows taller
    than the frame; frame n takes field j = (a n + b) mod F of the
    F = NOISE_BANK * (NOISE_ROWS + 1) (bank, row offset) views, added or
    subtracted, with a, b seeded and gcd(a, F) = 1: any two frames fewer than
    F frame indices apart get different noise, so a static scene never gives
    two identical frames (a live sensor never does; perception's frozen test
    relies on it).
    """

    def __init__(self, shape_hw: tuple[int, int], seed: int, camera_index: int, sigma: float,
                 circle: np.ndarray | None = None):
        H, W = shape_hw
        self._seed = (int(seed), int(camera_index))
        rng = np.random.default_rng([int(seed), int(camera_index), 0x5E45])
        # m(x): a few random low-frequency cosines, normalised to [-1, 1]
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        m = np.zeros((H, W), dtype=np.float32)
        for _ in range(4):
            kx, ky = rng.uniform(-2.5, 2.5, size=2) * np.pi / max(H, W)
            ph = rng.uniform(0, 2 * np.pi)
            m += np.cos(kx * xx + ky * yy + ph).astype(np.float32)
        m /= max(float(np.abs(m).max()), 1e-6)
        self.gamma = np.repeat((1.0 + GAIN_VARIATION * m)[:, :, None], 3, axis=2)   # (H, W, 3)
        self.sigma = float(sigma)
        self.bank = (self.sigma * rng.standard_normal((NOISE_BANK, H + NOISE_ROWS, W, 3),
                                                      dtype=np.float32)).astype(np.float32)
        self.shape = (H, W)
        self.n_fields = NOISE_BANK * (NOISE_ROWS + 1)
        a = int(rng.integers(1, self.n_fields))
        while math.gcd(a, self.n_fields) != 1:
            a += 1
        self._a, self._b = a, int(rng.integers(self.n_fields))
        self.circle = None if circle is None else circle.astype(np.uint8)
        self._gain_cache: tuple[float, np.ndarray] | None = None

    def _gain(self, level: float) -> np.ndarray:
        """(H, W, 3) float32: L^(gamma_x)."""
        if self._gain_cache is None or self._gain_cache[0] != level:
            if level > 0:
                g = np.power(np.float32(level), self.gamma).astype(np.float32)
            else:
                g = np.zeros_like(self.gamma)
            self._gain_cache = (level, g)
        return self._gain_cache[1]

    def apply(self, n0: np.ndarray, level: float, frame_index: int, extra_sigma: float = 0.0) -> np.ndarray:
        j = self._a * int(frame_index) + self._b
        k, off = divmod(j % self.n_fields, NOISE_ROWS + 1)
        subtract = (j // self.n_fields) % 2 == 1
        H = self.shape[0]
        noise = self.bank[k, off:off + H]                  # a contiguous view
        if level == 1.0:
            x = n0.astype(np.float32)
        else:
            # n = b + (n0 - b) L^gamma_x
            x = cv2.multiply(n0.astype(np.float32) - BLACK_LEVEL, self._gain(level))
            x += BLACK_LEVEL
        if extra_sigma > 0:
            # heavy noise: fresh draws, so the bank's structure does not show
            rng = np.random.default_rng([*self._seed, int(frame_index)])
            x += extra_sigma * rng.standard_normal(n0.shape, dtype=np.float32)
        # saturating, rounding conversion to uint8 (-N(0, s^2) is N(0, s^2) too)
        out = (cv2.subtract if subtract else cv2.add)(x, noise, dtype=cv2.CV_8U)
        if self.circle is not None:
            out = cv2.bitwise_and(out, out, mask=self.circle)
        return out
