"""Find the end-effector mark's points in a fisheye frame by their colours.

Each of the mark's points is a small sphere of one saturated colour
(``safetyd.arm_model.MARK_COLOURS_BGR``).  In a frame, a point is the
connected blob of pixels whose hue is within ``hue_tol`` of the point's
colour and whose saturation and value are high enough; lighting scales a
primary colour but keeps its hue and its saturation.  Its image position is
the blob's centroid, sub-pixel: every pixel of the blob, grown by one pixel,
is weighted by its chroma (max - min of B, G, R) relative to the blob's
median chroma, capped at 1, so edge pixels that mix the sphere with the
background count for the fraction of the sphere they show.

A prediction (the mark projected from the encoder pose) narrows the search
to a window around each point and picks the blob nearest to it, so a
person's clothing of the same colour elsewhere in the image is never taken
for the mark.  ``observe`` also compares each blob's area with the area a
whole sphere would have there and drops points that are partly hidden (by
the arm's own links): their centroid is biased; ``observe_weighted`` also
weights the rest by how whole they are.  Points not found are absent from
the result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import cv2
import numpy as np

from safetyd.arm_model import MARK_COLOURS_BGR
from safetyd.servo import interaction
from safetyd.types import FloatArray

MARK_SPHERE_RADIUS_M = 0.03          # the mark's spheres in safetyd/models/pa10.urdf


@dataclass(frozen=True)
class MarkBlob:
    px: FloatArray        # (2,) (col, row) centroid
    area_px: int          # pixels in the blob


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
        img = img[R0:R1, C0:C1]
        hsv = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2HSV)
        hue, sat, val = hsv[..., 0].astype(np.int16), hsv[..., 1], hsv[..., 2]
        chroma = (img.max(axis=2).astype(np.float32) - img.min(axis=2).astype(np.float32))
        strong = (sat >= self.min_saturation) & (val >= self.min_value)
        if valid is not None:
            strong &= valid[R0:R1, C0:C1]
        H, W = hue.shape
        out: dict[str, MarkBlob] = {}
        for name, bgr in self.colours().items():
            h0 = int(cv2.cvtColor(np.uint8([[bgr]]), cv2.COLOR_BGR2HSV)[0, 0, 0])
            dh = np.abs(hue - h0)
            dh = np.minimum(dh, 180 - dh)                       # hue is circular
            r0, r1, c0, c1 = 0, H, 0, W
            guess = None
            if predicted_px is not None:
                if name not in predicted_px:
                    continue
                guess = np.asarray(predicted_px[name], dtype=float)
                if not np.all(np.isfinite(guess)):
                    continue
                gc, gr = guess[0] - C0, guess[1] - R0            # in the working box
                c0 = int(max(0, math.floor(gc) - self.window_px))
                r0 = int(max(0, math.floor(gr) - self.window_px))
                c1 = int(min(W, math.floor(gc) + self.window_px + 1))
                r1 = int(min(H, math.floor(gr) + self.window_px + 1))
                if c1 <= c0 or r1 <= r0:
                    continue
            mask = (strong & (dh <= self.hue_tol))[r0:r1, c0:c1]
            n, labels, stats, cents = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
            best, best_score = None, None
            for i in range(1, n):
                area = int(stats[i, cv2.CC_STAT_AREA])
                if area < self.min_area_px:
                    continue
                c = cents[i] + (c0 + C0, r0 + R0)
                # nearest to the prediction, else the largest
                score = float(np.linalg.norm(c - guess)) if guess is not None else -float(area)
                if best_score is None or score < best_score:
                    best, best_score = i, score
            if best is None:
                continue
            blob = labels == best
            area = int(blob.sum())
            # soft centroid: the blob grown by one pixel (same hue), weights min(1, chroma / median chroma)
            grown = cv2.dilate(blob.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
            grown &= (dh[r0:r1, c0:c1] <= 2 * self.hue_tol)
            ch = chroma[r0:r1, c0:c1]
            w = np.where(grown, np.minimum(1.0, ch / max(float(np.median(ch[blob])), 1.0)), 0.0)
            rows, cols = np.nonzero(w)
            ww = w[rows, cols]
            px = np.array([C0 + c0 + (cols * ww).sum() / ww.sum(), R0 + r0 + (rows * ww).sum() / ww.sum()])
            out[name] = MarkBlob(px, area)
        return out


def predict_mark_px(camera, mark_points_B: Mapping[str, FloatArray]) -> dict[str, FloatArray]:
    """{name: (col, row)} of mark points (base frame) projected by a FisheyeCamera,
    only those inside its field of view."""
    names = list(mark_points_B)
    if not names:
        return {}
    px, inside = camera.project_base(np.stack([mark_points_B[n] for n in names]))
    return {n: px[i] for i, n in enumerate(names) if inside[i]}


def expected_area_px(camera, p_B: FloatArray, sphere_radius: float = MARK_SPHERE_RADIUS_M) -> float:
    """Area (pixels) of the image of a whole sphere centred at p_B (3,).

    A sphere of radius a at distance rho subtends a half-angle beta = asin(a/rho);
    at incidence alpha the equidistant image stretches it by k radially and by
    k alpha / sin(alpha) tangentially:  A = pi (k beta)^2 alpha / sin(alpha).
    """
    theta, alpha = camera.bearing_base(np.asarray(p_B, dtype=float)[None])
    rho = float(np.linalg.norm(np.asarray(p_B) - camera.position_B))
    beta = math.asin(min(1.0, sphere_radius / max(rho, sphere_radius)))
    k = interaction.pixel_scale(camera.radius_px)
    a = float(alpha[0])
    stretch = a / math.sin(a) if a > 1e-6 else 1.0
    return math.pi * (k * beta) ** 2 * stretch


def observe_weighted(camera, image_bgr: np.ndarray, mark_points_B: Mapping[str, FloatArray],
                     detector: MarkDetector | None = None, min_area_ratio: float = 0.6,
                     full_area_ratio: float = 0.95) -> tuple[dict[str, FloatArray], dict[str, float]]:
    """({name: (col, row)}, {name: weight}) of the mark's points found near
    their prediction (mark_points_B: {name: (3,)} from the encoder pose).

    A point's blob area over a whole sphere's area, q, tells how much of it is
    hidden (by the arm's own links): points with q < min_area_ratio are
    dropped, the others weighted w = clip((q - q_min)/(q_full - q_min), 0.02, 1)^2,
    because a partly hidden sphere's centroid is biased toward its visible side."""
    det = detector or MarkDetector()
    pred = predict_mark_px(camera, mark_points_B)
    blobs = det.find(image_bgr, pred)
    obs, wts = {}, {}
    for n, b in blobs.items():
        q = b.area_px / expected_area_px(camera, mark_points_B[n])
        if q >= min_area_ratio:
            obs[n] = b.px
            wts[n] = float(np.clip((q - min_area_ratio) / (full_area_ratio - min_area_ratio), 0.02, 1.0) ** 2)
    return obs, wts


def observe(camera, image_bgr: np.ndarray, mark_points_B: Mapping[str, FloatArray],
            detector: MarkDetector | None = None, min_area_ratio: float = 0.6) -> dict[str, FloatArray]:
    """{name: (col, row)} of the mark's points found near their prediction
    that show at least min_area_ratio of a whole sphere's area."""
    return observe_weighted(camera, image_bgr, mark_points_B, detector, min_area_ratio)[0]
