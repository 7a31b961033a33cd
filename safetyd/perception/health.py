"""Camera health as perception sees it: ready, rebuilding, frozen, dark.

- ready: the background model is built (initial window complete) and not
  being rebuilt.
- rebuilding: a sudden illumination change was detected; the model was
  rebuilt and is settling.  Not ready.
- frozen: the image is bit-identical to the previous one.  A live sensor
  never repeats a frame exactly (its noise alone changes it), so one repeat
  already means a stuck pipeline; the supervisor applies ``health.freeze_s``
  to how long the flag stays set.
- dark: the image is masked or black: the mean of the ROI is below
  ``dark_level`` grey levels and its spread is below ``dark_spread``.
"""

from __future__ import annotations

import enum

import cv2
import numpy as np

from safetyd.perception.roi import FrameSamples


class Phase(str, enum.Enum):
    INITIALISING = "initialising"
    READY = "ready"
    REBUILDING = "rebuilding"


class SignalCheck:
    """Dark and frozen tests on a (h, w, 3) crop, sampled on a sparse grid."""

    def __init__(self, roi_mask: np.ndarray, dark_level: float = 12.0, dark_spread: float = 6.0, step: int = 16,
                 origin: tuple[int, int] = (0, 0)):
        """origin: the crop's (x0, y0) in the full frame."""
        self.step = int(step)
        self._mask = np.ascontiguousarray(roi_mask[::step, ::step])
        self.dark_level = float(dark_level)
        self.dark_spread = float(dark_spread)
        ys, xs = np.nonzero(self._mask)                       # the samples inside the ROI, row-major
        self._samples = FrameSamples(ys * self.step, xs * self.step, origin)

    def mean_std(self, crop: np.ndarray, image: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Per-channel mean and standard deviation (3, 1) of the sampled ROI.
        ``image``: the full frame ``crop`` is a view of, sampled directly
        (the same samples: sums of integers are exact in any order, so the
        figures are identical)."""
        samples = self._samples.take(image) if len(self._samples.ys) else None
        if samples is not None:
            return cv2.meanStdDev(samples.reshape(-1, 1, 3))
        sub = np.ascontiguousarray(crop[::self.step, ::self.step])
        return cv2.meanStdDev(sub, mask=self._mask)

    def is_dark(self, crop: np.ndarray, image: np.ndarray | None = None) -> bool:
        mean, std = self.mean_std(crop, image)
        return bool(mean.mean() < self.dark_level and std.mean() < self.dark_spread)
