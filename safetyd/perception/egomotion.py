"""Egomotion: the arm's own pixels (the paper's motion filter).

The arm moves, so background subtraction and frame differencing both see it;
its pixels must never become person detections, nor enter the background
model.  The arm's pose is known (joint encoders -> ``ArmModel.link_states``,
capsules in the base frame), so its silhouette is predicted, not detected.

Each capsule (segment a-b, radius rho) is sampled at points p_i along the
segment.  Seen from the lens centre c, the cylinder's outline at p_i is
p_i +- rho e_i with e_i the unit vector perpendicular to both the axis d and
the line of sight:

    e_i = (d x (p_i - c)) / |d x (p_i - c)|

and the caps end at a - rho d and b + rho d.  These outline points are
projected through the camera model (equidistant, so the curved silhouette is
followed exactly at the samples) and filled as one polygon per link; each end
also gets a disc of the sphere's projected radius, and the polygon's outline
is drawn ``margin_px`` thick, which dilates the mask a little.  Capsules are
inflated by ``margin_m`` (encoder and model error); the last link is widened
to ``tool_radius_m`` (the tool and the end-effector mark sit around it).

Projected radius of a sphere (for the end discs) at distance d, incidence
alpha: it subtends beta = asin(rho / d), i.e. 2 R beta / pi pixels radially
and (2 R beta / pi)(alpha / sin alpha) tangentially; the larger is used.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from safetyd.camera.fisheye import FisheyeCamera
from safetyd.perception.roi import Roi
from safetyd.types import LinkState


class ArmMask:
    """Draws the arm's predicted silhouette into a (h, w) uint8 crop mask."""

    def __init__(self, camera: FisheyeCamera, roi: Roi, margin_m: float = 0.01, margin_px: int = 3,
                 tool_radius_m: float = 0.105, samples_per_link: int = 5):
        self.camera = camera
        self.roi = roi
        self.margin_m = float(margin_m)
        self.margin_px = int(margin_px)
        self.tool_radius_m = float(tool_radius_m)
        self.n = int(samples_per_link)
        self.mask = np.zeros(roi.shape, np.uint8)           # this frame's silhouette
        self.previous = np.zeros(roi.shape, np.uint8)       # the previous frame's (swapped, never copied)
        self._not_arm = np.full(roi.shape, 255, np.uint8)
        self._not_arm_fresh = True
        self._s = np.linspace(0.0, 1.0, self.n)
        self._c_B = camera.X_BC[:3, 3].copy()
        self._R_BC = np.ascontiguousarray(camera.X_BC[:3, :3])
        self._k = 2.0 * camera.radius_px / math.pi
        self._s_list = self._s.tolist()
        self._R_list = np.asarray(camera.X_BC[:3, :3], float).tolist()
        self._c_list = self._c_B.tolist()
        self._ox, self._oy = float(camera.cx - roi.x0), float(camera.cy - roi.y0)
        self._last: tuple[np.ndarray, np.ndarray] | None = None     # (segments, radii) of ``previous``

    def draw(self, links: Sequence[LinkState]) -> np.ndarray:
        """The arm's mask (h, w) uint8 (255 on the arm) for these link
        capsules, in ``mask``; the one drawn before moves to ``previous``."""
        self.previous, self.mask = self.mask, self.previous
        self._not_arm_fresh = False
        m = self.mask
        if not links:
            m.fill(0)
            self._last = None
            return m
        ab = np.array([(l.a, l.b) for l in links], dtype=float)                    # (L, 2, 3)
        radii = np.array([l.radius for l in links], dtype=float)
        last = self._last
        if last is not None and np.array_equal(ab, last[0]) and np.array_equal(radii, last[1]):
            np.copyto(m, self.previous)                       # the arm has not moved: the same silhouette
        else:
            m.fill(0)
            self._draw(ab, radii)
            self._last = (ab, radii)
        return m

    @property
    def not_arm(self) -> np.ndarray:
        """(h, w) uint8, the complement of ``mask`` (computed when first asked for after a draw)."""
        if not self._not_arm_fresh:
            cv2.bitwise_not(self.mask, self._not_arm)
            self._not_arm_fresh = True
        return self._not_arm

    def _draw(self, ab: np.ndarray, radii: np.ndarray) -> None:
        """Fill the silhouette of capsules ab (L, 2, 3) (segment ends, base
        frame) with radii (L,) into ``mask``: one fillPoly of every link's
        outline, one polylines (the margin) and a disc per distinct end
        point.  The ~100 outline points are computed with Python floats: at
        this size numpy's cost is its per-call overhead, several times the
        arithmetic (docs/performance.md)."""
        rho = (radii + self.margin_m).tolist()
        rho[-1] = max(rho[-1], self.tool_radius_m)
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self._R_list
        cx, cy, cz = self._c_list
        k, ox, oy, s = self._k, self._ox, self._oy, self._s_list
        atan2, hypot, sqrt = math.atan2, math.hypot, math.sqrt
        outline: list[int] = []
        discs: dict[tuple[int, int], int] = {}
        for ((ax, ay, az), (bx, by, bz)), r in zip(ab.tolist(), rho):
            # segment ends in the camera frame (the lens at the origin)
            ax, ay, az = ax - cx, ay - cy, az - cz
            ax, ay, az = ax * r00 + ay * r10 + az * r20, ax * r01 + ay * r11 + az * r21, ax * r02 + ay * r12 + az * r22
            bx, by, bz = bx - cx, by - cy, bz - cz
            bx, by, bz = bx * r00 + by * r10 + bz * r20, bx * r01 + by * r11 + bz * r21, bx * r02 + by * r12 + bz * r22
            sx, sy, sz = bx - ax, by - ay, bz - az
            length = sqrt(sx * sx + sy * sy + sz * sz)
            if length < 1e-9:
                dx, dy, dz = r20, r21, r22             # a ball: any axis (the base frame's z)
            else:
                dx, dy, dz = sx / length, sy / length, sz / length
            left: list[tuple[float, float, float]] = []
            right: list[tuple[float, float, float]] = []
            for t in s:
                px, py, pz = ax + t * sx, ay + t * sy, az + t * sz
                if px * px + py * py + pz * pz <= r * r:
                    self.mask.fill(255)                   # the lens is inside the arm
                    return
                # e = d x p: the outline's direction, perpendicular to the axis and the line of sight
                ex, ey, ez = dy * pz - dz * py, dz * px - dx * pz, dx * py - dy * px
                en = sqrt(ex * ex + ey * ey + ez * ez)
                if en <= 1e-9:                          # the line of sight runs along the axis: any perpendicular
                    hx, hy, hz = (0.0, 0.0, 1.0) if abs(dz) < 0.9 else (1.0, 0.0, 0.0)
                    ex, ey, ez = dy * hz - dz * hy, dz * hx - dx * hz, dx * hy - dy * hx
                    en = sqrt(ex * ex + ey * ey + ez * ez)
                f = r / en
                ex, ey, ez = ex * f, ey * f, ez * f
                left.append((px + ex, py + ey, pz + ez))
                right.append((px - ex, py - ey, pz - ez))
            # polygon: cap a, left side a -> b, cap b, right side b -> a
            for x, y, z in [(ax - r * dx, ay - r * dy, az - r * dz), *left,
                            (bx + r * dx, by + r * dy, bz + r * dz), *reversed(right)]:
                h = hypot(x, y)                         # equidistant: r_px = k alpha along the azimuth
                g = k * atan2(h, z) / (h if h > 1e-12 else 1e-12)
                outline.append(round(x * g + ox))          # round half to even, as np.rint
                outline.append(round(y * g + oy))
            # end discs: beta = asin(rho / dist), radius k beta max(1, alpha / sin alpha), one per joint
            for x, y, z in ((ax, ay, az), (bx, by, bz)):
                h = hypot(x, y)
                alpha = atan2(h, z)
                g = k * alpha / (h if h > 1e-12 else 1e-12)
                c = (round(x * g + ox), round(y * g + oy))
                beta = math.asin(min(r / sqrt(x * x + y * y + z * z), 1.0))
                stretch = min(max(alpha / max(math.sin(alpha), 1e-6), 1.0), 4.0)
                rr = math.ceil(k * beta * stretch) + self.margin_px
                if discs.get(c, -1) < rr:
                    discs[c] = rr
        polys = list(np.array(outline, np.int32).reshape(len(rho), -1, 2))
        m = self.mask
        cv2.fillPoly(m, polys, 255)
        if self.margin_px > 0:
            cv2.polylines(m, polys, True, 255, thickness=2 * self.margin_px + 1)
        for c, rr in discs.items():
            cv2.circle(m, c, rr, 255, thickness=cv2.FILLED)
