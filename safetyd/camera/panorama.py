"""Unwarping the circular fisheye image to a cylindrical panorama and back.

The panorama has one column per azimuth step and one row per incidence
step: column j is azimuth ``theta_j = theta0 + 2 pi j / W`` and row i is
incidence ``alpha_i = alpha_top + (alpha_bottom - alpha_top) i / (H - 1)``,
so an upright person looking down at an up-facing camera is upright in the
panorama (head near the top) whatever their azimuth: every pattern has the
same orientation (the paper's Fig. 2).

``to_panorama`` maps are for ``cv2.remap(fisheye, map_x, map_y, ...)``;
``to_fisheye`` maps go the other way.  Both are float32 (H, W) arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safetyd.camera.fisheye import FisheyeCamera


@dataclass(frozen=True)
class PanoramaMaps:
    width: int
    height: int
    alpha_top: float
    alpha_bottom: float
    theta0: float
    map_x: np.ndarray       # (H, W) float32 fisheye column for each panorama pixel
    map_y: np.ndarray       # (H, W) float32 fisheye row for each panorama pixel

    @staticmethod
    def build(cam: FisheyeCamera, width: int = 720, height: int = 120,
              alpha_top: float = math.radians(20.0),
              alpha_bottom: float | None = None,
              theta0: float = -math.pi) -> "PanoramaMaps":
        a_bot = cam.max_incidence if alpha_bottom is None else alpha_bottom
        theta = theta0 + 2.0 * math.pi * np.arange(width) / width
        alpha = alpha_top + (a_bot - alpha_top) * np.arange(height) / max(height - 1, 1)
        px = cam.bearing_to_pixel(theta[None, :], alpha[:, None])
        return PanoramaMaps(width, height, alpha_top, a_bot, theta0,
                            px[..., 0].astype(np.float32), px[..., 1].astype(np.float32))

    # panorama coordinates <-> bearings
    def column_to_azimuth(self, j):
        return self.theta0 + 2.0 * math.pi * np.asarray(j, dtype=float) / self.width

    def azimuth_to_column(self, theta):
        t = np.mod(np.asarray(theta, dtype=float) - self.theta0, 2.0 * math.pi)
        return t * self.width / (2.0 * math.pi)

    def row_to_incidence(self, i):
        return self.alpha_top + (self.alpha_bottom - self.alpha_top) * np.asarray(i, dtype=float) / max(self.height - 1, 1)

    def incidence_to_row(self, alpha):
        return (np.asarray(alpha, dtype=float) - self.alpha_top) * max(self.height - 1, 1) / (self.alpha_bottom - self.alpha_top)

    def inverse_maps(self, cam: FisheyeCamera) -> tuple[np.ndarray, np.ndarray]:
        """Maps (H_cam, W_cam) for ``cv2.remap(panorama, mx, my, ...)`` back to
        the fisheye image; pixels outside the panorama's band map to -1."""
        cols, rows = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
        theta, alpha = cam.pixel_to_bearing(np.stack([cols, rows], axis=-1))
        mx = self.azimuth_to_column(theta)
        my = self.incidence_to_row(alpha)
        outside = (alpha < self.alpha_top) | (alpha > self.alpha_bottom)
        mx[outside] = -1
        my[outside] = -1
        return mx.astype(np.float32), my.astype(np.float32)
