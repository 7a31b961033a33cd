"""Region of interest: the part of the fisheye image that is processed at all.

The ROI is the lens circle, optionally narrowed to an incidence band
[alpha_min, alpha_max] (``perception.roi_min_incidence_deg`` and
``perception.roi_max_incidence_deg`` in the zone file): people seen by an
up-looking camera appear toward the border of the circle, so the centre can
be left out.

Storage is the circle's bounding box (a view of the frame, never a copy) plus
a mask.  Every stage works on the crop and ANDs with the mask: a pixel outside
the ROI is never classified, never enters the model, is never part of a blob.
The crop saves the corners of the frame outright (a 640x480 frame with a
235 px circle: 484x480 of 640x480 pixels).

Shapes: ``mask`` and ``incidence`` are (h, w) over the crop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safetyd.camera.fisheye import FisheyeCamera


@dataclass(frozen=True)
class Roi:
    x0: int                 # crop in the full image: columns [x0, x1), rows [y0, y1)
    y0: int
    x1: int
    y1: int
    mask: np.ndarray        # (h, w) uint8, 255 inside the ROI
    count: int              # number of ROI pixels
    incidence: np.ndarray   # (h, w) float32, alpha of each crop pixel (rad)
    alpha_min: float
    alpha_max: float

    @staticmethod
    def from_camera(cam: FisheyeCamera, min_incidence_deg: float = 0.0,
                    max_incidence_deg: float | None = None) -> "Roi":
        a_max = cam.max_incidence if max_incidence_deg is None else min(math.radians(max_incidence_deg), cam.max_incidence)
        a_min = math.radians(min_incidence_deg)
        if not a_min < a_max:
            raise ValueError(f"empty region of interest: incidence band [{min_incidence_deg}, {math.degrees(a_max):.1f}] deg")
        full = cam.circle_mask(max_incidence=a_max, min_incidence=a_min)
        rows = np.flatnonzero(full.any(axis=1))
        cols = np.flatnonzero(full.any(axis=0))
        if rows.size == 0:
            raise ValueError("the region of interest does not intersect the image")
        x0, x1, y0, y1 = int(cols[0]), int(cols[-1]) + 1, int(rows[0]), int(rows[-1]) + 1
        mask = np.where(full[y0:y1, x0:x1], 255, 0).astype(np.uint8)
        c = np.arange(x0, x1, dtype=float) - cam.cx
        r = np.arange(y0, y1, dtype=float) - cam.cy
        alpha = cam.radius_to_incidence(np.hypot(c[None, :], r[:, None])).astype(np.float32)
        return Roi(x0, y0, x1, y1, mask, int(np.count_nonzero(mask)), alpha, a_min, a_max)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.y1 - self.y0, self.x1 - self.x0)

    def crop(self, image: np.ndarray) -> np.ndarray:
        """A view (no copy) of the ROI's bounding box in a full image."""
        return image[self.y0:self.y1, self.x0:self.x1]

    def to_full(self, crop_mask: np.ndarray, full_shape: tuple[int, int]) -> np.ndarray:
        """(H, W) bool image from a crop-sized mask (nonzero = True)."""
        out = np.zeros(full_shape, dtype=bool)
        out[self.y0:self.y1, self.x0:self.x1] = crop_mask > 0
        return out


class FrameSamples:
    """Fixed sample points of the crop (``ys``, ``xs``, crop coordinates),
    gathered by ``np.take`` on flat indices into the full frame the crop is
    a view of: on ~1,000 points a gather with two index arrays on the crop
    view costs ~5x more.  ``origin``: the crop's (x0, y0) in the frame."""

    def __init__(self, ys: np.ndarray, xs: np.ndarray, origin: tuple[int, int]):
        self.ys, self.xs = ys, xs
        self._origin = (int(origin[0]), int(origin[1]))
        self._flat: tuple[int, np.ndarray] | None = None          # (frame width, flat indices)

    def take(self, image: np.ndarray | None) -> np.ndarray | None:
        """(N, 3) the samples' pixels of a full (H, W, 3) frame; None when
        there is no frame or it is not C-contiguous (then index the crop)."""
        if image is None or image.ndim != 3 or not image.flags.c_contiguous:
            return None
        w = image.shape[1]
        if self._flat is None or self._flat[0] != w:
            x0, y0 = self._origin
            self._flat = (w, (self.ys + y0) * w + self.xs + x0)
        return np.take(image.reshape(-1, 3), self._flat[1], axis=0)
