"""Find the end-effector mark's points in a fisheye frame by their colours.

Each of the mark's points is a small sphere of one saturated colour
(``safetyd.arm_model.MARK_COLOURS_BGR``).  In a frame, a point is the
connected blob of pixels whose hue is within ``hue_tol`` of the point's
colour and whose saturation and value are high enough; lighting scales a
primary colour but keeps its hue and its saturation.  Its image position is
the blob's centroid, sub-pixel: the blob grown by one pixel, each pixel
weighted by the fraction of it the sphere covers.  Pixels of the blob's
interior (its 3x3 erosion) count 1; an edge pixel counts its chroma (max -
min of B, G, R) over the largest interior chroma within 2 px, capped at 1
(its mix with the background).  The reference is local because the spheres
are shaded: a reference for the whole blob (its median chroma) made the
darker side count less and moved the centroid 0.1-0.2 px toward the light.

A prediction (the mark projected from the encoder pose) narrows the search
to a window around each point and picks the blob nearest to it, so a
person's clothing of the same colour elsewhere in the image is never taken
for the mark.  ``observe_weighted`` compares each blob's area with the area
a whole sphere would have there: a partly hidden sphere's centroid is the
centroid of its visible part.  With the arm's occlusion prediction
(``safetyd.servo.occlusion``: which side of the sphere the arm hides) the
centroid is moved back to the sphere's centre by the centroid offset of a
disc cut by a chord that leaves the observed area, in the direction the
prediction gives or, when less than ``chord_from_shape_below`` of the
sphere shows, across the chord as the blob's own second moments give it;
points showing less than ``min_visible`` of a sphere are dropped, the others
weighted by the fraction shown.  Points not found are absent from the result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Mapping

import cv2
import numpy as np

from safetyd import geometry
from safetyd.arm_model import MARK_COLOURS_BGR
from safetyd.servo import interaction
from safetyd.types import FloatArray

MARK_SPHERE_RADIUS_M = 0.03          # the mark's spheres in safetyd/models/pa10.urdf


_K3 = np.ones((3, 3), np.uint8)
_K5 = np.ones((5, 5), np.uint8)


@lru_cache(maxsize=64)
def _hue_of(bgr: tuple[int, int, int]) -> int:
    """OpenCV hue (0..179) of a BGR colour."""
    return int(cv2.cvtColor(np.uint8([[bgr]]), cv2.COLOR_BGR2HSV)[0, 0, 0])


def _hue_band(hue: np.ndarray, h0: int, tol: int) -> np.ndarray:
    """255 where the circular hue distance min(|h - h0|, 180 - |h - h0|) <= tol, else 0."""
    lo, hi = h0 - tol, h0 + tol
    m = cv2.inRange(hue, max(lo, 0), min(hi, 179))
    if lo < 0:
        m = cv2.bitwise_or(m, cv2.inRange(hue, lo + 180, 179))
    if hi > 179:
        m = cv2.bitwise_or(m, cv2.inRange(hue, 0, hi - 180))
    return m


@dataclass(frozen=True)
class MarkBlob:
    px: FloatArray        # (2,) (col, row) centroid
    area_px: int          # pixels in the blob
    cov: FloatArray | None = None   # (2, 2) second central moments of the same weights (px^2)


@dataclass(frozen=True)
class MarkDetector:
    colours_bgr: Mapping[str, tuple[int, int, int]] | None = None    # default: MARK_COLOURS_BGR
    hue_tol: int = 10              # OpenCV hue units (0..179, 2 deg each)
    min_saturation: int = 150
    min_value: int = 60
    min_area_px: int = 4
    window_px: int = 60            # half-size of the search window around a prediction

    def colours(self) -> Mapping[str, tuple[int, int, int]]:
        return MARK_COLOURS_BGR if self.colours_bgr is None else self.colours_bgr

    def find(self, image_bgr: np.ndarray, predicted_px: Mapping[str, FloatArray] | None = None,
             valid: np.ndarray | None = None) -> dict[str, MarkBlob]:
        """{point name: MarkBlob} of the mark's points found in image_bgr
        (H, W, 3) uint8.  predicted_px: optional {name: (col, row)} to search
        near (names missing from it are not searched); valid: optional (H, W)
        bool mask of usable pixels (e.g. the lens circle)."""
        img = np.asarray(image_bgr)
        H, W = img.shape[:2]
        # work in the bounding box of every prediction's window (the whole image without predictions)
        R0, R1, C0, C1 = 0, H, 0, W
        if predicted_px is not None:
            g = np.array([p for p in predicted_px.values() if np.all(np.isfinite(p))], dtype=float).reshape(-1, 2)
            if len(g) == 0:
                return {}
            C0 = int(max(0, math.floor(g[:, 0].min()) - self.window_px))
            C1 = int(min(W, math.floor(g[:, 0].max()) + self.window_px + 1))
            R0 = int(max(0, math.floor(g[:, 1].min()) - self.window_px))
            R1 = int(min(H, math.floor(g[:, 1].max()) + self.window_px + 1))
            if C1 <= C0 or R1 <= R0:
                return {}
        box = np.ascontiguousarray(img[R0:R1, C0:C1])
        hsv = cv2.cvtColor(box, cv2.COLOR_BGR2HSV)
        hue = np.ascontiguousarray(hsv[:, :, 0])
        # saturation >= min_saturation and value >= min_value (any hue), 255 / 0
        strong = cv2.inRange(hsv, (0, self.min_saturation, self.min_value), (255, 255, 255))
        if valid is not None:
            strong[~valid[R0:R1, C0:C1]] = 0
        H, W = hue.shape
        out: dict[str, MarkBlob] = {}
        wp = self.window_px
        for name, bgr in self.colours().items():
            h0 = _hue_of(bgr)
            r0, r1, c0, c1 = 0, H, 0, W
            guess = None
            if predicted_px is not None:
                if name not in predicted_px:
                    continue
                gx, gy = (float(v) for v in predicted_px[name])
                if not (math.isfinite(gx) and math.isfinite(gy)):
                    continue
                guess = (gx, gy)
                fc, fr = math.floor(gx - C0), math.floor(gy - R0)   # in the working box
                c0, r0 = max(0, fc - wp), max(0, fr - wp)
                c1, r1 = min(W, fc + wp + 1), min(H, fr + wp + 1)
                if c1 <= c0 or r1 <= r0:
                    continue
            mask = cv2.bitwise_and(_hue_band(hue[r0:r1, c0:c1], h0, self.hue_tol), strong[r0:r1, c0:c1])
            # components only inside the bounding box of the colour's pixels (same components, less work)
            bx, by, bw, bh = cv2.boundingRect(mask)
            if bw == 0:
                continue
            c0, r0 = c0 + bx, r0 + by
            n, labels, stats, cents = cv2.connectedComponentsWithStats(
                np.ascontiguousarray(mask[by:by + bh, bx:bx + bw]), connectivity=8)
            best, best_score = 0, math.inf
            for i, (st, ce) in enumerate(zip(stats[1:].tolist(), cents[1:].tolist()), start=1):
                if st[4] < self.min_area_px:
                    continue
                if guess is not None:      # nearest to the prediction
                    score = math.hypot(ce[0] + c0 + C0 - guess[0], ce[1] + r0 + R0 - guess[1])
                else:                      # the largest
                    score = -st[4]
                if score < best_score:
                    best, best_score = i, score
            if best == 0:
                continue
            out[name] = self._blob(box, hue, h0, labels, stats, best, r0, c0, bh, bw, R0, C0)
        return out

    def candidates(self, image_bgr: np.ndarray, valid: np.ndarray | None = None, per_colour: int = 2,
                   max_area_px: float = math.inf) -> dict[str, list[MarkBlob]]:
        """{point name: up to ``per_colour`` blobs of its colour anywhere in the
        image, largest first}, each between ``min_area_px`` and ``max_area_px``
        pixels: the candidates of a search that does not lean on a prediction
        (``safetyd.servo.mark_search``; clothing of a mark colour is among them)."""
        img = np.ascontiguousarray(image_bgr)
        H, W = img.shape[:2]
        hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
        hue = np.ascontiguousarray(hsv[:, :, 0])
        strong = cv2.inRange(hsv, (0, self.min_saturation, self.min_value), (255, 255, 255))
        if valid is not None:
            strong[~valid] = 0
        out: dict[str, list[MarkBlob]] = {}
        for name, bgr in self.colours().items():
            h0 = _hue_of(bgr)
            mask = cv2.bitwise_and(_hue_band(hue, h0, self.hue_tol), strong)
            bx, by, bw, bh = cv2.boundingRect(mask)
            if bw == 0:
                continue
            n, labels, stats, _ = cv2.connectedComponentsWithStats(
                np.ascontiguousarray(mask[by:by + bh, bx:bx + bw]), connectivity=8)
            areas = stats[1:, 4]
            keep = np.flatnonzero((areas >= self.min_area_px) & (areas <= max_area_px)) + 1
            keep = keep[np.argsort(-stats[keep, 4], kind="stable")][:per_colour]
            if len(keep):
                out[name] = [self._blob(img, hue, h0, labels, stats, int(i), by, bx, bh, bw, 0, 0)
                             for i in keep]
        return out

    def _blob(self, box, hue, h0, labels, stats, i, r0, c0, bh, bw, R0, C0) -> MarkBlob:
        """The MarkBlob of component i of ``labels`` (the colour mask's
        components in the box whose corner is (r0, c0) of the working box
        ``box``, itself at (R0, C0) of the image)."""
        H, W = hue.shape
        # the blob's bounding box, grown by the centroid's margin (it may reach past the colour's box)
        x, y, w, h, area = stats[i].tolist()
        m = 3
        wx0, wy0 = max(-c0, x - m), max(-r0, y - m)
        wx1, wy1 = min(W - c0, x + w + m), min(H - r0, y + h + m)
        blob = np.zeros((wy1 - wy0, wx1 - wx0), np.uint8)
        ly0, lx0 = max(0, wy0), max(0, wx0)
        ly1, lx1 = min(bh, wy1), min(bw, wx1)
        blob[ly0 - wy0:ly1 - wy0, lx0 - wx0:lx1 - wx0] = labels[ly0:ly1, lx0:lx1] == i
        ry0, ry1, rx0, rx1 = r0 + wy0, r0 + wy1, c0 + wx0, c0 + wx1
        near_hue = _hue_band(hue[ry0:ry1, rx0:rx1], h0, 2 * self.hue_tol)
        cx, cy, cov = self._centroid(box[ry0:ry1, rx0:rx1], blob, near_hue)
        return MarkBlob(np.array([cx + C0 + rx0, cy + R0 + ry0]), int(area), cov)

    @staticmethod
    def _centroid(roi_bgr: np.ndarray, blob: np.ndarray, near_hue: np.ndarray) -> tuple[float, float, FloatArray]:
        """(col, row) in the ROI of the blob's coverage-weighted centroid, and
        the (2, 2) second central moments of those weights (blob: uint8 0/1;
        near_hue: 255 where the hue is close enough to grow into)."""
        b, g, r = cv2.split(roi_bgr)
        # chroma = max(B, G, R) - min(B, G, R)
        ch = cv2.subtract(cv2.max(cv2.max(b, g), r), cv2.min(cv2.min(b, g), r)).astype(np.float32)
        interior = cv2.erode(blob, _K3, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        grown = cv2.bitwise_and(cv2.dilate(blob, _K3), near_hue)
        # reference chroma of an edge pixel: the largest interior chroma within 2 px
        ref = cv2.dilate(ch * interior, _K5)
        if not interior.any():                      # a blob too thin for an interior: its median
            ref[:] = max(float(np.median(ch[blob > 0])), 1.0)
        ref[ref <= 0] = max(float(ref.max()), 1.0)
        w = np.minimum(1.0, ch / ref)
        w[interior > 0] = 1.0
        w[grown == 0] = 0.0
        mo = cv2.moments(w)
        m00 = mo["m00"]
        cov = np.array([[mo["mu20"], mo["mu11"]], [mo["mu11"], mo["mu02"]]]) / m00
        return mo["m10"] / m00, mo["m01"] / m00, cov


def predict_mark_px(camera, mark_points_B: Mapping[str, FloatArray]) -> dict[str, FloatArray]:
    """{name: (col, row)} of mark points (base frame) projected by a FisheyeCamera,
    only those inside its field of view."""
    names = list(mark_points_B)
    if not names:
        return {}
    px, inside = camera.project_base(np.stack([mark_points_B[n] for n in names]))
    return {n: px[i] for i, n in enumerate(names) if inside[i]}


def expected_areas_px(camera, p_B: FloatArray, sphere_radius: float = MARK_SPHERE_RADIUS_M) -> FloatArray:
    """(N,) ``expected_area_px`` of spheres centred at p_B (N, 3)."""
    p_B = np.asarray(p_B, dtype=float).reshape(-1, 3)
    _, alpha = camera.bearing_base(p_B)
    rho = np.linalg.norm(p_B - camera.position_B, axis=1)
    return _sphere_areas(interaction.pixel_scale(camera.radius_px), alpha, rho, sphere_radius)


def _sphere_areas(k: float, alpha: FloatArray, rho: FloatArray, sphere_radius: float = MARK_SPHERE_RADIUS_M):
    """pi (k beta)^2 alpha / sin(alpha), beta = asin(a / rho)."""
    beta = np.arcsin(np.minimum(1.0, sphere_radius / np.maximum(rho, sphere_radius)))
    stretch = np.where(alpha > 1e-6, alpha / np.sin(np.maximum(alpha, 1e-6)), 1.0)
    return np.pi * (k * beta) ** 2 * stretch


def expected_area_px(camera, p_B: FloatArray, sphere_radius: float = MARK_SPHERE_RADIUS_M) -> float:
    """Area (pixels) of the image of a whole sphere centred at p_B (3,).

    A sphere of radius a at distance rho subtends a half-angle beta = asin(a/rho);
    at incidence alpha the equidistant image stretches it by k radially and by
    k alpha / sin(alpha) tangentially:  A = pi (k beta)^2 alpha / sin(alpha).
    """
    return float(expected_areas_px(camera, np.asarray(p_B, dtype=float)[None], sphere_radius)[0])


def _disc_cut_table(n: int = 400) -> tuple[FloatArray, FloatArray]:
    """(f, x): a disc of unit radius cut by a chord, f the fraction left
    visible, x the distance of the visible part's centroid from the centre.
    A segment of half-angle phi has area phi - sin(phi) cos(phi) (of pi) and
    its centroid at 4 sin^3(phi) / (3 (2 phi - sin 2 phi)); f > 1/2 is the
    disc less the opposite segment: x = x_seg(1 - f) (1 - f) / f."""
    phi = np.linspace(1e-4, math.pi / 2, n)
    f_seg = (phi - np.sin(phi) * np.cos(phi)) / math.pi           # 0 .. 1/2
    x_seg = 4 * np.sin(phi) ** 3 / (3 * (2 * phi - np.sin(2 * phi)))
    f = np.concatenate([f_seg, 1.0 - f_seg[::-1]])
    x = np.concatenate([x_seg, (x_seg * f_seg / (1.0 - f_seg))[::-1]])
    return f, x


_CUT_F, _CUT_X = _disc_cut_table()


def disc_cut_offset(f: float) -> float:
    """Distance (in radii) of the centroid of the part of a disc left when a
    chord cuts it down to the fraction f of its area (0 for f >= 1)."""
    return float(np.interp(min(max(f, 0.0), 1.0), _CUT_F, _CUT_X, right=0.0))


def _chord_correction(cov: FloatArray, offset: FloatArray, f: float, area: float,
                      theta: float, alpha: float) -> FloatArray:
    """(2,) image vector from a cut sphere's image centre to its blob's centroid,
    with the chord's normal from the blob's own second moments.

    The whole sphere's image is an ellipse of radius k beta radially and
    k beta alpha/sin(alpha) tangentially (``expected_area_px``); scaled back to
    a disc (tangential axis by sin(alpha)/alpha), a disc cut by a chord is
    narrowest across the chord, so the moments' minor axis is the direction of
    the visible part's centroid from the centre (the sign: the occlusion
    model's offset), at ``disc_cut_offset(f)`` radii."""
    c, s = math.cos(theta), math.sin(theta)
    Rm = np.array([[c, s], [-s, c]])                       # image -> (radial, tangential)
    stretch = alpha / math.sin(alpha) if alpha > 1e-6 else 1.0
    S = np.array([1.0, 1.0 / stretch])
    cn = (Rm @ cov @ Rm.T) * np.outer(S, S)
    _, vec = np.linalg.eigh(cn)
    e = vec[:, 0]
    if e @ (S * (Rm @ offset)) < 0:
        e = -e
    k_beta = math.sqrt(area / (math.pi * stretch))
    return Rm.T @ (disc_cut_offset(f) * k_beta * e / S)


def observe_weighted(camera, image_bgr: np.ndarray, mark_points_B: Mapping[str, FloatArray],
                     detector: MarkDetector | None = None, occlusion: Mapping | None = None,
                     min_visible: float = 0.3, whole_area_ratio: float = 0.94,
                     chord_from_shape_below: float = 0.8) -> tuple[dict[str, FloatArray], dict[str, float]]:
    """({name: (col, row)}, {name: weight}) of the mark's points found near
    their prediction (mark_points_B: {name: (3,)} from the encoder pose).

    A point's blob area over a whole sphere's area, over ``whole_area_ratio``
    (what a whole sphere's blob shows: its faint edge is below the detector's
    thresholds; 0.94 measured), is the fraction f of the sphere shown.

    With ``occlusion`` ({name: (offset_px (2,), visible fraction)} from
    ``safetyd.servo.occlusion.MarkOcclusion.predict``, or a function of the
    set of names that need it returning that: only blobs with
    min_visible <= f < 0.98 do: above, the correction is under 0.02 radii), a point predicted
    partly hidden is moved back toward its centre, against the predicted
    offset's direction, by ``disc_cut_offset(f)`` sphere radii; points with
    f < min_visible are dropped and the others weighted w = f.  Below
    f = ``chord_from_shape_below`` the direction is the one across the chord
    from the blob's second moments (``_chord_correction``; the prediction
    only picks the sign): the ray-cast shapes are not the rendered ones, and
    on random poses the predicted direction was the larger error there
    (docs/servoing.md section 4; 0.8: where the two errors cross).

    Without it the centroids are taken as they are, points whose area ratio
    is under 0.6 dropped and the rest weighted ((ratio - 0.6)/0.35)^2 <= 1."""
    det = detector or MarkDetector()
    names = list(mark_points_B)
    if not names:
        return {}, {}
    # one projection for the predictions and the expected areas
    p_C = geometry.transform_points(camera.X_CB, np.stack([mark_points_B[n] for n in names]))
    theta, alpha = camera.ray_to_bearing(p_C)
    px = camera.bearing_to_pixel(theta, alpha)
    inside = alpha <= camera.max_incidence
    blobs = det.find(image_bgr, {n: px[i] for i, n in enumerate(names) if inside[i]})
    obs, wts = {}, {}
    if not blobs:
        return obs, wts
    a_all = _sphere_areas(interaction.pixel_scale(camera.radius_px), alpha, np.linalg.norm(p_C, axis=1))
    areas = {n: float(a_all[names.index(n)]) for n in blobs}
    frac = {n: min(1.0, b.area_px / areas[n] / whole_area_ratio) for n, b in blobs.items()}
    if callable(occlusion):
        occlusion = occlusion({n for n, f in frac.items() if min_visible <= f < 0.98})
    for n, b in blobs.items():
        area, f = areas[n], frac[n]
        if occlusion is None:
            q = b.area_px / area
            if q >= 0.6:
                obs[n] = b.px
                wts[n] = float(np.clip((q - 0.6) / 0.35, 0.02, 1.0) ** 2)
            continue
        if f < min_visible:
            continue
        px = b.px
        offset, visible = occlusion.get(n, (None, 1.0))
        norm = float(np.hypot(*offset)) if offset is not None else 0.0
        if visible < 0.98 and norm > 1e-6:
            i = names.index(n)
            if f < chord_from_shape_below and b.cov is not None:
                px = px - _chord_correction(b.cov, offset, f, area, float(theta[i]), float(alpha[i]))
            else:
                px = px - offset / norm * (disc_cut_offset(f) * math.sqrt(area / math.pi))
        obs[n] = px
        wts[n] = f
    return obs, wts


def observe(camera, image_bgr: np.ndarray, mark_points_B: Mapping[str, FloatArray],
            detector: MarkDetector | None = None, min_area_ratio: float = 0.6) -> dict[str, FloatArray]:
    """{name: (col, row)} of the mark's points found near their prediction
    that show at least min_area_ratio of a whole sphere's area (centroids as found)."""
    det = detector or MarkDetector()
    pred = predict_mark_px(camera, mark_points_B)
    return {n: b.px for n, b in det.find(image_bgr, pred).items()
            if b.area_px >= min_area_ratio * expected_area_px(camera, mark_points_B[n])}
