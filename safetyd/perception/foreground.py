"""Frame level: refining the raw mask into blobs.

1. Frame differencing.  The moving pixels are those that changed since the
   previous frame, |n_t - n_{t-1}| > tau (grey of the per-channel absolute
   difference).  Background subtraction says *what differs from the empty
   scene*; frame differencing says *what moves*.  They are combined per blob
   (only blobs' boxes are differenced): a blob with motion inside it is a
   moving object; a blob without motion is tested for being a ghost (below).
   The same frame difference, on a sparse grid, tells a frozen source and a
   light switch while the initial model is still being collected.
2. Two morphological operations on the raw mask (the paper's): an opening
   (3x3) erases isolated points and thin lines caused by noise and flicker,
   then a closing (5x5) joins the parts of one body split by a thin gap.
3. Connected components: outer contours (Suzuki border following, which on
   a sparse mask costs a tenth of a labelling pass), each with its pixel area,
   bounding box and filled mask patch; components under ``min_area`` pixels
   are dropped.
4. Ghost test.  Where the model is wrong (a person who stood still through
   the initial window and then left, a region the arm uncovered, a part of
   the image relit imperfectly after a light switch) the mask shows a blob
   that does not move.  Two cues tell it from an object: motion (an object
   that enters the view moves; the arm uncovering pixels does not count) and
   the outline (a real object's outline is an edge of the current frame; a
   ghost's outline is an edge of the model, if of anything).  With g_frame
   and g_model the mean gradient on the outline in the frame and the model
   (``border_contrast``), a still blob is a ghost when

       never moved:   not g_frame >= max(1.25 g_model, 30)   (no evidence of an object),
                      or the frame inside it correlates with a textured model
                      (the same scene under another light: ``looks_like_object``)
       moved before:  g_frame < 0.8 g_model                   (evidence of a ghost)

   and its pixels are absorbed into the model.  Blobs that never moved are
   reported only once their outline says they are objects.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

_OPEN = cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3))
_CLOSE = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
_ARM_GROW = cv2.getStructuringElement(cv2.MORPH_RECT, (7, 7))


@dataclass
class RawBlob:
    """A connected component of the refined mask, in crop coordinates.

    x, y, w, h: bounding box.  mask: (h, w) uint8 255 on the component.
    contour: (N, 1, 2) int32 outer contour, crop coordinates.
    """

    x: int
    y: int
    w: int
    h: int
    area: int
    mask: np.ndarray
    contour: np.ndarray
    cx: float                 # centroid, crop coordinates
    cy: float
    motion: int = 0           # moving pixels inside


class FrameLevel:
    """Operations of the frame level over a (h, w) crop."""

    def __init__(self, shape: tuple[int, int], motion_threshold: float, max_patches: int = 200):
        self.shape = shape
        self.tau = float(motion_threshold)
        self.max_patches = int(max_patches)
        self._tmp = np.zeros(shape, np.uint8)

    def refine(self, raw: np.ndarray, out: np.ndarray,
               dirty: tuple[int, int, int, int] | None = None) -> list[tuple[int, int, int, int]]:
        """Opening (3x3) then closing (5x5) of the raw mask into ``out``.

        Applied patch by patch around the raw components: a component whose
        box cannot hold the opening's 3x3 square is erased by the opening
        anyway, and the others are opened and closed in their box grown by
        the kernels' reach, so the result equals the whole-image operation
        (up to components closer than that reach) at the cost of the
        foreground's size, not the image's.  With more than ``max_patches``
        components (a light switch, heavy noise) the whole image is done.
        ``dirty`` (x, y, w, h): a box outside which ``out`` is already zero
        (default: unknown, all of it is cleared).  Returns the boxes
        (x, y, w, h) that can hold foreground."""
        contours, _ = cv2.findContours(raw, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        boxes = [r for r in map(cv2.boundingRect, contours) if r[2] >= 3 and r[3] >= 3]
        if len(boxes) > self.max_patches:
            cv2.morphologyEx(raw, cv2.MORPH_OPEN, _OPEN, self._tmp)
            cv2.morphologyEx(self._tmp, cv2.MORPH_CLOSE, _CLOSE, out)
            return [(0, 0, raw.shape[1], raw.shape[0])]
        if dirty is None:
            out.fill(0)
        else:
            dx, dy, dw, dh = dirty
            out[dy:dy + dh, dx:dx + dw] = 0
        grown = []
        H, W = raw.shape
        pad = 4
        for x, y, w, h in boxes:
            x0, y0, x1, y1 = max(x - pad, 0), max(y - pad, 0), min(x + w + pad, W), min(y + h + pad, H)
            p = cv2.morphologyEx(raw[y0:y1, x0:x1], cv2.MORPH_OPEN, _OPEN)
            p = cv2.morphologyEx(p, cv2.MORPH_CLOSE, _CLOSE)
            sub = out[y0:y1, x0:x1]
            cv2.bitwise_or(sub, p, sub)
            grown.append((x0, y0, x1 - x0, y1 - y0))
        return grown

    def motion_in(self, crop: np.ndarray, prev: np.ndarray, arm_now: np.ndarray, arm_before: np.ndarray,
                  b: "RawBlob") -> int:
        """Moving pixels of a blob: |n_t - n_{t-1}| > tau (grey of the
        per-channel difference) on the blob's mask, leaving out the arm's
        masks of both frames grown by 3 px (the arm uncovering pixels, or
        its outline and shading, is not motion of an object)."""
        rows, cols = slice(b.y, b.y + b.h), slice(b.x, b.x + b.w)
        d = cv2.cvtColor(cv2.absdiff(crop[rows, cols], prev[rows, cols]), cv2.COLOR_BGR2GRAY)
        _, m = cv2.threshold(d, self.tau, 255, cv2.THRESH_BINARY)
        cv2.bitwise_and(m, b.mask, m)
        arm = cv2.bitwise_or(arm_now[rows, cols], arm_before[rows, cols])
        if cv2.countNonZero(arm):
            cv2.subtract(m, cv2.dilate(arm, _ARM_GROW), m)
        return cv2.countNonZero(m)


def changed_share(crop: np.ndarray, prev: np.ndarray, grid: tuple[np.ndarray, np.ndarray], tau: float) -> float:
    """Share of the grid points (ys, xs) whose grey difference exceeds tau."""
    ys, xs = grid
    d = np.abs(crop[ys, xs].astype(np.int16) - prev[ys, xs]).max(axis=1)
    return float(np.count_nonzero(d > tau)) / max(len(ys), 1)


def identical(crop: np.ndarray, prev: np.ndarray) -> bool:
    """The same image twice (a frozen source)?  Checked on three rows first;
    sensor noise makes live frames differ almost everywhere."""
    h = crop.shape[0]
    for r in (h // 4, h // 2, 3 * h // 4):
        if crop[r].tobytes() != prev[r].tobytes():      # (np.array_equal's own cost is ~10x a row's compare)
            return False
    return cv2.norm(crop, prev, cv2.NORM_INF) == 0


def union_box(boxes) -> tuple[int, int, int, int]:
    """The smallest (x, y, w, h) holding every box (x, y, w, h); empty boxes
    (w or h 0) count for nothing, and no box at all gives (0, 0, 0, 0)."""
    boxes = [b for b in boxes if b[2] > 0 and b[3] > 0]
    if not boxes:
        return 0, 0, 0, 0
    x0 = min(b[0] for b in boxes)
    y0 = min(b[1] for b in boxes)
    x1 = max(b[0] + b[2] for b in boxes)
    y1 = max(b[1] + b[3] for b in boxes)
    return x0, y0, x1 - x0, y1 - y0


def extract_blobs(mask: np.ndarray, min_area: float,
                  box: tuple[int, int, int, int] | None = None) -> list[RawBlob]:
    """Connected components of ``mask`` (h, w) uint8 with at least
    ``min_area`` pixels, largest first.  ``box`` (x, y, w, h): a box outside
    which ``mask`` is known to be zero (only it is scanned; the result is
    the same)."""
    if box is None:
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    else:
        bx, by, bw, bh = box
        contours, _ = cv2.findContours(mask[by:by + bh, bx:bx + bw], cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE,
                                       offset=(bx, by))
    out: list[RawBlob] = []
    for c in contours:
        x, y, w, h = cv2.boundingRect(c)
        if w * h < min_area:
            continue
        patch = np.zeros((h, w), np.uint8)
        cv2.drawContours(patch, [c], 0, 255, thickness=cv2.FILLED, offset=(-x, -y))
        cv2.bitwise_and(patch, mask[y:y + h, x:x + w], patch)      # keep the holes
        m = cv2.moments(patch, binaryImage=True)
        area = int(m["m00"])
        if area < min_area or area == 0:
            continue
        out.append(RawBlob(x, y, w, h, area, patch, c, x + m["m10"] / m["m00"], y + m["m01"] / m["m00"]))
    out.sort(key=lambda b: -b.area)
    return out


def merge(a: RawBlob, b: RawBlob) -> RawBlob:
    """One blob from two (e.g. the parts of a person the arm's mask cuts apart)."""
    x, y = min(a.x, b.x), min(a.y, b.y)
    w, h = max(a.x + a.w, b.x + b.w) - x, max(a.y + a.h, b.y + b.h) - y
    mask = np.zeros((h, w), np.uint8)
    for p in (a, b):
        sub = mask[p.y - y:p.y - y + p.h, p.x - x:p.x - x + p.w]
        cv2.bitwise_or(sub, p.mask, sub)
    area = a.area + b.area
    return RawBlob(x, y, w, h, area, mask, np.concatenate([a.contour, b.contour]),
                   (a.cx * a.area + b.cx * b.area) / area, (a.cy * a.area + b.cy * b.area) / area,
                   a.motion + b.motion)


def border_contrast(crop: np.ndarray, mu_u8: np.ndarray, blob: RawBlob,
                    arm: np.ndarray | None = None, reduce=np.mean) -> tuple[float, float]:
    """Mean (or ``reduce``) Sobel gradient magnitude on the blob's outline in
    the frame and in the background model: (g_frame, g_model).  Outline
    points next to the arm's mask are left out (the arm's own edge is in the
    frame, not in the model)."""
    pad = 2
    H, W = crop.shape[:2]
    x0, y0 = max(blob.x - pad, 0), max(blob.y - pad, 0)
    x1, y1 = min(blob.x + blob.w + pad, W), min(blob.y + blob.h + pad, H)
    pts = _densify(blob.contour.reshape(-1, 2)) - np.array([x0, y0])
    pts = pts[(pts[:, 0] > 0) & (pts[:, 1] > 0) & (pts[:, 0] < x1 - x0 - 1) & (pts[:, 1] < y1 - y0 - 1)]
    if arm is not None and len(pts):
        near = cv2.dilate(np.ascontiguousarray(arm[y0:y1, x0:x1]), _NEAR_ARM)
        pts = pts[near[pts[:, 1], pts[:, 0]] == 0]
    if len(pts) < 8:
        return 0.0, 0.0
    g_frame = _gradient_on(cv2.cvtColor(np.ascontiguousarray(crop[y0:y1, x0:x1]), cv2.COLOR_BGR2GRAY), pts, reduce)
    g_model = _gradient_on(cv2.cvtColor(np.ascontiguousarray(mu_u8[y0:y1, x0:x1]), cv2.COLOR_BGR2GRAY), pts, reduce)
    return g_frame, g_model


def looks_like_object(crop: np.ndarray, mu_u8: np.ndarray, blob: RawBlob, arm: np.ndarray | None = None,
                      ratio: float = 1.25, min_gradient: float = 30.0, min_texture: float = 8.0,
                      max_correlation: float = 0.6) -> bool:
    """Evidence that a blob that never moved is an object, not a ghost.

    A ghost left by a wrong model is the same scene as the model, only
    brighter or darker: where the model has texture (grey std > min_texture)
    and the frame correlates with it (Pearson > max_correlation) inside the
    blob, it is a ghost.  Otherwise the outline decides: an object's outline
    is an edge of the frame, stronger than any edge of the model there and
    at least ``min_gradient`` (a step of k sigma has a Sobel response 4 k sigma)."""
    if relit_model(crop, mu_u8, blob, min_texture, max_correlation):
        return False
    g_frame, g_model = border_contrast(crop, mu_u8, blob, arm)
    return g_frame >= max(ratio * g_model, min_gradient)


def relit_model(crop: np.ndarray, mu_u8: np.ndarray, blob: RawBlob, min_texture: float = 8.0,
                max_correlation: float = 0.6, fine_texture: float = 4.0, fine_gain_share: float = 0.5) -> bool:
    """The frame inside the blob is the model's own texture under another
    light (grey std of the model > min_texture, Pearson correlation of frame
    and model > max_correlation): a region a rebuild relit wrongly.

    Where the model also has fine texture (std of its high-pass, grey minus
    its 7x7 mean, >= ``fine_texture`` inside the blob's 7x7-eroded mask),
    the frame must keep it, scaled like the whole: the regression slope of
    the frame's high-pass on the model's at least ``fine_gain_share`` of the
    frame/model mean ratio.  A light change scales the ceiling's grid lines
    with everything else; a person standing over them correlates with the
    model only at a coarse scale (a bright torso over the bright ceiling,
    dark legs over the darker floor: tests/data/startup-ghost.yaml's left
    camera, Pearson 0.69, a fine-texture slope of 0.01 against a gain of
    0.8)."""
    f = cv2.cvtColor(np.ascontiguousarray(crop[blob.y:blob.y + blob.h, blob.x:blob.x + blob.w]), cv2.COLOR_BGR2GRAY)
    m = cv2.cvtColor(np.ascontiguousarray(mu_u8[blob.y:blob.y + blob.h, blob.x:blob.x + blob.w]), cv2.COLOR_BGR2GRAY)
    sel = blob.mask > 0
    fv, mv = f[sel].astype(np.float32), m[sel].astype(np.float32)
    if not (mv.std() > min_texture and fv.std() > 1e-3 and float(np.corrcoef(fv, mv)[0, 1]) > max_correlation):
        return False
    inner = cv2.erode(blob.mask, _FINE) > 0
    if np.count_nonzero(inner) < 64:
        return True
    ff, mf = f.astype(np.float32), m.astype(np.float32)
    fh = (ff - cv2.blur(ff, (7, 7)))[inner]
    mh = (mf - cv2.blur(mf, (7, 7)))[inner]
    if mh.std() < fine_texture:
        return True
    slope = float(np.mean((fh - fh.mean()) * (mh - mh.mean())) / mh.var())
    gain = float(fv.mean()) / max(float(mv.mean()), 1.0)
    return slope >= fine_gain_share * gain


def revealed_background(crop: np.ndarray, mu_u8: np.ndarray, blob: RawBlob, arm: np.ndarray | None = None,
                        edge_ratio: float = 0.5, min_explained: float = 0.9, gap_px: int = 2,
                        ring_px: int = 6) -> bool:
    """Evidence, from the current frame, that a still blob is background the
    model got wrong (a ghost: an absorbed or initial-model object that left),
    not an object.  Both must hold:

    1. its outline is an edge of the model, not of the frame: the median
       Sobel magnitude on the outline, m_frame < edge_ratio * m_model (the
       median, because a textured background such as ceiling tiles crosses
       any outline with a few strong lines; a real object's outline is an
       edge of the frame along most of its length);
    2. what the frame shows inside it is what the model shows around it: at
       least ``min_explained`` of its pixels have a colour (16 levels a
       channel, +-1 level of tolerance) that the model has in the ring
       ``gap_px`` to ``gap_px + ring_px`` outside it.  A person's clothes
       and skin are not colours of the ceiling and walls around them.

    Pixels next to the arm's mask are left out of both."""
    if not explained_by_ring(crop, mu_u8, blob, arm, min_explained, gap_px, ring_px):
        return False
    # 1. the outline: an edge of the model, not of the frame
    g_frame, g_model = border_contrast(crop, mu_u8, blob, arm, reduce=np.median)
    return g_frame < edge_ratio * g_model


def explained_by_ring(crop: np.ndarray, mu_u8: np.ndarray, blob: RawBlob, arm: np.ndarray | None = None,
                      min_explained: float = 0.9, gap_px: int = 2, ring_px: int = 6) -> bool:
    """Does what ``crop`` shows inside the blob have the model's colours
    around it: at least ``min_explained`` of its pixels a colour (16 levels a
    channel, +-1 level of tolerance) that ``mu_u8`` has in the ring
    ``gap_px`` to ``gap_px + ring_px`` outside it?  (``revealed_background``'s
    second test.)  Pixels next to the arm's mask are left out."""
    pad = gap_px + ring_px + 1
    H, W = crop.shape[:2]
    x0, y0 = max(blob.x - pad, 0), max(blob.y - pad, 0)
    x1, y1 = min(blob.x + blob.w + pad, W), min(blob.y + blob.h + pad, H)
    inside = np.zeros((y1 - y0, x1 - x0), np.uint8)
    inside[blob.y - y0:blob.y - y0 + blob.h, blob.x - x0:blob.x - x0 + blob.w] = blob.mask
    near = cv2.dilate(inside, cv2.getStructuringElement(cv2.MORPH_RECT, (2 * gap_px + 1,) * 2))
    ring = cv2.subtract(cv2.dilate(inside, cv2.getStructuringElement(cv2.MORPH_RECT, (2 * pad - 1,) * 2)), near)
    if arm is not None:
        arm_near = cv2.dilate(np.ascontiguousarray(arm[y0:y1, x0:x1]), _NEAR_ARM)
        cv2.subtract(ring, arm_near, ring)
        cv2.subtract(inside, arm_near, inside)
    n_in = cv2.countNonZero(inside)
    if n_in < 8 or cv2.countNonZero(ring) < 8:
        return False
    # 2. colours of the model in the ring, 16 levels a channel, dilated by one level: a colour is the
    #    code (c0 >> 4) << 8 | (c1 >> 4) << 4 | (c2 >> 4); ``occ`` holds the ring's codes grown by +-1 level
    #    in every channel (a 3x3x3 dilation of the 16^3 occupancy, clipped at the ends)
    occ = np.zeros((16, 16, 16), bool)
    occ.reshape(-1)[_colour_codes(mu_u8[y0:y1, x0:x1])[ring > 0]] = True
    occ[1:] |= occ[:-1]
    occ[:-1] |= occ[1:].copy()
    occ[:, 1:] |= occ[:, :-1]
    occ[:, :-1] |= occ[:, 1:].copy()
    occ[:, :, 1:] |= occ[:, :, :-1]
    occ[:, :, :-1] |= occ[:, :, 1:].copy()
    explained = np.count_nonzero(occ.reshape(-1)[_colour_codes(crop[y0:y1, x0:x1])[inside > 0]]) / n_in
    return explained >= min_explained


def _colour_codes(bgr: np.ndarray) -> np.ndarray:
    """(h, w) colour code of a (h, w, 3) uint8 patch at 16 levels a channel:
    (c0 >> 4) << 8 | (c1 >> 4) << 4 | (c2 >> 4), as uint16 (an index; intp
    arithmetic on the patch cost ~5x more)."""
    q = np.right_shift(bgr, 4).astype(np.uint16)
    return (q[..., 0] << 8) | (q[..., 1] << 4) | q[..., 2]


def _gradient_on(grey: np.ndarray, pts: np.ndarray, reduce=np.mean) -> float:
    """``reduce`` of the 3x3 Sobel magnitude of ``grey`` (h, w) uint8 at the
    points (N, 2) (x, y), all at least 1 px inside: cv2.Sobel's CV_32F
    response there, from the 8 neighbours of the points only (integer sums
    under 2^11, exact in any order: the same float32 values)."""
    w = grey.shape[1]
    g = grey.ravel() if grey.flags.c_contiguous else np.ascontiguousarray(grey).ravel()
    nb = g[(pts[:, 1] * w + pts[:, 0])[:, None] + (_NB_DY * w + _NB_DX)]      # (N, 8) uint8
    gxy = (nb.astype(np.int32) @ _SOBEL).astype(np.float32)      # (N, 2): d/dx, d/dy
    return float(reduce(np.hypot(gxy[:, 0], gxy[:, 1])))


# the 8 neighbours (dy, dx) of a point, and the 3x3 Sobel kernels (x, y) on them
_NB_DY = np.array([-1, -1, -1, 0, 0, 1, 1, 1], np.intp)
_NB_DX = np.array([-1, 0, 1, -1, 1, -1, 0, 1], np.intp)
_SOBEL = np.array([[-1, -1], [0, -2], [1, -1], [-2, 0], [2, 0], [-1, 1], [0, 2], [1, 1]], np.int32)


_NEAR_ARM = cv2.getStructuringElement(cv2.MORPH_RECT, (5, 5))
_FINE = np.ones((7, 7), np.uint8)


def _densify(poly: np.ndarray) -> np.ndarray:
    """Every integer point along a closed polygon (N, 2)."""
    if len(poly) < 2:
        return poly.astype(int)
    a = poly
    b = np.roll(poly, -1, axis=0)
    n = np.maximum(np.abs(b - a).max(axis=1), 1)
    # edge i contributes a_i + (k / n_i)(b_i - a_i), k = 0 .. n_i - 1: all edges at once
    edge = np.repeat(np.arange(len(a)), n)
    k = np.arange(len(edge)) - np.repeat(np.cumsum(n) - n, n)
    pts = a[edge] + (k / n[edge])[:, None] * (b - a)[edge]
    return np.rint(pts).astype(int)
