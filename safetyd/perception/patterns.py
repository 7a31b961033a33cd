"""Panorama patterns: one appearance pattern per object, matched frame to frame.

In the circular image a person's orientation depends on where they stand
(a radial stroke pointing at the principal point), so patterns of the same
person in two frames would need rotating before they can be compared.  Each
blob is instead unwarped to the cylindrical panorama (safetyd.camera.
PanoramaMaps: columns are azimuth, rows incidence), where every person is
upright; only the blob's own panorama window is remapped, never the whole
panorama.

Pattern: the hue-saturation histogram h (``H_BINS`` x ``S_BINS``, softly
binned, L1 normalised) of the blob's panorama pixels.  Hue and saturation
change little when the light is switched (a gain on all channels, about a
black level), so an object keeps its pattern through an illumination change;
on the frames right after one, the appearance gate is relaxed and position
carries more of the match.

Matching (scipy ``linear_sum_assignment``) between the blobs of this frame
and the objects known (seen, or lost for at most ``memory`` frames); a blob
alone in the gate of one object seen in the last frame is matched by
position alone, without unwarping it (see ``match``):

    cost = d_B(h_obj, h_blob) + w_pos |wrap(theta_blob - theta_hat)| / gate

with d_B the Bhattacharyya distance, theta_hat = theta + omega * k the
azimuth predicted k frames after the object was last seen (omega its
azimuth rate), and a gate that widens while an object is lost:

    gate = gate0 + gate_rate * k + |omega| * k / 2

A pair is allowed only when d_B < ``max_appearance`` and the azimuth is
inside the gate.  An unmatched blob is a new object with a new id; an object
unmatched for more than ``memory`` frames is forgotten.  A person hidden by
the arm or another person for fewer frames than that is recognised, with
its id, when they reappear.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from safetyd.camera.panorama import PanoramaMaps

H_BINS = 18
S_BINS = 4
REFRESH_EVERY = 10         # frames between pattern refreshes of an object matched by position
V_MIN = 24                 # darker pixels have no reliable hue
_INF = 1e6


def wrap(a: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    w = math.fmod(a + math.pi, 2.0 * math.pi)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi


def soft_histogram(hsv: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H_BINS, S_BINS) float32 hue-saturation histogram of the masked
    pixels (value >= V_MIN), smoothed by [1/4, 1/2, 1/4] across neighbouring
    bins (hue circularly), L1 normalised; uniform when no pixel counts."""
    # the mask without the dark pixels (value < V_MIN); the smoothing by slices (np.roll and np.pad
    # cost more than the histogram on these 18 x 4 arrays), the same arithmetic
    m = cv2.bitwise_and(mask, cv2.threshold(cv2.extractChannel(hsv, 2), V_MIN - 1, 255, cv2.THRESH_BINARY)[1])
    h = cv2.calcHist([hsv], [0, 1], m, [H_BINS, S_BINS], [0, 180, 0, 256])
    h = 0.25 * np.concatenate((h[-1:], h[:-1])) + 0.5 * h + 0.25 * np.concatenate((h[1:], h[:1]))
    hp = np.concatenate((h[:, :1], h, h[:, -1:]), axis=1)
    h = 0.25 * hp[:, :-2] + 0.5 * hp[:, 1:-1] + 0.25 * hp[:, 2:]
    s = float(h.sum())
    return (h / s if s > 0 else np.full_like(h, 1.0 / h.size)).astype(np.float32)


@dataclass
class TrackedPattern:
    """An object known to one camera."""

    id: int
    azimuth: float
    omega: float = 0.0                 # rad per frame
    incidence_top: float = 0.0
    hist: np.ndarray | None = None     # (H_BINS, S_BINS) float32, L1 normalised
    lost: int = 0                      # frames since last seen
    age: int = 0                       # frames seen
    patch: np.ndarray | None = None    # last panorama patch (BGR)
    patch_col: int = 0                 # panorama column of the patch's left edge
    moved: bool = False                # ever seen moving (frame differencing)
    still: int = 0                     # consecutive frames seen without moving
    is_object: bool = False            # its outline was found to be an image edge
    ghost: int = 0                     # consecutive still frames that showed revealed background


@dataclass
class PatternObservation:
    """What a blob looks like in the panorama."""

    azimuth: float
    hist: np.ndarray
    patch: np.ndarray
    patch_mask: np.ndarray
    col0: int
    row0: int


class PatternTracker:
    def __init__(self, pano: PanoramaMaps, memory: int, gate0: float = math.radians(12.0),
                 gate_rate: float = math.radians(1.0), max_appearance: float = 0.5,
                 max_appearance_relaxed: float = 0.85, w_pos: float = 0.5):
        self.pano = pano
        self.memory = int(memory)
        self.gate0 = float(gate0)
        self.gate_rate = float(gate_rate)
        self.max_appearance = float(max_appearance)
        self.max_appearance_relaxed = float(max_appearance_relaxed)
        self.w_pos = float(w_pos)
        self.objects: list[TrackedPattern] = []
        self._next_id = 1

    # ------------------------------------------------------------------
    def observe(self, image: np.ndarray, fg_full_offset: tuple[np.ndarray, int, int], azimuth: float,
                az_half_width: float, alpha_top: float, alpha_bottom: float) -> PatternObservation:
        """Unwarp one blob's window of the panorama.

        image: (H, W, 3) full frame.  fg_full_offset: (mask (h, w) uint8 over
        the ROI crop, x0, y0 of the crop).  The window spans the blob's
        azimuth +- az_half_width and incidence [alpha_top, alpha_bottom]."""
        P = self.pano
        # PanoramaMaps.azimuth_to_column and incidence_to_row in scalar arithmetic (the same operations)
        c_mid = ((float(azimuth) - P.theta0) % (2.0 * math.pi)) * P.width / (2.0 * math.pi)
        half = az_half_width * P.width / (2.0 * math.pi) + 1.0
        c0 = int(math.floor(c_mid - half))
        c_end = int(math.ceil(c_mid + half)) + 1
        rows_h, span = max(P.height - 1, 1), P.alpha_bottom - P.alpha_top
        r0 = int(max(0, math.floor((float(alpha_top) - P.alpha_top) * rows_h / span) - 1))
        r1 = int(min(P.height, math.ceil((float(alpha_bottom) - P.alpha_top) * rows_h / span) + 2))
        if r1 <= r0:
            r0, r1 = max(0, r1 - 2), max(r1, 2)
        if 0 <= c0 and c_end <= P.width:           # the window does not wrap: a slice
            mx = np.ascontiguousarray(P.map_x[r0:r1, c0:c_end])
            my = np.ascontiguousarray(P.map_y[r0:r1, c0:c_end])
        else:
            cols = np.arange(c0, c_end) % P.width
            mx = np.ascontiguousarray(P.map_x[r0:r1][:, cols])
            my = np.ascontiguousarray(P.map_y[r0:r1][:, cols])
        patch = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        mask, x0, y0 = fg_full_offset
        pmask = cv2.remap(mask, mx - x0, my - y0, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT)
        # the histogram counts only the mask's pixels: hue and saturation of its bounding box suffice
        x, y, w, h = cv2.boundingRect(pmask)
        if w == 0:
            x, y, w, h = 0, 0, pmask.shape[1], pmask.shape[0]
        hsv = cv2.cvtColor(patch[y:y + h, x:x + w], cv2.COLOR_BGR2HSV)
        hist = soft_histogram(hsv, pmask[y:y + h, x:x + w])
        return PatternObservation(azimuth, hist.astype(np.float32), patch, pmask, c0 % P.width, r0)

    # ------------------------------------------------------------------
    def _gate(self, o: TrackedPattern) -> float:
        k = o.lost + 1
        return self.gate0 + self.gate_rate * (k - 1) + 0.5 * abs(o.omega) * k

    def cost_matrix(self, objects: list[TrackedPattern], obs: list[PatternObservation],
                    max_appearance: float | None = None) -> np.ndarray:
        """(len(objects), len(obs)) matching costs, _INF where not allowed."""
        max_app = self.max_appearance if max_appearance is None else max_appearance
        C = np.full((len(objects), len(obs)), _INF)
        azimuths = [b.azimuth for b in obs]
        for i, o in enumerate(objects):
            for j, d_pos in enumerate(self._d_pos_row(o, azimuths)):
                if d_pos > 1.0:
                    continue
                b = obs[j]
                d_app = float(cv2.compareHist(o.hist, b.hist, cv2.HISTCMP_BHATTACHARYYA))
                if d_app > max_app:
                    continue
                C[i, j] = d_app + self.w_pos * d_pos
        return C

    def _d_pos(self, o: TrackedPattern, azimuth: float) -> float:
        k = o.lost + 1
        return abs(wrap(azimuth - (o.azimuth + o.omega * k))) / self._gate(o)

    def _d_pos_row(self, o: TrackedPattern, azimuths: list[float]) -> list[float]:
        """[_d_pos(o, a) for a in azimuths], the same operations with the
        object's prediction and gate taken once and ``wrap`` inlined."""
        k = o.lost + 1
        pred = o.azimuth + o.omega * k
        gate = self._gate(o)
        pi, two_pi, fmod = math.pi, 2.0 * math.pi, math.fmod
        row = []
        for a in azimuths:
            w = fmod(a - pred + pi, two_pi)
            if w <= 0.0:
                w += two_pi
            row.append(abs(w - pi) / gate)
        return row

    def match(self, azimuths: list[float], alpha_tops: list[float],
              observe: Callable[[int], PatternObservation], relaxed: bool = False) -> list[int]:
        """Assign an object id to every blob (creating objects as needed),
        update the objects, age the unmatched ones.  Returns the ids in the
        order of the blobs.

        ``observe(j)`` unwarps blob j to the panorama; it is called only when
        appearance is needed: a blob that is the only one in the gate of a
        single object seen in the last frame, and in no other object's gate,
        is matched by position alone (its pattern is refreshed every
        ``REFRESH_EVERY`` frames); everything else (new objects, objects
        coming back from an occlusion, crossings) is matched on appearance.
        ``relaxed``: the light just changed, appearance is trusted less."""
        n = len(azimuths)
        ids = [0] * n
        cache: dict[int, PatternObservation] = {}

        def obs(j: int) -> PatternObservation:
            if j not in cache:
                cache[j] = observe(j)
            return cache[j]

        gate = [[d <= 1.0 for d in self._d_pos_row(o, azimuths)] for o in self.objects]
        in_gates = [sum(g[j] for g in gate) for j in range(n)]      # objects whose gate holds blob j
        matched: set[int] = set()
        for i, o in enumerate(self.objects):
            js = [j for j in range(n) if gate[i][j]]
            if o.lost == 0 and len(js) == 1 and in_gates[js[0]] == 1:
                j = js[0]
                self._update(o, azimuths[j], alpha_tops[j], obs(j) if o.age % REFRESH_EVERY == 0 else None)
                ids[j] = o.id
                matched.add(i)
        rest_o = [i for i in range(len(self.objects)) if i not in matched]
        rest_b = [j for j in range(n) if ids[j] == 0]
        if rest_o and rest_b:
            C = self.cost_matrix([self.objects[i] for i in rest_o], [obs(j) for j in rest_b],
                                 self.max_appearance_relaxed if relaxed else self.max_appearance)
            for r, c in zip(*linear_sum_assignment(C)):
                if C[r, c] >= _INF:
                    continue
                i, j = rest_o[r], rest_b[c]
                o = self.objects[i]
                self._update(o, azimuths[j], alpha_tops[j], obs(j))
                ids[j] = o.id
                matched.add(i)
        for i, o in enumerate(self.objects):
            if i not in matched:
                o.lost += 1
        for j in range(n):
            if ids[j] == 0:
                b = obs(j)
                o = TrackedPattern(self._next_id, b.azimuth, 0.0, alpha_tops[j], b.hist.copy(), 0, 1, b.patch, b.col0)
                self._next_id += 1
                self.objects.append(o)
                ids[j] = o.id
        self.objects = [o for o in self.objects if o.lost <= self.memory]
        return ids

    @staticmethod
    def _update(o: TrackedPattern, azimuth: float, alpha_top: float, ob: PatternObservation | None) -> None:
        k = o.lost + 1
        step = wrap(azimuth - o.azimuth) / k
        o.omega = step if o.age < 2 else 0.6 * o.omega + 0.4 * step
        o.azimuth = azimuth
        o.incidence_top = alpha_top
        if ob is not None:
            o.hist = 0.7 * o.hist + 0.3 * ob.hist            # the pattern follows slow appearance changes
            o.patch, o.patch_col = ob.patch, ob.col0
        o.lost = 0
        o.age += 1

    def forget(self, pattern_id: int) -> None:
        self.objects = [o for o in self.objects if o.id != pattern_id]

    def get(self, pattern_id: int) -> TrackedPattern | None:
        for o in self.objects:
            if o.id == pattern_id:
                return o
        return None
