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

which is the same vector at every sample (p_i - c = a - c + t_i (b - a) and
d is parallel to b - a), so it is computed once per link;
the caps end at a - rho d and b + rho d.  These outline points are
projected through the camera model (equidistant, so the curved silhouette is
followed exactly at the samples) and filled as one polygon per link; each end
also gets a disc of the sphere's projected radius, and the polygon's outline
is drawn ``margin_px`` thick, which dilates the mask a little.  Capsules are
inflated by ``margin_m`` (encoder and model error); the tool link (the last
link that is not a ball: ``ArmModel`` lists links in chain order, with side
branches such as the end-effector mark's balls after the link they hang
from) is widened to ``tool_radius_m``: the tool and the mark sit around it.
A ball (a zero-length capsule: the mark's points are collision spheres, so
they count for the distance checks) that itself lies inside the drawn tool
capsule is not drawn: the widening is its margin (the PA10's balls: 7 cm off
the axis, 3 cm radius, inside 10.5 cm, so 5 mm, as before they were links);
a ball that reaches out of it is drawn with its own radius plus
``margin_m``.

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
        self._k = 2.0 * camera.radius_px / math.pi
        self._s_list = np.linspace(0.0, 1.0, self.n).tolist()               # sample positions along a link
        self._R_list = np.asarray(camera.X_BC[:3, :3], float).tolist()      # base -> camera: p_C = (p_B - c) R
        self._c_list = np.asarray(camera.X_BC[:3, 3], float).tolist()       # the lens centre, base frame
        self._ox, self._oy = float(camera.cx - roi.x0), float(camera.cy - roi.y0)
        self._last: tuple[list, list] | None = None     # (segments, radii) of the silhouette in ``previous``
        self._box = (0, 0, 0, 0)                   # (x, y, w, h) holding ``mask``'s silhouette
        self._prev_box = (0, 0, 0, 0)              # ... and ``previous``'s

    def draw(self, links: Sequence[LinkState]) -> np.ndarray:
        """The arm's mask (h, w) uint8 (255 on the arm) for these link
        capsules, in ``mask``; the one drawn before moves to ``previous``.
        Each buffer keeps the box that holds its silhouette, so clearing and
        copying touch that box only."""
        self.previous, self.mask = self.mask, self.previous
        self._prev_box, self._box = self._box, self._prev_box
        self._not_arm_fresh = False
        m = self.mask
        x, y, w, h = self._box                                # this buffer's old silhouette
        m[y:y + h, x:x + w] = 0
        if not links:
            self._box = (0, 0, 0, 0)
            self._last = None
            return m
        segs, radii = self._silhouette_capsules(links)
        if self._last is not None and self._last == (segs, radii):
            self._box = x, y, w, h = self._prev_box            # the arm has not moved: the same silhouette
            m[y:y + h, x:x + w] = self.previous[y:y + h, x:x + w]
        else:
            self._box = self._draw(segs, radii)
            self._last = (segs, radii)
        return m

    def _silhouette_capsules(self, links: Sequence[LinkState]) -> tuple[list, list[float]]:
        """The capsules to draw, [(a, b)] as [x, y, z] lists, and their radii:
        the tool link last (``_draw`` widens the last one), the balls that
        lie inside the drawn tool capsule left out."""
        segs = [(_xyz(l.a), _xyz(l.b)) for l in links]
        radii = [float(l.radius) for l in links]
        # the tool link: the last that is not a ball (``ArmModel`` gives links in chain order, side
        # branches such as the mark's balls after the link they hang from)
        tool = max((i for i, (a, b) in enumerate(segs) if a != b), default=len(segs) - 1)
        ta, tb = segs[tool]
        drawn_tool = max(radii[tool] + self.margin_m, self.tool_radius_m)
        keep = [i for i, ((a, b), r) in enumerate(zip(segs, radii))
                if i != tool and not (a == b and _point_segment_distance(a, ta, tb) + r <= drawn_tool)]
        return [segs[i] for i in keep] + [(ta, tb)], [radii[i] for i in keep] + [radii[tool]]

    @property
    def box(self) -> tuple[int, int, int, int]:
        """(x, y, w, h) outside which ``mask`` is zero ((0, 0, 0, 0): empty)."""
        return self._box

    @property
    def not_arm(self) -> np.ndarray:
        """(h, w) uint8, the complement of ``mask`` (computed when first asked for after a draw)."""
        if not self._not_arm_fresh:
            cv2.bitwise_not(self.mask, self._not_arm)
            self._not_arm_fresh = True
        return self._not_arm

    def _draw(self, segs: list, radii: list[float]) -> tuple[int, int, int, int]:
        """Fill the silhouette of capsules ``segs`` [(a, b)] (segment ends,
        base frame, [x, y, z] lists) with ``radii`` into ``mask`` (cleared):
        one fillPoly of every link's outline, one polylines (the margin) and
        a disc per distinct end point.  Returns the box (x, y, w, h) that
        holds what was drawn.  The ~100 outline points are computed
        with Python floats: at this size numpy's cost is its per-call
        overhead, several times the arithmetic (docs/performance.md)."""
        H, W = self.mask.shape
        rho = [r + self.margin_m for r in radii]
        rho[-1] = max(rho[-1], self.tool_radius_m)             # the tool link (``_silhouette_capsules``)
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self._R_list
        cx, cy, cz = self._c_list
        k, ox, oy, s = self._k, self._ox, self._oy, self._s_list
        atan2, hypot, sqrt = math.atan2, math.hypot, math.sqrt
        outline: list[int] = []
        discs: dict[tuple[int, int], int] = {}
        for ((ax, ay, az), (bx, by, bz)), r in zip(segs, rho):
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
            # e = d x (a + t s) / |.| rho is the same vector at every sample (d is parallel to s): the
            # outline's offset, perpendicular to the axis and the line of sight
            ex, ey, ez = dy * az - dz * ay, dz * ax - dx * az, dx * ay - dy * ax
            en = sqrt(ex * ex + ey * ey + ez * ez)
            if en <= 1e-9:                              # the line of sight runs along the axis: any perpendicular
                hx, hy, hz = (0.0, 0.0, 1.0) if abs(dz) < 0.9 else (1.0, 0.0, 0.0)
                ex, ey, ez = dy * hz - dz * hy, dz * hx - dx * hz, dx * hy - dy * hx
                en = sqrt(ex * ex + ey * ey + ez * ez)
            f = r / en
            ex, ey, ez = ex * f, ey * f, ez * f
            rr2 = r * r
            left: list[tuple[float, float, float]] = []
            right: list[tuple[float, float, float]] = []
            for t in s:
                px, py, pz = ax + t * sx, ay + t * sy, az + t * sz
                if px * px + py * py + pz * pz <= rr2:
                    self.mask.fill(255)                   # the lens is inside the arm
                    return 0, 0, W, H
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
        # what was drawn: the outline's points grown by the thick line's reach, and the discs
        pad = self.margin_px + 2
        us, vs = outline[0::2], outline[1::2]
        x0, x1, y0, y1 = min(us) - pad, max(us) + pad + 1, min(vs) - pad, max(vs) + pad + 1
        for (u, v), rr in discs.items():
            x0, x1, y0, y1 = min(x0, u - rr - 1), max(x1, u + rr + 2), min(y0, v - rr - 1), max(y1, v + rr + 2)
        x0, x1, y0, y1 = max(x0, 0), min(x1, W), max(y0, 0), min(y1, H)
        return (x0, y0, x1 - x0, y1 - y0) if x0 < x1 and y0 < y1 else (0, 0, 0, 0)


def _xyz(v) -> list[float]:
    """A point as a list of three Python floats."""
    return v.tolist() if isinstance(v, np.ndarray) else [float(c) for c in v]


def _point_segment_distance(p: list[float], a: list[float], b: list[float]) -> float:
    """Distance from point p to segment a-b (lists of three floats)."""
    sx, sy, sz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    wx, wy, wz = p[0] - a[0], p[1] - a[1], p[2] - a[2]
    ss = sx * sx + sy * sy + sz * sz
    t = 0.0 if ss <= 0.0 else min(max((wx * sx + wy * sy + wz * sz) / ss, 0.0), 1.0)
    dx, dy, dz = wx - t * sx, wy - t * sy, wz - t * sz
    return math.sqrt(dx * dx + dy * dy + dz * dz)
