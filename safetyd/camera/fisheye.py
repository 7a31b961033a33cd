"""Equidistant fisheye camera (the paper's eq. 1).

Model
-----
A point p_C = (x, y, z) in the camera frame C (optical axis +z, image columns
along +x, image rows along +y) has

    azimuth    theta = atan2(y, x)
    incidence  alpha = atan2(sqrt(x^2 + y^2), z)        in [0, pi]

and projects, with R the radius in pixels of the 180 degree circle, to

    r = 2 R alpha / pi                                   (eq. 1: alpha / r = pi / 2R)
    (u, v) = r (cos theta, sin theta)                    offsets from the principal point
    (col, row) = (cx + u, cy + v)

Incidence is computed with ``atan2`` directly, so rays at and beyond 90
degrees (a 185 degree lens sees 2.5 degrees behind its own plane) are
handled; ``cv2.fisheye`` instead works from ``atan(r / z)`` of a normalised
pinhole point and mirrors every ray past 90 degrees, so it is not used.

Shapes: ``px`` is (N, 2) absolute (col, row); ``rays`` (N, 3) unit vectors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from safetyd import geometry
from safetyd.types import FloatArray


@dataclass(frozen=True)
class FisheyeCamera:
    name: str
    width: int
    height: int
    cx: float
    cy: float
    radius_px: float          # R: radius of the 180 degree circle
    fov: float                # full field of view, rad (185 deg = 3.2289)
    X_BC: FloatArray          # (4, 4) pose of the camera in the base frame

    # ------------------------------------------------------------------
    @staticmethod
    def from_config(cfg) -> "FisheyeCamera":
        """Build from a validated ``CameraConfig`` (safetyd.config)."""
        rpy = [math.radians(a) for a in cfg.rpy_deg]
        return FisheyeCamera(
            name=cfg.name, width=int(cfg.image_size[0]), height=int(cfg.image_size[1]),
            cx=float(cfg.center_px[0]), cy=float(cfg.center_px[1]),
            radius_px=float(cfg.radius_px), fov=math.radians(cfg.fov_deg),
            X_BC=geometry.pose_rpy(cfg.position_m, rpy),
        )

    @property
    def max_incidence(self) -> float:
        return 0.5 * self.fov

    @cached_property
    def X_CB(self) -> FloatArray:
        """The base in the camera frame, computed once (read-only: the camera is immutable)."""
        X = geometry.invert(self.X_BC)
        X.setflags(write=False)
        return X

    @property
    def position_B(self) -> FloatArray:
        return self.X_BC[:3, 3].copy()

    # ------------------------------------------------------------------
    # bearing <-> pixel
    def incidence_to_radius(self, alpha):
        """r = 2 R alpha / pi (pixels)."""
        return 2.0 * self.radius_px * np.asarray(alpha, dtype=float) / math.pi

    def radius_to_incidence(self, r):
        """alpha = pi r / (2 R) (radians)."""
        return math.pi * np.asarray(r, dtype=float) / (2.0 * self.radius_px)

    def bearing_to_pixel(self, theta, alpha) -> FloatArray:
        theta = np.asarray(theta, dtype=float)
        r = self.incidence_to_radius(alpha)
        return np.stack([self.cx + r * np.cos(theta), self.cy + r * np.sin(theta)], axis=-1)

    def pixel_to_bearing(self, px) -> tuple[FloatArray, FloatArray]:
        px = np.asarray(px, dtype=float)
        u = px[..., 0] - self.cx
        v = px[..., 1] - self.cy
        return np.arctan2(v, u), self.radius_to_incidence(np.hypot(u, v))

    # ------------------------------------------------------------------
    # bearing <-> ray (camera frame)
    @staticmethod
    def ray_to_bearing(rays) -> tuple[FloatArray, FloatArray]:
        rays = np.asarray(rays, dtype=float)
        x, y, z = rays[..., 0], rays[..., 1], rays[..., 2]
        return np.arctan2(y, x), np.arctan2(np.hypot(x, y), z)

    @staticmethod
    def bearing_to_ray(theta, alpha) -> FloatArray:
        theta = np.asarray(theta, dtype=float)
        alpha = np.asarray(alpha, dtype=float)
        s = np.sin(alpha)
        return np.stack([s * np.cos(theta), s * np.sin(theta), np.cos(alpha)], axis=-1)

    # ------------------------------------------------------------------
    # points <-> pixels
    def project_camera(self, p_C) -> tuple[FloatArray, np.ndarray]:
        """Project camera-frame points (N, 3): pixels (N, 2) and a mask of
        points inside the field of view."""
        theta, alpha = self.ray_to_bearing(p_C)
        return self.bearing_to_pixel(theta, alpha), alpha <= self.max_incidence

    def project_base(self, p_B) -> tuple[FloatArray, np.ndarray]:
        """Project base-frame points (N, 3)."""
        return self.project_camera(geometry.transform_points(self.X_CB, p_B))

    def unproject(self, px) -> FloatArray:
        """Unit rays (N, 3) in the camera frame for pixels (N, 2)."""
        return self.bearing_to_ray(*self.pixel_to_bearing(px))

    def rays_base(self, px) -> FloatArray:
        """Unit rays (N, 3) in the base frame for pixels (N, 2)."""
        return self.unproject(px) @ self.X_BC[:3, :3].T

    def bearing_base(self, p_B) -> tuple[FloatArray, FloatArray]:
        """(theta, alpha) in the camera frame of base-frame points (N, 3)."""
        return self.ray_to_bearing(geometry.transform_points(self.X_CB, p_B))

    # ------------------------------------------------------------------
    def circle_mask(self, max_incidence: float | None = None,
                    min_incidence: float = 0.0) -> np.ndarray:
        """(H, W) bool: pixels whose incidence is in [min, max] (default: the
        lens's field of view)."""
        a_max = self.max_incidence if max_incidence is None else max_incidence
        cols = np.arange(self.width, dtype=float) - self.cx
        rows = np.arange(self.height, dtype=float) - self.cy
        r = np.hypot(cols[None, :], rows[:, None])
        alpha = self.radius_to_incidence(r)
        return (alpha <= a_max) & (alpha >= min_incidence)
