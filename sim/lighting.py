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
reproducible bit for bit and generating noise costs no more than a copy.
"""

from __future__ import annotations

import numpy as np

from sim.spec import LightEvent

BLACK_LEVEL = 6.0
GAIN_VARIATION = 0.35
NOISE_BANK = 6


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
    """

    def __init__(self, shape_hw: tuple[int, int], seed: int, camera_index: int, sigma: float):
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
        self.gamma = (1.0 + GAIN_VARIATION * m)[:, :, None]       # (H, W, 1)
        self.sigma = float(sigma)
        self.bank = (rng.standard_normal((NOISE_BANK, H, W, 3), dtype=np.float32))
        self.shape = (H, W)
        self._gain_cache: tuple[float, np.ndarray] | None = None

    def _gain(self, level: float) -> np.ndarray:
        if self._gain_cache is None or self._gain_cache[0] != level:
            g = np.power(np.float32(max(level, 0.0)), self.gamma).astype(np.float32) if level > 0 \
                else np.zeros_like(self.gamma)
            self._gain_cache = (level, g)
        return self._gain_cache[1]

    def apply(self, n0: np.ndarray, level: float, frame_index: int, extra_sigma: float = 0.0) -> np.ndarray:
        rng = np.random.default_rng([*self._seed, int(frame_index)])
        k = int(rng.integers(NOISE_BANK))
        shift = int(rng.integers(self.shape[0] * self.shape[1]))
        noise = np.roll(self.bank[k].reshape(-1, 3), shift, axis=0).reshape(n0.shape)
        sigma = self.sigma + float(extra_sigma)
        x = (n0.astype(np.float32) - BLACK_LEVEL) * self._gain(level) + BLACK_LEVEL
        x += sigma * noise + 0.5                    # + 0.5: round, not truncate
        if extra_sigma > 0:
            # heavy noise: fresh draws as well, so the bank's structure does not show
            x += extra_sigma * rng.standard_normal(n0.shape, dtype=np.float32)
        np.clip(x, 0, 255, out=x)
        return x.astype(np.uint8)
