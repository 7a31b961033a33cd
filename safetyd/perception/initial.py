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

A passer-by's trail.  Someone walking slowly, radially (the fisheye sees a
person as a radial stroke, which then overlaps itself for a long time), can
cover a pixel for about half the window and then leave it.  The median there
is not a value the pixel kept showing: fewer than half the samples lie within
the model's own threshold (k sigma, every channel) of it.  Where that is so, and the last
sample's value is also the first sample's (the background seen before the
person came and after they left), the pixel is on a *trail*; also, connected
to a trail, a pixel whose last value is shared by at least half the samples
(the end of the trail where the person stood at the window's start).  Such a
region is taken as background only on the ghost test's own evidence
(``revealed_background``: its last values have colours the median model has
around it, and its outline is an edge of the median, not of the last
sample); it then takes the mean of the samples within k sigma of the last
one.  A person who arrives and stops has the last value but not the first,
and their colours are not those of the scene around them.  A trail that
touches someone standing still at the window's end (a region of the last
sample off the median, static since the sample before, and not itself
revealed background) is left alone: healing it would cut the ghost off their
blob just when the frame level first judges whether that blob is an object,
and that judgement then changes (tests/data/startup-ghost.yaml's left camera:
the standing person alone failed the ``relit_model`` test and was absorbed).
(The benchmark's steady sequence: a 800-pixel trail attached to a walking
person's blob, so no blob-level ghost test could see it, for the first 11
frames after ready.)

Someone who arrived and stood.  A person who walks in during the window and
stands (or walks radially, over the same pixels) through more than half of
it is the median: a ghost of them when they leave, which, attached to their
moving blob, no blob-level test removes, and which hides them until then
(campaign c4-0017, F12: a false stop; tests/data/startup-ghost.yaml).  The
first samples saw the background there.  So where the first sample is off
the median, at least ``ARRIVAL_MIN_SAMPLES`` samples share its value, and the
arm was not there in the first sample (the first sample shows the arm, the
later ones keep that value under it), the first value (the mean of the
samples near it) is an earlier view of the pixel; over each connected region
of such pixels it replaces the median if its colours are the scene's around
the region (``explained_by_ring``, ``revealed_background``'s colour test:
the outline test cannot be used, the region is often only a part of the
ghost).  The mirror case, someone who stood there at the window's start and
left, is not changed: the first value is their clothes, not a colour of the
scene around (``heal_arrivals``, after ``heal_trails``).  A person still
there when the model is ready is then foreground from the first ready frame.
Pixels the person covered in every sample (a radial approach) have no
earlier view and keep them.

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

from safetyd.perception.foreground import explained_by_ring, extract_blobs, revealed_background

TRAIL_MIN_PX = 8           # smallest trail region tested (revealed_background's own minimum)
TRAIL_NEAR_PX = 2          # what lies this near a trail touches it
ARRIVAL_MIN_SAMPLES = 3    # an arrival: the first value held by at least this many samples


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
        self._arm_first = np.zeros(shape, np.uint8)       # 255 where the arm was in the first sample
        self._near = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * TRAIL_NEAR_PX + 1,) * 2)
        self._open = cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3))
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
                cv2.bitwise_not(not_arm, self._arm_first)      # the first sample shows the arm there
            else:
                s[...] = self._samples[self._k - 1]
                cv2.copyTo(crop, not_arm, s)          # the arm's pixels keep the previous sample
            self._k += 1
        self._frames += 1
        return self._k >= self.n_samples

    def result(self) -> tuple[np.ndarray, float]:
        """(mu (h, w, 3) uint8, sigma_n) once ``add`` returned True."""
        mu = median_network([s.copy() for s in self._samples])
        # sigma_n = median|dn| / (0.6745 sqrt 2)
        sigma = (float(np.median(self._noise)) if self._noise else 0.0) / (0.6745 * math.sqrt(2.0))
        return mu, sigma

    def heal_trails(self, mu: np.ndarray, thr: float, arm: np.ndarray) -> int:
        """Passers-by's trails (module doc) in the median ``mu`` (in place);
        ``thr`` is the model's k sigma, ``arm`` (h, w) uint8 the arm's mask
        now.  Returns the number of pixels changed."""
        t = int(math.ceil(thr))
        n = self.n_samples
        samples, last = self._samples, self._samples[-1]
        support = np.zeros(self.shape, np.uint8)            # samples within t of the median
        lo, hi = cv2.subtract(mu, t), cv2.add(mu, t)
        for s in samples:
            cv2.add(support, cv2.inRange(s, lo, hi) // 255, support)
        unsupported = (support < n // 2) & (self.never_seen == 0)
        if not unsupported.any():
            return 0
        # the last sample's cluster: the samples within t of it, their number and mean
        lo, hi = cv2.subtract(last, t), cv2.add(last, t)
        members = [cv2.inRange(s, lo, hi) for s in samples]
        count = np.zeros(self.shape, np.uint8)
        total = np.zeros(self.shape + (3,), np.float32)
        for s, m in zip(samples, members):
            cv2.add(count, m // 255, count)
            cv2.accumulate(s, total, mask=m)
        stronger = unsupported & (count > support)
        trail = stronger & (members[0] > 0)
        if not trail.any():
            return 0
        half = stronger & (count >= n // 2)
        region = (trail | half).astype(np.uint8) * 255
        # what differs from the median at the end besides the candidates (opened, as the frame level
        # opens the raw mask): people in view now, and what is left of ghosts; still if under
        # max(3, 1 %) of their pixels changed by more than t since the sample before
        present = (cv2.absdiff(last, mu).max(axis=2) > t) & (region == 0) & (arm == 0) & (self.never_seen == 0)
        present = cv2.morphologyEx(present.astype(np.uint8), cv2.MORPH_OPEN, self._open)
        n_present, labels = cv2.connectedComponents(present, connectivity=8)
        moved = cv2.absdiff(last, samples[-2]).max(axis=2) > t
        size = np.bincount(labels.ravel(), minlength=n_present)
        moving = np.bincount(labels.ravel(), weights=moved.ravel(), minlength=n_present)
        still = moving < np.maximum(3, 0.01 * size)
        changed = 0
        for b in extract_blobs(region, TRAIL_MIN_PX):
            rows, cols = slice(b.y, b.y + b.h), slice(b.x, b.x + b.w)
            sel = b.mask > 0
            if not trail[rows, cols][sel].any() or not revealed_background(last, mu, b, arm):
                continue
            # a trail next to someone standing still is left to the frame-level ghost test: healing it
            # would split their blob just when the never-moved test first judges it.  (Still and
            # revealed background itself, the rest of a ghost, is no one.)
            near = np.zeros(self.shape, np.uint8)
            near[rows, cols] = b.mask
            touched = np.unique(labels[cv2.dilate(near, self._near) > 0])
            if any(self._someone(last, mu, labels == j, arm) for j in touched[touched > 0] if still[j]):
                continue
            mean = total[rows, cols][sel] / count[rows, cols][sel][:, None]
            mu[rows, cols][sel] = np.rint(mean).astype(np.uint8)
            changed += int(np.count_nonzero(sel))
        return changed

    def heal_arrivals(self, mu: np.ndarray, thr: float, arm: np.ndarray) -> int:
        """Someone who arrived during the window and stood through more than
        half of it (module doc): where the first sample is off the median, at
        least ``ARRIVAL_MIN_SAMPLES`` samples share its value and the arm was
        not there in the first sample, the first value (the mean of the
        samples near it) replaces the median, over each connected region whose
        first values ``explained_by_ring`` finds among the median's colours
        around it.  ``mu`` is changed in place; returns the pixels changed."""
        t = int(math.ceil(thr))
        samples, first = self._samples, self._samples[0]
        lo, hi = cv2.subtract(mu, t), cv2.add(mu, t)
        cand = cv2.bitwise_not(cv2.inRange(first, lo, hi))
        cand[self.never_seen > 0] = 0
        cand[arm > 0] = 0
        cand[cv2.dilate(self._arm_first, self._near) > 0] = 0       # the first value there is the arm's
        if cv2.countNonZero(cand) < TRAIL_MIN_PX:
            return 0
        flo, fhi = cv2.subtract(first, t), cv2.add(first, t)
        count = np.zeros(self.shape, np.uint8)
        total = np.zeros(self.shape + (3,), np.float32)
        for s in samples:
            m = cv2.inRange(s, flo, fhi)
            cv2.add(count, m // 255, count)
            cv2.accumulate(s, total, mask=m)
        cand[count < ARRIVAL_MIN_SAMPLES] = 0
        cand = cv2.morphologyEx(cand, cv2.MORPH_OPEN, self._open)
        early = mu.copy()
        sel = cand > 0
        early[sel] = np.rint(total[sel] / count[sel][:, None]).astype(np.uint8)
        changed = 0
        for b in extract_blobs(cand, TRAIL_MIN_PX):
            if not explained_by_ring(early, mu, b, arm):
                continue
            rows, cols = slice(b.y, b.y + b.h), slice(b.x, b.x + b.w)
            bsel = b.mask > 0
            mu[rows, cols][bsel] = early[rows, cols][bsel]
            changed += int(np.count_nonzero(bsel))
        return changed

    @staticmethod
    def _someone(last: np.ndarray, mu: np.ndarray, comp: np.ndarray, arm: np.ndarray) -> bool:
        """Could this still region of the last sample be a person: not background
        the median got wrong (``revealed_background`` on its largest part)?"""
        parts = extract_blobs(comp.astype(np.uint8) * 255, TRAIL_MIN_PX)
        return bool(parts) and not revealed_background(last, mu, parts[0], arm)
