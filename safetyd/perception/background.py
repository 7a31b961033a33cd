"""Pixel level: one Gaussian per pixel and colour channel (the paper's eq. 4).

Model
-----
Each ROI pixel (i, j) and channel c has a mean mu and a standard deviation
sigma.  A pixel n is foreground when, in any channel,

    |n - mu| > k sigma                                   (eq. 4)

sigma is estimated from the mean absolute deviation, which a running average
gives without squaring:  for a Gaussian E|n - mu| = sigma sqrt(2 / pi), so

    sigma = max(sqrt(pi / 2) E|n - mu|,  sigma_floor)

The floor matters: the model is updated only from background pixels, i.e.
values already within k sigma, so without it the spread estimate shrinks
until sensor noise becomes foreground.

Update (only where ``bg`` is set: pixels classified background and not
moving; the paper's selective update), learning rate rho:

    mu      <- (1 - rho) mu + rho n
    E|d|    <- (1 - rho) E|d| + rho |n - mu|

For speed the update is spread over ``n_bands`` horizontal bands of the crop,
one band per frame, each with the rate that ``n_bands`` frames of rho would
have had: rho_b = 1 - (1 - rho)^n_bands.  Every pixel is updated every
``n_bands`` frames and the cost per frame is constant.

Storage: mu and E|d| are float32 (h, w, 3); the classifier compares the
uint8 frame against a uint8 copy of mu and a uint8 threshold k sigma, with
OpenCV's saturating SIMD kernels (absdiff, compare), which is what makes the
per-frame cost a fraction of a mixture-of-Gaussians subtractor.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

SQRT_HALF_PI = math.sqrt(math.pi / 2.0)
_K3 = np.ones((3, 3), np.uint8)
HALF_CONTRAST = 0.4


class GaussianBackground:
    """Per-pixel Gaussian background over a (h, w) crop of BGR frames."""

    def __init__(self, shape: tuple[int, int], k_sigma: float, learning_rate: float,
                 sigma_floor: float, n_bands: int = 4):
        h, w = shape
        self.shape = (h, w)
        self.k = float(k_sigma)
        self.rho = float(learning_rate)
        self.sigma_floor = float(sigma_floor)
        self.n_bands = int(n_bands)
        edges = np.linspace(0, h, self.n_bands + 1).round().astype(int)
        self.bands = [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]
        self._next_band = 0
        self.mu = np.zeros((h, w, 3), np.float32)          # mean, per channel
        self.mad = np.zeros((h, w, 3), np.float32)         # E|n - mu|, per channel
        self.mu_u8 = np.zeros((h, w, 3), np.uint8)
        self.thr = np.zeros((h, w, 3), np.uint8)           # k sigma, rounded up, >= k sigma_floor
        self._floor_u8 = int(math.ceil(self.k * self.sigma_floor))
        self.d3 = np.zeros((h, w, 3), np.uint8)            # |n - mu| of the last classified frame
        self._cmp3 = np.zeros((h, w, 3), np.uint8)
        self._grey = np.zeros((h, w), np.uint8)
        self._dgrey = np.zeros((h, w), np.uint8)
        self._dmax = np.zeros((h, w), np.uint8)
        self._keep = np.zeros((h, w), np.uint8)
        self.half_contrast = True

    # ------------------------------------------------------------------
    def reset(self, mu: np.ndarray, sigma: np.ndarray | float) -> None:
        """Start from a mean (h, w, 3) and a spread sigma ((h, w, 3) or scalar)."""
        self.mu[...] = mu
        self.mad[...] = np.asarray(sigma, dtype=np.float32) / SQRT_HALF_PI
        self._refresh(slice(None))

    def _refresh(self, rows: slice) -> None:
        """Recompute the uint8 mean and the threshold k sigma on some rows."""
        cv2.convertScaleAbs(self.mu[rows], self.mu_u8[rows])
        # thr = k * max(sqrt(pi/2) E|d|, sigma_floor); +0.5 so the uint8 rounding never lowers it
        cv2.convertScaleAbs(self.mad[rows], self.thr[rows], alpha=self.k * SQRT_HALF_PI, beta=0.5)
        np.maximum(self.thr[rows], self._floor_u8, out=self.thr[rows])

    def sigma(self) -> np.ndarray:
        """(h, w, 3) float32 current sigma (with the floor)."""
        return np.maximum(self.mad * SQRT_HALF_PI, self.sigma_floor)

    # ------------------------------------------------------------------
    def classify(self, crop: np.ndarray, valid: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Raw foreground (h, w) uint8 (255 = foreground) of a BGR crop, only
        where ``valid`` (h, w) uint8 is nonzero.  Leaves |n - mu| in ``d3``."""
        cv2.absdiff(crop, self.mu_u8, self.d3)
        cv2.compare(self.d3, self.thr, cv2.CMP_GT, self._cmp3)       # per channel |n - mu| > k sigma
        cv2.cvtColor(self._cmp3, cv2.COLOR_BGR2GRAY, self._grey)      # any channel set -> nonzero
        cv2.threshold(self._grey, 0, 255, cv2.THRESH_BINARY, out)
        cv2.bitwise_and(out, valid, out)
        if self.half_contrast:
            # edge placement: a pixel on an object's blended outline is foreground only if it
            # differs from the model by at least half as much as its most different neighbour
            cv2.cvtColor(self.d3, cv2.COLOR_BGR2GRAY, self._dgrey)
            cv2.dilate(self._dgrey, _K3, self._dmax)
            cv2.addWeighted(self._dgrey, 1.0 / HALF_CONTRAST, self._dmax, -1.0, 0.0, self._dmax)   # D / c - max D
            cv2.compare(self._dmax, 0, cv2.CMP_GT, self._keep)
            cv2.bitwise_and(out, self._keep, out)
        return out

    def update(self, crop: np.ndarray, bg: np.ndarray, rate: float | None = None) -> None:
        """Selective update of one band from the pixels where ``bg`` is set.

        Call after ``classify`` on the same crop (uses its |n - mu|)."""
        rho = self.rho if rate is None else float(rate)
        rho_b = 1.0 - (1.0 - rho) ** self.n_bands
        rows = self.bands[self._next_band]
        self._next_band = (self._next_band + 1) % self.n_bands
        m = bg[rows]
        cv2.accumulateWeighted(crop[rows], self.mu[rows], rho_b, mask=m)
        cv2.accumulateWeighted(self.d3[rows], self.mad[rows], rho_b, mask=m)
        self._refresh(rows)

    def absorb(self, crop: np.ndarray, mask: np.ndarray, x: int, y: int) -> None:
        """Take the current values as background where ``mask`` (a patch at
        column x, row y of the crop) is set: used for ghosts."""
        h, w = mask.shape
        sel = mask > 0
        rows, cols = slice(y, y + h), slice(x, x + w)
        self.mu[rows, cols][sel] = crop[rows, cols][sel]
        self._refresh_patch(rows, cols)

    def _refresh_patch(self, rows: slice, cols: slice) -> None:
        self.mu_u8[rows, cols] = cv2.convertScaleAbs(self.mu[rows, cols])
        t = cv2.convertScaleAbs(self.mad[rows, cols], alpha=self.k * SQRT_HALF_PI, beta=0.5)
        self.thr[rows, cols] = np.maximum(t, self._floor_u8)

    def replace(self, mu: np.ndarray) -> None:
        """New means everywhere (a rebuild), spreads kept."""
        self.mu[...] = mu
        self._refresh(slice(None))
