"""One camera's perception (the paper's section IV), frame by frame.

    frame ─▶ ROI crop ─▶ arm mask (egomotion) ─▶ frame differencing
          ─▶ [initialising: temporal-median samples]
          ─▶ pixel level: |n - mu| > k sigma ─▶ illumination change? ─▶ rebuild
          ─▶ frame level: opening, closing ─▶ selective model update
          ─▶ components ─▶ ghost test ─▶ panorama patterns, matching ─▶ blobs

``CameraPerception.process`` is the only entry point; everything it keeps
between frames (model, patterns, the previous frame) lives in the object, and
nothing reads a clock: a frame's stamp and seq are carried through.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from safetyd.camera.fisheye import FisheyeCamera
from safetyd.camera.panorama import PanoramaMaps
from safetyd.config import PerceptionConfig
from safetyd.perception.background import GaussianBackground
from safetyd.perception.egomotion import ArmMask
from safetyd.perception.foreground import (FrameLevel, RawBlob, changed_share, extract_blobs, identical, looks_like_object,
                                          merge, relit_model, revealed_background, union_box)
from safetyd.perception.health import Phase, SignalCheck
from safetyd.perception.illumination import IlluminationMonitor, Relighter
from safetyd.perception.initial import MedianInitialiser
from safetyd.perception.patterns import PatternTracker, wrap
from safetyd.perception.roi import Roi
from safetyd.types import Blob, CameraHealth, Frame, LinkState, PerceptionOutput

INIT_SAMPLES = 16          # temporal-median samples of the initial model (a power of two)
INIT_EVERY = 3             # frames between samples: ready after (16 - 1) * 3 + 1 = 46 frames
GAIN_TOL = 0.10            # a light change: most sectors' median luminance this far (relative) from the model
SETTLE_FRAMES = 6          # frames the camera reports "rebuilding" after a light change
SETTLE_RATE = 0.25         # learning rate while settling
TOP_OCCLUSION_PAD_PX = 4   # a blob's top this near the arm's mask may be a head cut by the arm
TOP_EDGE_RAD = 0.01         # ... or this near the region of interest's inner edge
CROWD_QUIET_FRAMES = 30    # is_crowd is trusted after this many processed frames without a light change (2 s at 15 fps)
KNOWN_DILATE_PX = 11       # the previous foreground and the arm, dilated, are not trusted when rebuilding
CROWD_DILATE_PX = 41       # is_crowd: how far a person's image can move in a frame (close to the lens, fast)
UPDATE_MARGIN_PX = 3       # the model learns only from pixels at least this far from foreground
GHOST_STILL_FRAMES = 2     # frames without motion before a blob can be absorbed as a ghost
MOTION_SUPPORT = 0.01      # share of a blob's pixels that must move for it to be moving
JOIN_GAP = math.radians(3.0)   # azimuth gap across which the arm's cut parts of a blob are joined
GHOST_RATIO_NEW = 1.25     # never moved: ghost unless g_frame >= 1.25 g_model
GHOST_EVIDENCE_FRAMES = 2  # an object is absorbed as a ghost after this many frames showing background
MAX_SPAN_RAD = math.radians(120.0)   # a blob wider than this in azimuth gives no half width (Blob.half_width)


class CameraPerception:
    """The full perception pipeline of one fisheye camera.

    Read-only attributes for the demo and tests: ``last_foreground`` (H, W)
    bool, ``phase`` (initialising / ready / rebuilding), ``light_changes``
    (count), ``last_raw_fraction``, ``patterns`` (the PatternTracker),
    ``last_arm_mask`` (H, W) bool.
    """

    def __init__(self, camera: FisheyeCamera, cfg: PerceptionConfig):
        self.camera = camera
        self.cfg = cfg
        self.roi = Roi.from_camera(camera, cfg.roi_min_incidence_deg, cfg.roi_max_incidence_deg)
        self._roi_min_incidence = math.radians(cfg.roi_min_incidence_deg)
        shape = self.roi.shape
        self.model = GaussianBackground(shape, cfg.k_sigma, cfg.learning_rate, cfg.sigma_floor)
        self.initialiser = MedianInitialiser(shape, INIT_SAMPLES, INIT_EVERY)
        c = np.arange(self.roi.x0, self.roi.x1, dtype=np.float32) - camera.cx
        r = np.arange(self.roi.y0, self.roi.y1, dtype=np.float32) - camera.cy
        azimuth = np.arctan2(r[:, None], c[None, :]).astype(np.float32)
        self.illumination = IlluminationMonitor(self.roi.mask, azimuth, cfg.illumination_change_fraction,
                                                 origin=(self.roi.x0, self.roi.y0))
        self._relight = Relighter()
        self.frame_level = FrameLevel(shape, motion_threshold=math.ceil(cfg.k_sigma * cfg.sigma_floor))
        self.arm = ArmMask(camera, self.roi)
        self.signal = SignalCheck(self.roi.mask, origin=(self.roi.x0, self.roi.y0))
        self.pano = PanoramaMaps.build(camera, width=720, height=120,
                                       alpha_top=max(self.roi.alpha_min, math.radians(5.0)),
                                       alpha_bottom=self.roi.alpha_max)
        self.patterns = PatternTracker(self.pano, cfg.occlusion_memory_frames)
        self.phase = Phase.INITIALISING
        self.light_changes = 0
        self.last_raw_fraction = 0.0
        self._valid = self.roi.mask.copy()           # the ROI less the arm and the unknown pixels (_valid_pixels)
        self._valid_box = (0, 0, 0, 0)                # (x, y, w, h) outside which _valid equals the ROI
        self._raw = np.zeros(shape, np.uint8)
        self._fg = np.zeros(shape, np.uint8)
        self._fg_box = (0, 0, 0, 0)                   # (x, y, w, h) outside which _fg is zero
        # what _fg says of the last frame, for the light-change test: "ok" (the last frame's foreground),
        # "none" (the model was just built: no last frame), "blank" (the last frame was dark or frozen)
        self._fg_state = "none"
        self._quiet = CROWD_QUIET_FRAMES              # frames since the last light change (a new model: quiet)
        self._bg = np.zeros(shape, np.uint8)
        self._prev: np.ndarray | None = None
        self._settle = 0
        self._provisional = np.zeros(shape, np.uint8)
        self._open = np.zeros(shape, np.uint8)          # scratch: provisional pixels off the arm
        self._provisional_count = 0
        self._provisional_box = (0, 0, 0, 0)          # (x, y, w, h) holding every provisional pixel
        self._objects = np.zeros(shape, np.uint8)     # the last frame's reported objects, while pixels are provisional
        self._objects_box = (0, 0, 0, 0)              # (x, y, w, h) outside which it is zero
        gy, gx = np.nonzero(self.roi.mask[::12, ::12])
        self._grid = (gy * 12, gx * 12)
        self._dilate = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (KNOWN_DILATE_PX, KNOWN_DILATE_PX))
        self._crowd_kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (CROWD_DILATE_PX, CROWD_DILATE_PX))
        self._margin = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * UPDATE_MARGIN_PX + 1, 2 * UPDATE_MARGIN_PX + 1))
        self._full_shape = (camera.height, camera.width)

    # ------------------------------------------------------------------
    @property
    def last_foreground(self) -> np.ndarray:
        """(H, W) bool foreground of the last processed frame (refined, arm removed)."""
        return self.roi.to_full(self._fg, self._full_shape)

    @property
    def last_arm_mask(self) -> np.ndarray:
        return self.roi.to_full(self.arm.mask, self._full_shape)

    @property
    def ready(self) -> bool:
        return self.phase == Phase.READY

    @property
    def state(self) -> dict:
        return {"phase": self.phase.value, "light_changes": self.light_changes,
                "raw_fraction": self.last_raw_fraction, "objects": len(self.patterns.objects),
                "init_progress": self.initialiser.progress}

    # ------------------------------------------------------------------
    def process(self, frame: Frame, links: Sequence[LinkState]) -> PerceptionOutput:
        img = frame.image
        if img.shape != (self.camera.height, self.camera.width, 3) or img.dtype != np.uint8:
            raise ValueError(f"camera {self.camera.name}: expected a {self.camera.width}x{self.camera.height} "
                             f"BGR uint8 image, got shape {img.shape} dtype {img.dtype}")
        crop = self.roi.crop(img)
        self.arm.draw(links)                           # the previous frame's silhouette is kept in arm.previous
        valid = self._valid_pixels()

        prev = self._prev
        self._prev = crop
        frozen = prev is not None and identical(crop, prev)
        dark = self.signal.is_dark(crop, img)
        if dark or frozen:
            self._fg.fill(0)
            self._fg_box = (0, 0, 0, 0)
            self._fg_state = "blank"
            return self._output(frame, (), frozen=frozen, dark=dark)

        if self.phase == Phase.INITIALISING:
            if prev is not None and changed_share(crop, prev, self._grid, self.frame_level.tau) > \
                    self.cfg.illumination_change_fraction:
                self.initialiser.reset()                      # the light changed mid-window: start again
            if self.initialiser.add(crop, self.arm.not_arm, self.roi.mask):
                mu, sigma_n = self.initialiser.result()
                sigma = max(sigma_n, self.cfg.sigma_floor)
                self.initialiser.heal_trails(mu, self.cfg.k_sigma * sigma, self.arm.mask)
                self.initialiser.heal_arrivals(mu, self.cfg.k_sigma * sigma, self.arm.mask)
                self.model.reset(mu, sigma)
                self._set_provisional(self.initialiser.never_seen)
                self.phase = Phase.READY
            self._fg.fill(0)
            self._fg_box = (0, 0, 0, 0)
            self._fg_state = "none"
            return self._output(frame, ())

        # pixel level
        if self._provisional_count:
            self._reveal(crop, valid)
        valid_count = cv2.countNonZero(valid)
        raw = self.model.classify(crop, valid, self._raw)
        raw_count = cv2.countNonZero(raw)
        self.last_raw_fraction = raw_count / max(valid_count, 1)
        # A crowd is not a light switch: judged on the last frame's background (is_crowd), once the
        # model has been ready CROWD_QUIET_FRAMES processed frames since the last light change (right
        # after one, and while settling, the model's own errors are large steady regions of foreground
        # too: c4-0025's deep ramp). On the first frame of a new model there is no last frame: what this
        # frame does not have as foreground stands in for it, which only the gain part of the test can
        # judge (a light change that began during the initial window has moved those pixels' light; a
        # crowd there since the start has not; noise is caught on the next frame); after a dark or
        # frozen frame, the image alone decides.
        last = self._fg if self._fg_state == "ok" else raw if self._fg_state == "none" else None
        sudden = self.illumination.is_sudden_change(raw, raw_count, valid, valid_count) and \
            not (last is not None and self.phase == Phase.READY and self._quiet >= CROWD_QUIET_FRAMES and
                 self.illumination.is_crowd(raw, valid, last, self._crowd_kernel, crop, self.model.mu, img))
        self._quiet += 1
        light_changed = sudden or \
            self.illumination.is_gain_change(self.illumination.sector_gains(crop, self.model.mu, valid, img), GAIN_TOL)
        if light_changed:
            self._rebuild(crop, valid, copy_frame=sudden)
            if self._provisional_count:
                self._reveal(crop, valid)
            raw = self.model.classify(crop, valid, self._raw)
            raw_count = cv2.countNonZero(raw)
        settling = self.phase == Phase.REBUILDING
        # frame level
        fg = self._fg
        boxes = self.frame_level.refine(raw, fg, self._fg_box)
        self._fg_box = union_box(boxes)                                # fg is zero outside it
        self._fg_state = "ok"
        for x, y, w, h in boxes:
            # a box the opening emptied (and no other box reaches into) has nothing to trim
            if cv2.countNonZero(fg[max(y - 1, 0):y + h + 1, max(x - 1, 0):x + w + 1]):
                self.model.trim_edges(crop, fg, x, y, w, h)
        self.model.update(crop, self._background(valid, fg), rate=SETTLE_RATE if settling else None)
        blobs = extract_blobs(fg, self.cfg.min_blob_area_px, self._fg_box) if boxes else []
        if not light_changed:                                 # across a light switch nothing is "motion"
            for b in blobs:
                b.motion = self.frame_level.motion_in(crop, prev, self.arm.mask, self.arm.previous, b)
        out = self._blobs(frame, crop, blobs)
        if settling:
            self._settle -= 1
            # settled: the raw foreground under half the change fraction of the whole image (a crowd in
            # view keeps the camera rebuilding: is_crowd is not trusted so soon after a light change)
            if self._settle <= 0 and raw_count < 0.5 * self.cfg.illumination_change_fraction * valid_count:
                self.phase = Phase.READY
        return self._output(frame, out)

    # ------------------------------------------------------------------
    def _valid_pixels(self) -> np.ndarray:
        """(h, w) uint8 the ROI less the arm's mask, in ``_valid``: only the
        boxes where it can differ from the ROI are written (the last frame's
        arm and unknown pixels are restored, this frame's arm is taken out)."""
        v, roi = self._valid, self.roi.mask
        x, y, w, h = self._valid_box
        v[y:y + h, x:x + w] = roi[y:y + h, x:x + w]
        self._valid_box = x, y, w, h = self.arm.box
        cv2.subtract(roi[y:y + h, x:x + w], self.arm.mask[y:y + h, x:x + w], v[y:y + h, x:x + w])
        return v

    def _background(self, valid: np.ndarray, fg: np.ndarray) -> np.ndarray:
        """The pixels the model learns from, in the band the next update
        reads: valid and at least UPDATE_MARGIN_PX from any foreground.  An
        object's blended outline and the pixels next to it are not
        background; learning them would grow the object into the model a
        ring per band pass (a person standing still for long would be
        absorbed from the outside in, and leave a ghost when they go)."""
        rows = self.model.next_rows
        m = UPDATE_MARGIN_PX
        r0, r1 = max(rows.start - m, 0), min(rows.stop + m, fg.shape[0])
        near = cv2.dilate(fg[r0:r1], self._margin)
        cv2.subtract(valid[rows], near[rows.start - r0:rows.stop - r0], self._bg[rows])
        return self._bg

    def _set_provisional(self, mask: np.ndarray) -> None:
        cv2.bitwise_and(mask, self.roi.mask, self._provisional)
        self._provisional_count = cv2.countNonZero(self._provisional)
        # the set only shrinks until it is set again, so this box bounds it until then; ``_open`` is
        # written only inside it, so it is zero outside
        self._provisional_box = cv2.boundingRect(self._provisional)
        self._open.fill(0)

    def _reveal(self, crop: np.ndarray, valid: np.ndarray) -> None:
        """Pixels whose model is only a guess (under the arm through the
        whole initial window, or relit under the arm at a rebuild; the guess
        is mostly the arm itself) take the value they show the first time
        neither the arm nor an object seen in the previous frame is within
        KNOWN_DILATE_PX // 2 of them (a person standing next to the arm would
        be taken into the model, and the arm's blended outline would be).
        Until then, where only the arm is near, they are unknown: left out of
        ``valid`` (h, w) uint8, in place, so neither classified nor learned.
        Classified against the guess, the strip the arm has just uncovered
        is a blob at the arm's side in every frame it moves (campaign F3:
        false stops at the arm's base after STARTUP).  Near an object they
        stay classified, so a person reaching into the strip keeps their
        whole silhouette."""
        # provisional pixels under the arm's own mask are already out of ``valid`` and never revealed
        # (the arm is within reach of them): only the others need the dilations, in their box
        bx, by, bw, bh = self._provisional_box
        box = (slice(by, by + bh), slice(bx, bx + bw))
        cv2.subtract(self._provisional[box], self.arm.mask[box], self._open[box])
        x, y, w, h = cv2.boundingRect(self._open[box])
        if w == 0:
            return
        x, y = x + bx, y + by
        open_ = self._open
        r = KNOWN_DILATE_PX // 2                  # the box grown by the dilation's reach: the arm just outside counts
        H, W = open_.shape
        x, y, w, h = max(x - r, 0), max(y - r, 0), min(x + w + r, W) - max(x - r, 0), min(y + h + r, H) - max(y - r, 0)
        rows, cols = slice(y, y + h), slice(x, x + w)
        sub = open_[rows, cols]
        near_arm = cv2.dilate(self.arm.mask[rows, cols], self._dilate)
        objects = self._objects[rows, cols]
        if cv2.countNonZero(objects):
            near_obj = cv2.dilate(objects, self._dilate)
            unknown = cv2.subtract(cv2.bitwise_and(sub, near_arm), near_obj)
            reveal = cv2.subtract(cv2.subtract(sub, near_arm), near_obj)
        else:
            unknown = cv2.bitwise_and(sub, near_arm)
            reveal = cv2.subtract(sub, near_arm)
        v = valid[rows, cols]
        cv2.subtract(v, unknown, v)
        self._valid_box = union_box((self._valid_box, (x, y, w, h)))
        if cv2.countNonZero(reveal):
            rx, ry, rw, rh = cv2.boundingRect(reveal)
            reveal = reveal[ry:ry + rh, rx:rx + rw]
            self.model.absorb(crop, reveal, x + rx, y + ry)
            prov = self._provisional[y + ry:y + ry + rh, x + rx:x + rx + rw]
            cv2.subtract(prov, reveal, prov)
            self._provisional_count = cv2.countNonZero(self._provisional[box])

    def _rebuild(self, crop: np.ndarray, valid: np.ndarray, copy_frame: bool = True) -> None:
        """Rebuild the model after an illumination change (see
        safetyd.perception.illumination).  copy_frame: take the new frame
        itself where the previous frame was background (a sudden change);
        for a gradual one (the gain test) only relight the old model, so that
        a person who walked in since the last frame is not copied into it."""
        # not trusted: the previous frame's foreground and the arm, dilated (people and the arm move)
        unsure = cv2.dilate(cv2.bitwise_or(self._fg, self.arm.mask), self._dilate)
        known = cv2.subtract(valid, unsure)
        mu = self._relight(self.model.mu, crop, known)           # (a buffer of the relighter's)
        if copy_frame:
            cv2.copyTo(self._relight.frame, known, mu)           # (the crop as float32)
        self.model.replace(mu)
        arm_unsure = cv2.dilate(self.arm.mask, self._dilate)
        self._set_provisional(cv2.bitwise_or(self._provisional, arm_unsure))
        self.phase = Phase.REBUILDING
        self._settle = SETTLE_FRAMES
        self._quiet = 0
        self.light_changes += 1

    def _azimuth(self, b: RawBlob) -> float:
        return math.atan2(self.roi.y0 + b.cy - self.camera.cy, self.roi.x0 + b.cx - self.camera.cx)

    def _top_hidden(self, b: RawBlob, top_loc: tuple[int, int], a_top: float) -> bool:
        """Does the blob's highest point (its pixel nearest the principal
        point, ``top_loc`` in the blob's box) border the arm's mask, or the
        region of interest's inner edge?  Then the head may be hidden and the
        top is only a bound (campaign: a person facing the tool, the head
        behind it, seen 0.4-0.8 m too far away by one camera)."""
        if self._roi_min_incidence > 0.0 and a_top <= self._roi_min_incidence + TOP_EDGE_RAD:
            return True
        pad = TOP_OCCLUSION_PAD_PX
        x, y = b.x + top_loc[0], b.y + top_loc[1]
        return cv2.countNonZero(self.arm.mask[max(y - pad, 0):y + pad + 1, max(x - pad, 0):x + pad + 1]) > 0

    def _touches_arm(self, b: RawBlob, pad: int = 3) -> bool:
        x0, y0 = max(b.x - pad, 0), max(b.y - pad, 0)
        return cv2.countNonZero(self.arm.mask[y0:b.y + b.h + pad, x0:b.x + b.w + pad]) > 0

    def _join_arm_cuts(self, raws: list[RawBlob]) -> list[RawBlob]:
        """Blobs that both touch the arm's mask and overlap in azimuth are
        the parts of one object the arm hides the middle of: join them."""
        cut = [b for b in raws if self._touches_arm(b)]
        if len(cut) < 2:
            return raws
        rest = [b for b in raws if not any(b is c for c in cut)]
        joined: list[RawBlob] = []
        for b in sorted(cut, key=lambda b: -b.area):
            az, hw = self._azimuth(b), self._half_width(b, self._azimuth(b))
            for i, j in enumerate(joined):
                azj = self._azimuth(j)
                if abs(wrap(az - azj)) <= hw + self._half_width(j, azj) + JOIN_GAP:
                    joined[i] = merge(j, b)
                    break
            else:
                joined.append(b)
        return sorted(rest + joined, key=lambda b: -b.area)

    def _blobs(self, frame: Frame, crop: np.ndarray, raws: list[RawBlob]) -> tuple[Blob, ...]:
        cam, roi = self.camera, self.roi
        raws = self._join_arm_cuts(raws)
        geo, top_hidden = [], []
        for b in raws:
            azimuth = self._azimuth(b)
            a_top, a_bot, top_loc, _ = cv2.minMaxLoc(roi.incidence[b.y:b.y + b.h, b.x:b.x + b.w], b.mask)
            geo.append((b, azimuth, a_top, a_bot, self._half_width(b, azimuth)))
            top_hidden.append(self._top_hidden(b, top_loc, a_top))
        def observe(j: int):
            b, az, at, ab, hw = geo[j]
            return self.patterns.observe(frame.image, (self._fg, roi.x0, roi.y0), az, hw, at, ab)

        ids = self.patterns.match([g[1] for g in geo], [g[2] for g in geo], observe,
                                  relaxed=self.phase == Phase.REBUILDING)
        out = []
        if self._provisional_count:
            x, y, w, h = self._objects_box
            self._objects[y:y + h, x:x + w] = 0
            self._objects_box = (0, 0, 0, 0)
        for (b, az, a_top, a_bot, _), pid, top_occ in zip(geo, ids, top_hidden):
            o = self.patterns.get(pid)
            if b.motion >= max(3, MOTION_SUPPORT * b.area):
                o.moved, o.still, o.ghost = True, 0, 0
            else:
                o.still += 1
                if not (o.moved or o.is_object):
                    # never moved: an object once its outline is an edge of the frame; a ghost (not shown,
                    # then absorbed) on evidence of background or next to the arm (pixels it uncovered);
                    # elsewhere shown while undecided (a person may have stood still since the model was ready)
                    mu = self.model.mu_u8
                    o.is_object = looks_like_object(crop, mu, b, self.arm.mask, ratio=GHOST_RATIO_NEW)
                    if not o.is_object and (self._touches_arm(b) or relit_model(crop, mu, b)
                                            or revealed_background(crop, mu, b, self.arm.mask)):
                        if o.still >= GHOST_STILL_FRAMES:
                            self._absorb(crop, b, pid)
                        continue
                elif o.still >= GHOST_STILL_FRAMES:
                    # an object standing still stays; only the frame's own evidence of background heals it
                    o.ghost = o.ghost + 1 if revealed_background(crop, self.model.mu_u8, b, self.arm.mask) else 0
                    if o.ghost >= GHOST_EVIDENCE_FRAMES:
                        self._absorb(crop, b, pid)
                        continue
            if self._provisional_count:
                # only the object's pixels outside the provisional strip: a strip classified against a bad
                # guess next to an object would otherwise count as the object and keep itself classified
                sub = self._objects[b.y:b.y + b.h, b.x:b.x + b.w]
                prov = self._provisional[b.y:b.y + b.h, b.x:b.x + b.w]
                cv2.bitwise_or(sub, cv2.subtract(b.mask, prov), sub)
                self._objects_box = union_box((self._objects_box, (b.x, b.y, b.w, b.h)))
            out.append(Blob(
                camera=cam.name, stamp=frame.stamp, azimuth=az,
                incidence_top=float(a_top), incidence_bottom=float(a_bot), area_px=int(b.area),
                bbox_px=(roi.x0 + b.x, roi.y0 + b.y, b.w, b.h),
                centroid_px=(roi.x0 + b.cx, roi.y0 + b.cy), pattern_id=pid,
                confidence=self._confidence(b), top_occluded=top_occ,
                half_width=self._span_half_width(b, az)))
        return tuple(out)

    def _absorb(self, crop: np.ndarray, b: RawBlob, pid: int) -> None:
        """A ghost: its pixels become background, its pattern is forgotten."""
        self.model.absorb(crop, b.mask, b.x, b.y)
        self.patterns.forget(pid)

    def _half_width(self, b: RawBlob, azimuth: float) -> float:
        """Half the azimuth span of a blob, from its bounding box corners."""
        cam, roi = self.camera, self.roi
        x0, x1 = b.x + roi.x0 - cam.cx, b.x + b.w + roi.x0 - cam.cx
        y0, y1 = b.y + roi.y0 - cam.cy, b.y + b.h + roi.y0 - cam.cy
        if x0 <= 0 <= x1 and y0 <= 0 <= y1:
            return math.pi                                      # the box holds the principal point
        return max(abs(wrap(math.atan2(y, x) - azimuth)) for x in (x0, x1) for y in (y0, y1))

    def _span_half_width(self, b: RawBlob, azimuth: float) -> float:
        """Half the blob's azimuth span (rad) from its outline: the contour
        points' azimuths about the principal point, widened by half a pixel
        at each extreme (the contour runs through the outline pixels'
        centres, the silhouette's edge is half a pixel beyond).  NaN when the
        blob holds the principal point or spans more than MAX_SPAN_RAD (no
        azimuth span to speak of).  A blob the arm cuts is narrower than the
        body (a weaker bound); two bodies in one blob are wider (nearer: the
        safe side)."""
        cam, roi = self.camera, self.roi
        pts = b.contour.reshape(-1, 2)
        u = pts[:, 0] + (roi.x0 - cam.cx)
        v = pts[:, 1] + (roi.y0 - cam.cy)
        rel = (np.arctan2(v, u) - azimuth + math.pi) % (2.0 * math.pi) - math.pi
        i_lo, i_hi = int(np.argmin(rel)), int(np.argmax(rel))
        r_lo, r_hi = math.hypot(u[i_lo], v[i_lo]), math.hypot(u[i_hi], v[i_hi])
        if min(r_lo, r_hi) < 1.0:
            return math.nan
        span = float(rel[i_hi] - rel[i_lo]) + 0.5 / r_lo + 0.5 / r_hi
        if span > MAX_SPAN_RAD:
            return math.nan
        px, py = cam.cx - roi.x0, cam.cy - roi.y0          # the principal point inside the blob: no span
        if b.x <= px < b.x + b.w and b.y <= py < b.y + b.h and \
                cv2.pointPolygonTest(b.contour, (float(px), float(py)), False) >= 0:
            return math.nan
        return 0.5 * span

    def _confidence(self, b: RawBlob) -> float:
        """Grows with the blob's size (saturating at 4 x min area); halved
        while the model settles after a light change and reduced when the
        arm's mask cuts the blob (its extent may be truncated)."""
        c = min(1.0, b.area / max(4.0 * self.cfg.min_blob_area_px, 1.0))
        if self._touches_arm(b):
            c *= 0.7
        if self.phase == Phase.REBUILDING:
            c *= 0.5
        return float(c)

    def _output(self, frame: Frame, blobs: tuple[Blob, ...], frozen: bool = False, dark: bool = False) -> PerceptionOutput:
        h = CameraHealth(camera=self.camera.name, stamp=frame.stamp, seq=frame.seq,
                         ready=self.phase == Phase.READY, rebuilding=self.phase == Phase.REBUILDING,
                         frozen=frozen, dark=dark)
        return PerceptionOutput(health=h, blobs=blobs)
