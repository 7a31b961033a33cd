"""Initial background model with people in view (the paper's "without any
restrictions").

A person standing or walking in view while the model is built must not end
up in it: a running average started on the first frame keeps them as a
ghost forever, because the selective update never touches foreground pixels.
Instead the model starts as the per-pixel temporal median of ``n_samples``
frames taken every ``every`` frames:

    mu_ij = median_k n_ij(t_k),   k = 1 .. n_samples

which is the background wherever the pixel showed background in more than
half of the samples, i.e. wherever nobody stood on it for more than half of
the window (``n_samples * every`` frames).  What a person standing still for
longer leaves behind is a ghost, removed later by the frame-level ghost test
(safetyd.perception.foreground, point 4).

The arm's own pixels are not samples of the background: a sample keeps, under
the arm's mask, the value the pixel had in the previous sample.  Pixels the
arm covered in every sample (``never_seen``) have no background yet; they
take the value they show when the arm first uncovers them.

The median is taken with a sorting network of element-wise min/max (Batcher's
odd-even merge sort), so building the model costs a few milliseconds of SIMD
work rather than a sort per pixel.

The spread starts at the sensor noise estimated from consecutive frames,
sigma_n = median|n_t - n_{t-1}| / (0.6745 sqrt 2), floored later by the model.
"""

from __future__ import annotations

import math

import cv2
import numpy as np


def batcher_pairs(n: int) -> list[tuple[int, int]]:
    """Comparators (i, j), i < j, of Batcher's odd-even merge sort for n a
    power of two: after applying min to i and max to j in order, the inputs
    are sorted."""
    pairs: list[tuple[int, int]] = []
    p = 1
    while p < n:
        k = p
        while k >= 1:
            for j in range(k % p, n - k, 2 * k):
                for i in range(min(k, n - j - k)):
                    if (i + j) // (2 * p) == (i + j + k) // (2 * p):
                        pairs.append((i + j, i + j + k))
            k //= 2
        p *= 2
    return pairs


def median_network(samples: list[np.ndarray]) -> np.ndarray:
    """Element-wise lower median of a power-of-two number of same-shaped
    uint8 arrays (sorts ``samples`` in place)."""
    n = len(samples)
    if n & (n - 1):
        raise ValueError("median_network needs a power-of-two number of samples")
    tmp = np.empty_like(samples[0])
    for i, j in batcher_pairs(n):
        cv2.min(samples[i], samples[j], tmp)
        cv2.max(samples[i], samples[j], samples[j])
        samples[i], tmp = tmp, samples[i]
    return samples[(n - 1) // 2]


class MedianInitialiser:
    """Collects samples of a (h, w, 3) crop and returns the median model."""

    def __init__(self, shape: tuple[int, int], n_samples: int = 16, every: int = 3):
        if n_samples < 2 or n_samples & (n_samples - 1):
            raise ValueError("n_samples must be a power of two >= 2")
        self.shape = shape
        self.n_samples = int(n_samples)
        self.every = int(every)
        self._samples = [np.zeros(shape + (3,), np.uint8) for _ in range(self.n_samples)]
        self.never_seen = np.zeros(shape, np.uint8)       # 255 where the arm covered every sample
        self.reset()

    def reset(self) -> None:
        self._k = 0
        self._frames = 0
        self._noise: list[float] = []
        self._prev: np.ndarray | None = None
        self.never_seen.fill(255)

    @property
    def progress(self) -> float:
        return self._k / self.n_samples

    @property
    def frames_needed(self) -> int:
        return (self.n_samples - 1) * self.every + 1

    def add(self, crop: np.ndarray, not_arm: np.ndarray, roi_mask: np.ndarray) -> bool:
        """Offer one frame (crop (h, w, 3) uint8; ``not_arm`` (h, w) uint8 is
        nonzero off the arm).  True when enough samples are collected."""
        if self._prev is not None and len(self._noise) < 8:
            d = cv2.absdiff(crop[::4, ::4], self._prev[::4, ::4])
            sel = roi_mask[::4, ::4] > 0
            self._noise.append(float(np.median(d[sel])))
        self._prev = crop
        if self._frames % self.every == 0 and self._k < self.n_samples:
            s = self._samples[self._k]
            cv2.subtract(self.never_seen, not_arm, self.never_seen)
            if self._k == 0:
                s[...] = crop
            else:
                s[...] = self._samples[self._k - 1]
                cv2.copyTo(crop, not_arm, s)          # the arm's pixels keep the previous sample
            self._k += 1
        self._frames += 1
        return self._k >= self.n_samples

    def result(self) -> tuple[np.ndarray, float]:
        """(mu (h, w, 3) uint8, sigma_n) once ``add`` returned True."""
        mu = median_network(list(self._samples)).copy()
        # sigma_n = median|dn| / (0.6745 sqrt 2)
        sigma = (float(np.median(self._noise)) if self._noise else 0.0) / (0.6745 * math.sqrt(2.0))
        return mu, sigma
