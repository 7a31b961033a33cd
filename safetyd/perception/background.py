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

Storage: mu and E|d| are float32 (h, w, 3); from them, on every update, the
uint8 bounds mu - k sigma and mu + k sigma, so that classifying a frame is one
SIMD range test (``cv2.inRange``): a pixel is background when every channel
is inside its bounds.  That, and updating one band per frame, is what makes
the per-frame cost a fraction of a mixture-of-Gaussians subtractor.

Edge placement: the renderer (and a real lens) blends an object's outline
pixels with the background; a pixel there differs from the model by a share
of the full contrast.  ``trim_edges`` keeps an outline pixel only if its
difference D (grey of |n - mu|) is at least ``HALF_CONTRAST`` of the largest
D among its 3x3 neighbours, which puts the outline where the object covers
about half of the pixel.  Only outline pixels are trimmed: inside an object
D varies with the model's texture behind it, and a hole there would be
"background" and leak the object into the model.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

SQRT_HALF_PI = math.sqrt(math.pi / 2.0)
_K3 = np.ones((3, 3), np.uint8)
HALF_CONTRAST = 0.4        # edge placement: outline pixels keep D >= 0.4 max_3x3 D


class GaussianBackground:
    """Per-pixel Gaussian background over a (h, w) crop of BGR frames."""

    def __init__(self, shape: tuple[int, int], k_sigma: float, learning_rate: float,
                 sigma_floor: float, n_bands: int = 8):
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
        self.lo = np.zeros((h, w, 3), np.uint8)            # mu - k sigma (saturated)
        self.hi = np.zeros((h, w, 3), np.uint8)            # mu + k sigma (saturated)
        self._floor_u8 = int(math.ceil(self.k * self.sigma_floor))
        self._inside = np.zeros((h, w), np.uint8)
        self._d3 = np.zeros((h, w, 3), np.uint8)

    # ------------------------------------------------------------------
    def reset(self, mu: np.ndarray, sigma: np.ndarray | float) -> None:
        """Start from a mean (h, w, 3) and a spread sigma ((h, w, 3) or scalar)."""
        self.mu[...] = mu
        self.mad[...] = np.asarray(sigma, dtype=np.float32) / SQRT_HALF_PI
        self._refresh(slice(None), slice(None))

    def _refresh(self, rows: slice, cols: slice) -> None:
        """Recompute the uint8 mean, the threshold k sigma and the bounds mu -+ k sigma."""
        mu_u8, thr = self.mu_u8[rows, cols], self.thr[rows, cols]
        cv2.convertScaleAbs(self.mu[rows, cols], mu_u8)
        # thr = k * max(sqrt(pi/2) E|d|, sigma_floor); +0.5 so the uint8 rounding never lowers it
        cv2.convertScaleAbs(self.mad[rows, cols], thr, alpha=self.k * SQRT_HALF_PI, beta=0.5)
        np.maximum(thr, self._floor_u8, out=thr)
        # |n - mu| > thr  <=>  n < mu - thr  or  n > mu + thr, so background is lo <= n <= hi
        cv2.subtract(mu_u8, thr, self.lo[rows, cols])
        cv2.add(mu_u8, thr, self.hi[rows, cols])

    def sigma(self) -> np.ndarray:
        """(h, w, 3) float32 current sigma (with the floor)."""
        return np.maximum(self.mad * SQRT_HALF_PI, self.sigma_floor)

    # ------------------------------------------------------------------
    def classify(self, crop: np.ndarray, valid: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Raw foreground (h, w) uint8 (255 = foreground) of a BGR crop, only
        where ``valid`` (h, w) uint8 is nonzero: eq. 4 in every channel,
        |n - mu| > k sigma, as one range test mu - k sigma <= n <= mu + k sigma."""
        cv2.inRange(crop, self.lo, self.hi, self._inside)          # 255 where every channel fits
        cv2.subtract(valid, self._inside, out)
        return out

    def trim_edges(self, crop: np.ndarray, fg: np.ndarray, x: int, y: int, w: int, h: int) -> None:
        """Edge placement on one blob's box (in place on ``fg``): a pixel on an
        object's blended outline stays foreground only if it differs from the
        model by at least ``HALF_CONTRAST`` of its most different neighbour,
        i.e. D >= c max_3x3 D with D the grey of |n - mu|.  Interior pixels
        (all 8 neighbours foreground) are never trimmed."""
        H, W = fg.shape
        x0, y0, x1, y1 = max(x - 1, 0), max(y - 1, 0), min(x + w + 1, W), min(y + h + 1, H)
        d3 = cv2.absdiff(crop[y0:y1, x0:x1], self.mu_u8[y0:y1, x0:x1])
        D = cv2.cvtColor(d3, cv2.COLOR_BGR2GRAY)
        Dmax = cv2.dilate(D, _K3)
        keep = cv2.compare(cv2.addWeighted(D, 1.0 / HALF_CONTRAST, Dmax, -1.0, 0.0), 0, cv2.CMP_GT)
        sub = fg[y0:y1, x0:x1]
        # only the outline is trimmed: inside an object D varies with the model's texture behind it
        # (a dark grout line, a lamp), and holes there would leak the object into the model
        cv2.bitwise_or(keep, cv2.erode(sub, _K3), keep)
        cv2.bitwise_and(sub, keep, sub)

    @property
    def next_rows(self) -> slice:
        """The rows the next ``update`` reads (its band)."""
        return self.bands[self._next_band]

    def update(self, crop: np.ndarray, bg: np.ndarray, rate: float | None = None) -> None:
        """Selective update of one band from the pixels where ``bg`` is set."""
        rho = self.rho if rate is None else float(rate)
        rho_b = 1.0 - (1.0 - rho) ** self.n_bands
        rows = self.bands[self._next_band]
        self._next_band = (self._next_band + 1) % self.n_bands
        m = bg[rows]
        d3 = self._d3[rows]
        cv2.absdiff(crop[rows], self.mu_u8[rows], d3)               # |n - mu| before the update
        cv2.accumulateWeighted(crop[rows], self.mu[rows], rho_b, mask=m)
        cv2.accumulateWeighted(d3, self.mad[rows], rho_b, mask=m)
        self._refresh(rows, slice(None))

    def absorb(self, crop: np.ndarray, mask: np.ndarray, x: int, y: int) -> None:
        """Take the current values as background where ``mask`` (a patch at
        column x, row y of the crop) is set: used for ghosts."""
        h, w = mask.shape
        rows, cols = slice(y, y + h), slice(x, x + w)
        np.copyto(self.mu[rows, cols], crop[rows, cols], where=(mask > 0)[..., None])
        self._refresh(rows, cols)

    def replace(self, mu: np.ndarray) -> None:
        """New means everywhere (a rebuild), spreads kept."""
        self.mu[...] = mu
        self._refresh(slice(None), slice(None))
