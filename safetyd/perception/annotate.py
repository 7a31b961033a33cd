"""Annotated images for the demo report and the docs (the paper's Fig. 10-11).

``annotate_fisheye`` draws the foreground in red over the fisheye frame, the
arm's predicted mask as a thin outline, and each blob's box with its pattern
id; ``annotate_panorama`` unwarps the whole frame to the panorama and boxes
each blob at its azimuth and incidence extent, with the pattern id.  Both
return new BGR uint8 images and never touch the perception's state.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from safetyd.perception.pipeline import CameraPerception
from safetyd.types import PerceptionOutput

RED = (0, 0, 255)
YELLOW = (0, 255, 255)
CYAN = (255, 255, 0)


def _id_colour(pid: int) -> tuple[int, int, int]:
    rng = np.random.default_rng(pid)
    c = rng.integers(80, 256, size=3)
    return int(c[0]), int(c[1]), int(c[2])


def annotate_fisheye(image: np.ndarray, perception: CameraPerception, out: PerceptionOutput,
                     truth: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) BGR: foreground red, arm outline cyan, blob boxes and ids;
    ``truth`` (H, W) bool, when given, is outlined in yellow."""
    img = image.copy()
    fg = perception.last_foreground
    img[fg] = (0.35 * img[fg] + 0.65 * np.array(RED)).astype(np.uint8)
    arm = perception.last_arm_mask.astype(np.uint8)
    cs, _ = cv2.findContours(arm, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(img, cs, -1, CYAN, 1)
    if truth is not None:
        cs, _ = cv2.findContours(truth.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(img, cs, -1, YELLOW, 1)
    for b in out.blobs:
        x, y, w, h = b.bbox_px
        col = _id_colour(b.pattern_id)
        cv2.rectangle(img, (x, y), (x + w - 1, y + h - 1), col, 1)
        cv2.putText(img, str(b.pattern_id), (x, max(10, y - 3)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, col, 1, cv2.LINE_AA)
    h = out.health
    status = "ready" if h.ready else ("rebuilding" if h.rebuilding else perception.phase.value)
    if h.frozen:
        status += " FROZEN"
    if h.dark:
        status += " DARK"
    cv2.putText(img, f"{h.camera} #{h.seq} {status}", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1,
                cv2.LINE_AA)
    return img


def annotate_panorama(image: np.ndarray, perception: CameraPerception, out: PerceptionOutput,
                      scale: int = 2) -> np.ndarray:
    """The whole frame unwarped to the cylindrical panorama (``scale`` times
    enlarged), the foreground in red, each blob boxed with its id."""
    P = perception.pano
    pano = cv2.remap(image, P.map_x, P.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    fg = cv2.remap(perception.last_foreground.astype(np.uint8), P.map_x, P.map_y, cv2.INTER_NEAREST) > 0
    pano[fg] = (0.35 * pano[fg] + 0.65 * np.array(RED)).astype(np.uint8)
    pano = cv2.resize(pano, (P.width * scale, P.height * scale), interpolation=cv2.INTER_NEAREST)
    for b in out.blobs:
        o = perception.patterns.get(b.pattern_id)
        if o is None or o.patch is None:
            continue
        c0 = o.patch_col
        w = o.patch.shape[1]
        r0 = int(max(0, math.floor(float(P.incidence_to_row(b.incidence_top)))))
        r1 = int(min(P.height - 1, math.ceil(float(P.incidence_to_row(b.incidence_bottom)))))
        col = _id_colour(b.pattern_id)
        for cc in ([c0] if c0 + w <= P.width else [c0, c0 - P.width]):
            cv2.rectangle(pano, (cc * scale, r0 * scale), ((cc + w) * scale - 1, r1 * scale + scale - 1), col, 1)
            cv2.putText(pano, str(b.pattern_id), (cc * scale, max(10, r0 * scale - 3)), cv2.FONT_HERSHEY_SIMPLEX,
                        0.45, col, 1, cv2.LINE_AA)
    return pano


def pattern_strip(perception: CameraPerception, height: int = 96) -> np.ndarray:
    """The current pattern patch of every known object side by side, with
    its id (the paper's Fig. 2, right)."""
    tiles = []
    for o in perception.patterns.objects:
        if o.patch is None or o.patch.size == 0:
            continue
        p = o.patch
        s = height / max(p.shape[0], 1)
        t = cv2.resize(p, (max(1, int(round(p.shape[1] * s))), height), interpolation=cv2.INTER_NEAREST)
        t = cv2.copyMakeBorder(t, 14, 2, 2, 2, cv2.BORDER_CONSTANT, value=(0, 0, 0))
        cv2.putText(t, str(o.id) + ("" if o.lost == 0 else "*"), (2, 11), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    _id_colour(o.id), 1, cv2.LINE_AA)
        tiles.append(t)
    if not tiles:
        return np.zeros((height + 16, 32, 3), np.uint8)
    return np.concatenate(tiles, axis=1)
