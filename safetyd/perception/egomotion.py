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
        self.mask = np.zeros(roi.shape, np.uint8)
        self.not_arm = np.full(roi.shape, 255, np.uint8)
        self._s = np.linspace(0.0, 1.0, self.n)
        self._c_B = camera.X_BC[:3, 3].copy()
        self._R_BC = np.ascontiguousarray(camera.X_BC[:3, :3])
        self._k = 2.0 * camera.radius_px / math.pi
        self._last: tuple[np.ndarray, np.ndarray] | None = None     # (segments, radii) of the last mask drawn
        self._last_mask = np.zeros(roi.shape, np.uint8)

    def _to_px(self, p_B: np.ndarray) -> np.ndarray:
        """(..., 3) base-frame points -> (..., 2) crop pixel coordinates."""
        cam = self.camera
        p_C = (p_B - self._c_B) @ cam.X_BC[:3, :3]
        theta, alpha = cam.ray_to_bearing(p_C)
        r = (2.0 * cam.radius_px / math.pi) * alpha
        return np.stack([cam.cx + r * np.cos(theta) - self.roi.x0, cam.cy + r * np.sin(theta) - self.roi.y0], axis=-1)

    def draw(self, links: Sequence[LinkState]) -> np.ndarray:
        """The arm's mask (h, w) uint8 (255 on the arm) for these link
        capsules; also fills ``not_arm`` (its complement)."""
        m = self.mask
        if not links:
            m.fill(0)
            self._last = None
        else:
            ab = np.array([(l.a, l.b) for l in links], dtype=float)                    # (L, 2, 3)
            radii = np.array([l.radius for l in links], dtype=float)
            last = self._last
            if last is not None and np.array_equal(ab, last[0]) and np.array_equal(radii, last[1]):
                np.copyto(m, self._last_mask)                 # the arm has not moved: the same silhouette
            else:
                m.fill(0)
                self._draw(ab, radii)
                np.copyto(self._last_mask, m)
                self._last = (ab, radii)
        cv2.bitwise_not(m, self.not_arm)
        return m

    def _draw(self, ab: np.ndarray, radii: np.ndarray) -> None:
        """Fill the silhouette of capsules ab (L, 2, 3) (segment ends, base
        frame) with radii (L,) into ``mask``: every link's outline and end
        points projected in one pass, then one fillPoly, one polylines and
        a disc per end."""
        rho = radii + self.margin_m
        rho[-1] = max(rho[-1], self.tool_radius_m)
        a, b = ab[:, 0], ab[:, 1]
        seg = b - a
        length = np.sqrt(np.einsum("ij,ij->i", seg, seg))
        d = seg / np.maximum(length, 1e-9)[:, None]
        short = length < 1e-9
        if short.any():
            d[short] = (0.0, 0.0, 1.0)
        P = a[:, None, :] + self._s[None, :, None] * seg[:, None, :]              # (L, n, 3) samples
        sight = P - self._c_B
        if np.any(np.einsum("lnk,lnk->ln", sight, sight) <= (rho * rho)[:, None]):
            self.mask.fill(255)                                                   # the lens is inside the arm
            return
        e = _cross(np.broadcast_to(d[:, None, :], sight.shape), sight)            # (L, n, 3)
        en = np.sqrt(np.einsum("lnk,lnk->ln", e, e))[..., None]
        if (en > 1e-9).all():
            e = e / en
        else:                               # the line of sight runs along the axis: any perpendicular
            helper = np.where(np.abs(d[:, 2:3]) < 0.9, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]))
            fallback = _cross(d, helper)
            fallback /= np.sqrt(np.einsum("ij,ij->i", fallback, fallback))[:, None]
            e = np.where(en > 1e-9, e / np.maximum(en, 1e-12), fallback[:, None, :])
        r3 = rho[:, None, None] * e
        # polygon per link: cap a, left side a->b, cap b, right side b->a; then the 2L sphere centres
        L, n = P.shape[0], P.shape[1]
        m_pts = 2 * n + 2
        pts = np.empty((L * m_pts + 2 * L, 3))
        outline = pts[:L * m_pts].reshape(L, m_pts, 3)
        outline[:, 0] = a - rho[:, None] * d
        outline[:, 1:n + 1] = P + r3
        outline[:, n + 1] = b + rho[:, None] * d
        outline[:, n + 2:] = (P - r3)[:, ::-1]
        ends = pts[L * m_pts:]
        ends[:L] = a
        ends[L:] = b
        # to the camera frame, bearings, equidistant radius r = (2R/pi) alpha
        p_C = (pts - self._c_B) @ self._R_BC
        x, y, z = p_C[:, 0], p_C[:, 1], p_C[:, 2]
        theta = np.arctan2(y, x)
        hxy = np.hypot(x, y)
        alpha = np.arctan2(hxy, z)
        r = self._k * alpha
        cam = self.camera
        px = np.empty((len(pts), 2))
        px[:, 0] = cam.cx + r * np.cos(theta) - self.roi.x0
        px[:, 1] = cam.cy + r * np.sin(theta) - self.roi.y0
        px = np.rint(np.clip(px, -20000, 20000)).astype(np.int32)
        polys = list(px[:L * m_pts].reshape(L, m_pts, 2))
        c_px = px[L * m_pts:]
        # end discs: beta = asin(rho / dist), radius (2R/pi) beta max(1, alpha / sin alpha)
        sight_e = p_C[L * m_pts:]
        dist = np.sqrt(np.einsum("ij,ij->i", sight_e, sight_e))
        rho2 = np.concatenate([rho, rho])
        beta = np.arcsin(np.clip(rho2 / dist, 0.0, 1.0))
        alpha_e = alpha[L * m_pts:]
        stretch = np.clip(alpha_e / np.maximum(np.sin(alpha_e), 1e-6), 1.0, 4.0)
        r_px = np.ceil(self._k * beta * stretch).astype(np.int32) + self.margin_px
        m = self.mask
        cv2.fillPoly(m, polys, 255)
        if self.margin_px > 0:
            cv2.polylines(m, polys, True, 255, thickness=2 * self.margin_px + 1)
        for (u, v), rr in zip(c_px.tolist(), r_px.tolist()):
            cv2.circle(m, (u, v), rr, 255, thickness=cv2.FILLED)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """u x v over the last axis (np.cross without its per-call overhead)."""
    out = np.empty(np.broadcast_shapes(u.shape, v.shape))
    out[..., 0] = u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1]
    out[..., 1] = u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2]
    out[..., 2] = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    return out
