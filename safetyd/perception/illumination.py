"""Frame level: sudden global illumination changes, and rebuilding the model.

Detection
---------
A light switched on or off changes almost every pixel at once; a person
walking in changes a compact region.  A frame is a sudden illumination change
when the raw foreground covers more than ``illumination_change_fraction`` f
of the usable ROI pixels *and* the change is spread around the image: at
least ``min_sector_share`` of ``n_sectors`` azimuth sectors are each more than
f/2 foreground (a person close to the lens can cover a large fraction of the
image, but only on one side of it) -- unless it is a crowd (``is_crowd``):
the pixels the last frame had as background are as they were, in all
sectors but one, which a light change does not leave them.

Rebuilding
----------
Updating only background pixels never recovers from a light switch: after
the switch nothing is background.  The model is rebuilt from the frame that
showed the change:

- where the previous frame was background (and not the arm), the new mean is
  the new frame itself;
- where the previous frame had a person (dilated, people move) or the arm,
  the new frame does not show the background, so the new mean is the old mean
  relit: a sensor's response to a light change is a gain G about its black
  level b0,  n - b0 = G(x) (mu - b0),  with G fitted by least squares per
  block of background pixels, filled in under the arm and the people from
  the neighbouring blocks, and interpolated bilinearly (``relight``);

so the rebuilt model is immediately usable with people in view, and the
settling that follows (a few frames at a higher learning rate, the camera
reporting ``rebuilding``) only polishes it.
"""

from __future__ import annotations

import cv2
import numpy as np

from safetyd.perception.roi import FrameSamples


# is_crowd: the pixels the last frame had as background must be at least this share of the valid ones, with
# this many of the gain test's samples in at least half the sectors (the gain test's own minimum) ...
MIN_KNOWN_SHARE = 0.15
MIN_SECTOR_SAMPLES = 8
# ... at most this share of them raw foreground, as a share of illumination_change_fraction (a rendered
# crowd of 20 changed up to 0.07 of them, people close to the lens moving farther than the dilation) ...
CROWD_MAX_CHANGE = 0.5
# ... and their luminance ratio frame / model within this of 1 in all sectors but CROWD_MOVED_SECTORS
# (the gain test's GAIN_TOL is 0.10: a ramp well under it already makes the raw foreground a crowd's
# size; a lamp on one side moves a few sectors; a person close to the lens, one)
STEADY_GAIN_TOL = 0.03
CROWD_MOVED_SECTORS = 1


class IlluminationMonitor:
    """Decides, from a raw foreground mask, whether the light changed."""

    def __init__(self, roi_mask: np.ndarray, incidence_to_azimuth: np.ndarray,
                 fraction: float, n_sectors: int = 8, min_sector_share: float = 0.75,
                 grid_step: int = 6, origin: tuple[int, int] = (0, 0)):
        """incidence_to_azimuth: (h, w) float32 azimuth of each crop pixel;
        origin: the crop's (x0, y0) in the full frame."""
        self.fraction = float(fraction)
        self.n_sectors = int(n_sectors)
        self.min_sector_share = float(min_sector_share)
        ys, xs = np.nonzero(roi_mask[::grid_step, ::grid_step])
        self._ys, self._xs = ys * grid_step, xs * grid_step
        az = incidence_to_azimuth[self._ys, self._xs]
        self._sector = ((az + np.pi) / (2 * np.pi) * self.n_sectors).astype(int) % self.n_sectors
        # the gain test's sparser samples (every 4th), and each sector's share of them
        self._gys, self._gxs = self._ys[::4], self._xs[::4]
        self._gsec = [np.flatnonzero(self._sector[::4] == s) for s in range(self.n_sectors)]
        # the same as one (n_sectors, longest) table of sample indices, padded with a sample index
        # past the end (always left out), so that every sector's median comes from one sort
        longest = max((len(i) for i in self._gsec), default=0)
        self._gtable = np.full((self.n_sectors, longest), len(self._gys), np.intp)
        for s, idx in enumerate(self._gsec):
            self._gtable[s, :len(idx)] = idx
        # the same samples as flat indices, for np.take (a gather with two index arrays costs ~5x more):
        # into the crop-sized arrays (valid, mu), and into full frames of a given width (cached)
        self._gflat = self._gys * roi_mask.shape[1] + self._gxs
        self._gsector = self._sector[::4]
        self._frame = FrameSamples(self._gys, self._gxs, origin)
        self._r = np.full(len(self._gys) + 1, np.inf, np.float32)      # ratios, then the +inf padding

    def sector_fractions(self, raw: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """(n_sectors,) foreground share of each azimuth sector (grid sampled)."""
        v = valid[self._ys, self._xs] > 0
        f = raw[self._ys, self._xs] > 0
        n = np.bincount(self._sector[v], minlength=self.n_sectors)
        k = np.bincount(self._sector[v & f], minlength=self.n_sectors)
        return k / np.maximum(n, 1)

    def sector_gains(self, crop: np.ndarray, mu: np.ndarray, valid: np.ndarray,
                     image: np.ndarray | None = None) -> np.ndarray:
        """(n_sectors,) the median, over each azimuth sector's grid samples
        (every 4th), of the luminance ratio frame / model, (n + 4) / (mu + 4):
        a light changing the whole scene moves every sector's median alike; a
        person or two, a minority of each sector's pixels, moves none.
        ``image``: the full frame ``crop`` is a view of (faster to sample),
        with the crop at the constructor's ``origin``."""
        if self._gtable.shape[1] == 0:
            return np.ones(self.n_sectors)
        v = np.take(valid.reshape(-1), self._gflat) > 0 if valid.flags.c_contiguous else \
            valid[self._gys, self._gxs] > 0
        # channel means in float32, summed in the order np.mean sums them (its per-call cost is most of
        # this function's at ~1,300 samples)
        c = self._frame.take(image)
        c = (crop[self._gys, self._gxs] if c is None else c).astype(np.float32)
        n = (c[:, 0] + c[:, 1] + c[:, 2]) / np.float32(3.0)
        if mu.flags.c_contiguous:
            c = np.take(mu.reshape(-1, 3), self._gflat, axis=0)
        else:
            c = mu[self._gys, self._gxs]
        if c.dtype != np.float32:
            c = c.astype(np.float32)
        m = (c[:, 0] + c[:, 1] + c[:, 2]) / np.float32(3.0)
        # each sector's median of r over its valid samples, as np.median takes it (the middle value, or
        # the float32 mean of the two middle ones), for all sectors at once: invalid samples and the
        # padding are +inf, so each sorted row starts with its k valid values
        r = self._r
        np.divide(n + 4.0, m + 4.0, out=r[:-1])
        r[:-1][~v] = np.inf
        R = np.take(r, self._gtable)
        R.sort(axis=1)
        k = np.bincount(self._gsector[v], minlength=self.n_sectors)
        rows = np.arange(self.n_sectors)
        lo, hi = R[rows, np.maximum((k - 1) // 2, 0)], R[rows, np.minimum(k // 2, R.shape[1] - 1)]
        med = np.where(k % 2 == 1, hi, (lo + hi) / np.float32(2.0))
        return np.where(k >= MIN_SECTOR_SAMPLES, med.astype(np.float64), 1.0)

    def is_gain_change(self, gains: np.ndarray, tol: float) -> bool:
        """Most sectors (min_sector_share) brighter, or most darker, than the
        model by more than tol: the light has changed, gradually or not (a
        slow ramp moves the frame away from the model before its raw
        foreground covers ``fraction`` of the image; in between, a ready
        camera would report the brightened or darkened background as blobs)."""
        n = max(len(gains), 1)
        up = np.count_nonzero(gains > 1.0 + tol) / n
        down = np.count_nonzero(gains < 1.0 / (1.0 + tol)) / n
        return bool(max(up, down) >= self.min_sector_share)

    def is_sudden_change(self, raw: np.ndarray, raw_count: int, valid: np.ndarray, valid_count: int) -> bool:
        """The raw foreground covers over ``fraction`` of the image, spread
        over ``min_sector_share`` of the sectors: a light switch, sensor
        noise, or a crowd (``is_crowd`` tells the last apart)."""
        if valid_count <= 0 or raw_count <= self.fraction * valid_count:
            return False
        share = np.mean(self.sector_fractions(raw, valid) > 0.5 * self.fraction)
        return bool(share >= self.min_sector_share)

    def is_crowd(self, raw: np.ndarray, valid: np.ndarray, previous_foreground: np.ndarray, kernel: np.ndarray,
                 crop: np.ndarray, mu: np.ndarray, image: np.ndarray | None = None) -> bool:
        """Is a sudden change (``is_sudden_change``) people rather than light?
        Yes when the model explains the pixels the last frame had as
        background, away from its foreground (``previous_foreground`` dilated
        by ``kernel``: how far a person moves in a frame).  People walking do
        not change those pixels; light does:

        - their light has not moved: their luminance ratio frame / model
          (``sector_gains`` on those pixels) is within STEADY_GAIN_TOL of 1
          in all sectors but CROWD_MOVED_SECTORS (a switch or a ramp moves
          all sectors, a lamp on one side of the room several; a person
          close to the lens, whose image moves farther than the dilation in
          a frame, can cover most of one);
        - and at most CROWD_MAX_CHANGE x ``fraction`` of them are raw
          foreground (sensor noise, the ``noise`` fault, leaves the gains at
          1 but changes them everywhere).

        No when too few such pixels are left to judge (under MIN_KNOWN_SHARE
        of the valid pixels, or fewer than half the sectors with
        MIN_SECTOR_SAMPLES of the gain test's samples among them; the gains
        are those sectors')."""
        if not cv2.countNonZero(previous_foreground):
            return False
        known = cv2.subtract(valid, cv2.dilate(previous_foreground, kernel))
        known_count = cv2.countNonZero(known)
        if known_count < MIN_KNOWN_SHARE * cv2.countNonZero(valid):
            return False
        # the sectors with enough of the gain test's samples among those pixels are judged (the others'
        # gain defaults to 1)
        k = np.bincount(self._gsector[np.take(known.reshape(-1), self._gflat) > 0], minlength=self.n_sectors)
        informative = k >= MIN_SECTOR_SAMPLES
        if np.count_nonzero(informative) < 0.5 * self.n_sectors:
            return False
        gains = self.sector_gains(crop, mu, known, image)[informative]
        if np.count_nonzero(np.abs(gains - 1.0) > STEADY_GAIN_TOL) > CROWD_MOVED_SECTORS:
            return False
        return cv2.countNonZero(cv2.bitwise_and(raw, known)) <= CROWD_MAX_CHANGE * self.fraction * known_count


def relight(mu: np.ndarray, crop: np.ndarray, known: np.ndarray, block: int = 16,
            black_levels: np.ndarray = np.arange(0.0, 33.0, 1.0)) -> np.ndarray:
    """The old mean ``mu`` (h, w, 3) float32 relit to the light of ``crop``
    (h, w, 3) uint8, from the pixels where ``known`` (h, w) uint8 is set
    (background in both).  Returns the relit mean (h, w, 3) float32.

    A sensor's response to a light change is a gain about its black level
    b0 (light does not move the black level):  n - b0 = G(x) (mu - b0),
    with G smooth over the image.  On blocks of ``block`` pixels, with
    x = mu - b0 and y = n - b0 over the block's known pixels, the least
    squares gain is G = sum(x y) / sum(x x) and its residual
    sum(y y) - sum(x y)^2 / sum(x x); b0 is the candidate in ``black_levels``
    with the least total residual, and G is interpolated bilinearly between
    block centres.  (``Relighter`` does the same in buffers it keeps.)
    """
    return Relighter()(mu, crop, known, block, black_levels).copy()


class Relighter:
    """``relight`` with its (h, w, 3) float32 temporaries kept between calls
    (one per camera: a rebuild allocated ~20 MB of fresh arrays, and on this
    machine the first touch of fresh pages cost as much as the arithmetic).
    The result is a buffer of the object, valid until the next call;
    ``frame`` holds the last ``crop`` as float32."""

    def __init__(self):
        self._shape: tuple | None = None

    def _buffers(self, mu: np.ndarray, crop: np.ndarray, known: np.ndarray) -> None:
        key = (known.shape, mu.shape, mu.dtype)
        if self._shape != key:
            self._shape = key
            h, w = known.shape
            self._m = np.empty((h, w), np.float32)
            self._mk = np.empty((h, w, 3), np.float32)
            self.frame = np.empty(crop.shape, np.float32)
            dt = np.result_type(mu.dtype, np.float32)
            self._A = np.empty(np.broadcast_shapes(mu.shape, (h, w, 3)), dt)
            self._B = np.empty((h, w, 3), np.float32)
            self._sq = np.empty(self._A.shape, dt)

    def __call__(self, mu: np.ndarray, crop: np.ndarray, known: np.ndarray, block: int = 16,
                 black_levels: np.ndarray = np.arange(0.0, 33.0, 1.0)) -> np.ndarray:
        self._buffers(mu, crop, known)
        h, w = known.shape
        bw, bh = max(1, w // block), max(1, h // block)
        m = np.greater(known, 0, out=self._m, casting="unsafe")        # 0. or 1.
        n = self.frame
        n[...] = crop

        def mean(a):                                    # block means of a over all pixels
            return cv2.resize(a, (bw, bh), interpolation=cv2.INTER_AREA).astype(np.float64)

        c = mean(m)[..., None]                          # (bh, bw, 1) share of known pixels
        # the masked values x mk, with mk = m in every channel (a plain product: numpy's broadcast of
        # an (h, w, 1) costs ~10x more), and the squares from them: mk is 0 or 1, so (mu mk)(mu mk),
        # (n mk)(n mk) and (mu mk)(n mk) are mu mu mk, n n mk and mu n mk to the bit (signed zeros
        # included: a zero of either sign squared is +0; n >= 0, so (mu mk)(n mk) has mu n mk's sign)
        mk = cv2.cvtColor(m, cv2.COLOR_GRAY2BGR, dst=self._mk)
        A, B, sq = np.multiply(mu, mk, out=self._A), np.multiply(n, mk, out=self._B), self._sq
        S_m, S_n = mean(A), mean(B)                     # (bh, bw, 3), per pixel of the block
        S_mm = mean(np.multiply(A, A, out=sq))
        S_nn = mean(np.multiply(B, B, out=sq))
        S_mn = mean(np.multiply(A, B, out=sq))
        ok = (c[..., 0] > 0.2)
        if not np.any(ok):
            np.copyto(A, mu)
            return A
        b = black_levels[:, None, None, None]           # (B, 1, 1, 1)
        # sums about b0:  x = mu - b0, y = n - b0
        Sxx = S_mm - 2 * b * S_m + b * b * c
        Syy = S_nn - 2 * b * S_n + b * b * c
        Sxy = S_mn - b * (S_m + S_n) + b * b * c
        resid = Syy - Sxy ** 2 / np.maximum(Sxx, 1e-9)
        total = np.where(ok[None, :, :, None], resid, 0.0).sum(axis=(1, 2, 3))
        k = int(np.argmin(total))
        b0 = float(black_levels[k])
        G = (Sxy[k] / np.maximum(Sxx[k], 1e-9)).astype(np.float32)       # (bh, bw, 3)
        G = fill_blocks(G, ok)
        G_full = cv2.resize(G, (w, h), interpolation=cv2.INTER_LINEAR)
        out = np.subtract(mu, b0, out=A)                # b0 + G (mu - b0), in place, in mu's precision
        np.multiply(G_full, out, out=out)
        np.add(b0, out, out=out)
        return out if out.dtype == np.float32 else out.astype(np.float32)


def fill_blocks(G: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Fill the blocks of a (bh, bw, 3) field where ``ok`` (bh, bw) is False
    (under the arm, or a person) from their known neighbours, ring by ring:
    each pass gives an unknown block the mean of its known 3x3 neighbours."""
    G = G.copy()
    known = ok.astype(np.float32)
    if known.sum() == 0:
        return np.ones_like(G)
    while known.min() == 0:
        num = cv2.boxFilter(G * known[..., None], -1, (3, 3), normalize=False, borderType=cv2.BORDER_CONSTANT)
        den = cv2.boxFilter(known, -1, (3, 3), normalize=False, borderType=cv2.BORDER_CONSTANT)
        new = (known == 0) & (den > 0)
        G[new] = num[new] / den[new][:, None]
        known[new] = 1.0
    return G
