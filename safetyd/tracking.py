"""Tracking: Detections -> Tracks, one Kalman filter per person (SPEC section 1).

State and model
---------------
Each track runs a filterpy KalmanFilter on

    x = (p_x, p_y, v_x, v_y, b)        (5,)

constant velocity on the floor plane, plus b = h0 - h_true, the error of the
person-height prior that every single-camera detection of this person shares
(safetyd.localisation: it is the same every frame, so it must be a state,
not noise, or the filter would average it away and report a covariance
smaller than the truth).

    F(dt) = [[I2, dt I2, 0], [0, I2, 0], [0, 0, 1]]
    Q(dt) = q [[dt^3/3 I2, dt^2/2 I2], [dt^2/2 I2, dt I2]]  (+ q_b dt for b)

the continuous white-noise acceleration model (filterpy
Q_continuous_white_noise), so that predicting once over 0.2 s or five times
over 0.04 s gives the same covariance: tracks are predicted both to frame
stamps and to arbitrary supervisor cycle times.  The spectral density is set
from tracking.max_accel_mps2: the 3-sigma velocity change over one second is
a_max * 1 s, q = a_max^2 / 9 (m^2/s^3).

Measurement, for a LocatedDetection (z = (x, y, h - h0) from the localiser,
R_noise its white covariance, B the gain of b):

    z = H x + v,   H = [[1, 0, 0, 0, B_x], [0, 1, 0, 0, B_y], [0, 0, 0, 0, B_h - 1]],  v ~ N(0, R_noise)

The third row (the height a multi-camera fit measured) informs b; for one
camera B_h = 1 and the row carries nothing, so it is neutralised.

Each detection's bias is relative to its own prior mean h0_d (the localiser
lowers it where a blob's width bounds the range, or where two cameras agree
with a short person better: safetyd.localisation "Width bound",
"Short-person hypothesis"); a track's b is relative to the h0 it was born with.  With
b_d = h0_d - h_true = b + (h0_d - h0), the detection is referred to the
track's h0 before gating and updating:

    z - H[:, 4] (h0_d - h0)  =  H x + v

(exact for the linear model above, to first order for the localiser's fits:
over a gap of 0.65 m between the two means that first order has run a
short person's track 0.7-1 m nearer than they were, docs/campaign.md "Short
people"; zero shift when the two means agree).  A detection whose mean was lowered
(either way) under a track's height estimate, REBASE_DETECTIONS in a row, while the
track's b is still mostly prior (P_bb >= REBASE_MIN_VAR_SHARE sigma_h^2: one
camera has seen them), also re-bases the track, as if it had been born with
the most lenient of those means (``_rebase``: b's mean moves, and the
positions with it along P's b column: nearer the camera).  A lowered mean
never lowers a track's reported height (``Track.height_m``, the capsule
proximity and the zones use) while b is prior: what it took off
(``cap_shift``) is added back in the share P_bb / sigma_h^2 (at most all of
it), so a blob wider than its person, which may well be a standing person,
shortens no capsule, and a height cameras measure later stands.  A plain
Detection is z = (x, y) with R = cov.

Association: per detection stamp, Mahalanobis distance of each detection to
each track's prediction at that stamp, d^2 = y^T S^-1 y on (x, y) with
S = H P H^T + R; pairs with d > tracking.gate_mahalanobis are refused; the
rest are assigned by scipy.optimize.linear_sum_assignment on
d^2 + ln det S (the negative log-likelihood up to a constant).

Time: a detection updates its track at the detection's own stamp (the filter
is predicted from its last update to that stamp).  A detection older than a
track's last update is out of sequence for that track and is not applied to
it (counted in ``stats``).  ``tracks_at(now)`` predicts copies to ``now``.

Lifecycle
---------
tentative --confirm_hits detections--> confirmed --no detection for coast_after_s--> coasting
coasting --a detection--> confirmed.  Deletion:

- any track whose 3-sigma region lies wholly outside the room (it left);
- a tentative track unseen for tentative_timeout_s (never confirmed as a person);
- a coasting track only when its covariance is meaningless (Z_d > coast_max_zd_m)
  AND its 3-sigma region cannot reach the arm: |p| - Z_d > arm_reach + person_radius.
  A coasting track that could still be close is kept, its covariance growing.
  With ``hand_over_to_unseen`` this rule is not applied to a track last seen
  near the arm: the two rules below decide it (a person who walked away fast
  could have turned back into a place no camera sees).
- a coasting track last seen away from the arm after coast_max_s; one last seen
  near the arm when the cameras have kept everything it could have reached in
  clear view for coast_visible_s (negative evidence, below);
- with ``hand_over_to_unseen`` (the daemon sets it when the zone file's
  ``coverage`` is enabled): a coasting track last seen near the arm whose reach
  went unseen is *handed over* after coast_max_s: it is deleted and its reach
  (a disc, ``handed_over``) is put into the unseen space (safetyd.unseen_space,
  ``seed``), which from then on answers for where that person could be: the
  disc's cells no ready camera sees, grown at coast_reach_speed_mps and emptied
  where a camera sees clear.  Without it such a track is kept until seen again,
  its Z_d growing over the whole cell (campaign F4: an orphan holding STOP for
  up to 10 s with nobody there).
- with ``hand_over_to_unseen``, two deletions become hand-overs of the reach
  (``_hand_over_instead``): a confirmed track last seen away from the arm, due
  after coast_max_s, whose predicted 3-sigma region reaches the arm (someone
  walking in whom no camera saw again; ``stats["handed_over_far"]``), and a
  coasting track last seen near the arm whose filter ran out of the room.

Z_d (the SSM position uncertainty) is the 3-sigma radius of the largest
eigenvalue of the position covariance: Z_d = 3 sqrt(lambda_max(P_xy)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter
from scipy.optimize import linear_sum_assignment

from safetyd.config import TrackingConfig
from safetyd.localisation import LocatedDetection
from safetyd.types import Detection, FloatArray, Track, TrackStatus

DIM_X = 5
DIM_Z = 3
SIGMA_BIRTH_M = 10.0         # vague position prior a first detection overrides
SIGMA_V0_MPS = 1.0          # prior on a new track's velocity (walking speed scale)
Q_BIAS_M2_PER_S = 0.02**2   # the height error may drift a little (posture)
SAME_STAMP_S = 1e-6
HANDLED_MEMORY_S = 2.0       # a redelivered detection is recognised this long after its stamp
HEIGHT_ROW_MIN_GAIN = 0.05  # |B_h - 1| below this: the detection says nothing about the height
REBASE_MARGIN_M = 0.05      # a capped prior mean this far under a track's height re-bases the track
REBASE_MIN_VAR_SHARE = 0.5  # ... if b is still mostly prior (P_bb at least this share of sigma_h^2)
REBASE_DETECTIONS = 3       # ... on this many detections in a row (the most lenient of them): one blob
                            # widened by a ghost for a frame must not move a standing person for good


@dataclass
class _Track:
    id: int
    kf: KalmanFilter
    t: float                 # time of kf.x, kf.P
    t_first: float
    t_last_hit: float
    hits: int
    h0: float
    confirmed: bool = False
    last_xy: tuple[float, float] = (0.0, 0.0)   # filtered position at the last detection
    z_last: float = 0.0                         # Z_d at the last detection
    evidence_lost: bool = False                 # coasting: some place the person could have reached went unseen
    t_clear: float = -math.inf                  # coasting: when that whole reach was last seen, empty
    version: int = 0                            # bumped whenever kf.x, kf.P change (prediction memo)
    memo: tuple | None = None                   # (version, t, x, P) of the last _predicted
    cap_shift: float = 0.0                      # how far lowered prior means have lowered the height estimate
    cap_run: int = 0                            # detections in a row whose capped mean is under the estimate
    cap_run_max: float = -math.inf              # ... the most lenient (highest) of their means


EVIDENCE_FRESH_S = 0.25       # the last clear view of a coasting person's reach must be this recent
_Q_CACHE_SIZE = 256


class Tracker:
    """Multi-person tracker.  Deterministic: the same detections in the same
    order give the same tracks and ids."""

    def __init__(self, cfg: TrackingConfig, room_size_m=(10, 10, 3), arm_reach_m: float = 1.3):
        self.cfg = cfg
        self.room_half = (0.5 * float(room_size_m[0]), 0.5 * float(room_size_m[1]))
        self.arm_reach_m = float(arm_reach_m)
        # q = a_max^2 / 9: 3-sigma velocity change over 1 s equals a_max * 1 s
        self.q = cfg.max_accel_mps2**2 / 9.0
        self._q_cache: dict[float, FloatArray] = {}       # |dt| -> Q(dt)
        self._tracks: list[_Track] = []
        self._next_id = 1
        self._t_latest = -math.inf
        self._clear = None                                 # this cycle's line of sight: (xy, radius) -> bool
        self.stats = {"updates": 0, "births": 0, "deleted": 0, "out_of_sequence": 0, "gated_out": 0,
                      "handed_over": 0, "handed_over_on_pickup": 0, "handed_over_far": 0,
                      "redelivered": 0, "rebased": 0}
        self.hand_over_to_unseen = False                   # see the module doc's Lifecycle
        self._handed_over: list[tuple[tuple[float, float], float]] = []
        self._handled: dict[tuple, None] = {}              # keys of the detections handled lately, in order

    def set_line_of_sight(self, clear) -> None:
        """``clear(xy, radius) -> bool`` for this cycle
        (``safetyd.line_of_sight.LineOfSight.sees_disc``): is every place a
        person could stand within radius of xy seen by a ready camera?
        Negative evidence for coasting tracks last seen near the arm; None:
        no evidence this cycle (such tracks are then kept until seen again)."""
        self._clear = clear

    # ------------------------------------------------------------------
    # model
    def F(self, dt: float) -> FloatArray:
        """(5, 5) state transition over dt."""
        F = np.eye(DIM_X)
        F[0, 2] = F[1, 3] = dt
        return F

    def Q(self, dt: float) -> FloatArray:
        """(5, 5) process noise over |dt| (continuous white acceleration)."""
        a = abs(dt)
        Q = self._q_cache.get(a)
        if Q is None:
            # the same few intervals recur (frame and cycle periods): filterpy builds each once
            Q = np.zeros((DIM_X, DIM_X))
            Q[:4, :4] = Q_continuous_white_noise(dim=2, dt=a, spectral_density=self.q,
                                                 block_size=2, order_by_dim=False)
            Q[4, 4] = Q_BIAS_M2_PER_S * a
            if len(self._q_cache) >= _Q_CACHE_SIZE:
                self._q_cache.clear()
            self._q_cache[a] = Q
        return Q.copy()

    def _predicted(self, tr: _Track, t: float) -> tuple[FloatArray, FloatArray]:
        """x (5,), P (5, 5) of a track at time t, without changing it.  The
        same (track state, t) recurs within a cycle (gating, lifecycle,
        ``tracks_at``): the last result is kept; callers must not modify it."""
        m = tr.memo
        if m is not None and m[0] == tr.version and m[1] == t:
            return m[2], m[3]
        dt = t - tr.t
        F = self.F(dt)
        # x = F x ;  P = F P F^T + Q
        x, P = F @ tr.kf.x[:, 0], F @ tr.kf.P @ F.T + self.Q(dt)
        tr.memo = (tr.version, t, x, P)
        return x, P

    @staticmethod
    def _measurement(det: Detection) -> tuple[FloatArray, FloatArray, FloatArray, float | None]:
        """z (3,), H (3, 5), R (3, 3) of a detection, and the height prior's
        mean its bias b_d refers to (None: a plain Detection, no bias)."""
        H = np.zeros((DIM_Z, DIM_X))
        H[0, 0] = H[1, 1] = 1.0
        R = np.zeros((DIM_Z, DIM_Z))
        z = np.zeros(DIM_Z)
        z[:2] = det.xy
        if isinstance(det, LocatedDetection) and det.R_noise is not None and det.B is not None:
            H[0, 4], H[1, 4] = det.B[0], det.B[1]
            R[:] = det.R_noise
            gain = det.B[2] - 1.0
            if abs(gain) >= HEIGHT_ROW_MIN_GAIN and det.height_m is not None:
                H[2, 4] = gain
                z[2] = det.height_m - det.h0
            else:
                R[2, :] = R[:, 2] = 0.0
                R[2, 2] = 1.0
            R[:2, :2] += 1e-8 * np.eye(2)
            return z, H, R, float(det.h0)
        R[:2, :2] = det.cov
        R[2, 2] = 1.0
        return z, H, R, None

    # ------------------------------------------------------------------
    def update(self, detections: list[Detection], now: float | None = None) -> None:
        """Apply detections, each at its own stamp (in stamp order).

        now: optional, the time up to which every frame has been processed,
        so that tracks nobody saw are aged even when ``detections`` is empty.
        """
        dets = sorted((d for d in detections if _finite_detection(d)), key=lambda d: d.stamp)
        k = 0
        while k < len(dets):
            t = dets[k].stamp
            group = [dets[k]]
            k += 1
            while k < len(dets) and dets[k].stamp - t <= SAME_STAMP_S:
                group.append(dets[k])
                k += 1
            self._update_at(t, group)
            self._t_latest = max(self._t_latest, t)
            self._lifecycle(self._t_latest)
        if now is not None:
            self._t_latest = max(self._t_latest, float(now))
            self._lifecycle(self._t_latest, evidence=True)

    def _update_at(self, t: float, group: list[Detection]) -> None:
        # a detection delivered again (the same stamp, cameras and position as one handled before:
        # applied, gated out or born) is the same measurement: applying it twice would shrink Z_d on no
        # new evidence, or start a second track for one person
        fresh = []
        for d in group:
            key = _detection_key(d)
            if key in self._handled:
                self.stats["redelivered"] += 1
            else:
                self._handled[key] = None
                fresh.append(d)
        group = fresh
        if not group:
            return
        horizon = t - HANDLED_MEMORY_S
        while self._handled:
            oldest = next(iter(self._handled))
            if oldest[0] >= horizon:
                break
            del self._handled[oldest]
        meas = [self._measurement(d) for d in group]
        n_t, n_d = len(self._tracks), len(group)
        d2 = np.full((n_t, n_d), np.inf)
        cost = np.full((n_t, n_d), np.inf)
        if n_t and n_d:
            # the gate uses the position rows only: every detection against one track at once
            z2 = np.array([m[0][:2] for m in meas])              # (n_d, 2)
            H2 = np.array([m[1][:2] for m in meas])              # (n_d, 2, 5)
            R2 = np.array([m[2][:2, :2] for m in meas])          # (n_d, 2, 2)
            h0s = np.array([math.nan if m[3] is None else m[3] for m in meas])
            for i, tr in enumerate(self._tracks):
                x, P = self._predicted(tr, t)
                shift = np.nan_to_num(h0s - tr.h0)                # each detection referred to the track's h0
                zi = z2 - H2[:, :, 4] * shift[:, None] if shift.any() else z2
                d2[i], log_det = _gate(x, P, zi, H2, R2)
                if t < tr.t - SAME_STAMP_S:
                    continue          # out of sequence for this track: gate only (births)
                cost[i] = d2[i] + log_det
        gate2 = self.cfg.gate_mahalanobis**2
        assigned: set[int] = set()
        if n_t and n_d:
            big = 1e12
            allowed = np.isfinite(cost) & (d2 <= gate2)
            rows, cols = linear_sum_assignment(np.where(allowed, cost, big))
            for i, j in zip(rows, cols):
                if allowed[i, j]:
                    self._apply(self._tracks[i], t, meas[j])
                    assigned.add(j)
        for j, det in enumerate(group):
            if j in assigned:
                continue
            if n_t and np.any(~np.isfinite(cost[:, j]) & (d2[:, j] <= gate2)):
                self.stats["out_of_sequence"] += 1
            if n_t and np.any(d2[:, j] <= gate2):
                self.stats["gated_out"] += 1
                continue                      # inside an existing track's gate: not a new person
            if self._outside_room(det.xy, det.cov):
                continue
            self._birth(t, det, meas[j])

    def _apply(self, tr: _Track, t: float, m: tuple[FloatArray, FloatArray, FloatArray, float | None]) -> None:
        z, H, R, h0_d = m
        if h0_d is not None and h0_d != tr.h0:           # referred to the track's h0 (module doc)
            z = z - H[:, 4] * (h0_d - tr.h0)
        if (self.hand_over_to_unseen and tr.confirmed and t - tr.t_last_hit > self.cfg.coast_after_s
                and self._near_arm(tr)
                and math.hypot(z[0] - tr.last_xy[0], z[1] - tr.last_xy[1])
                > tr.z_last + 2.0 * self.cfg.person_radius_m):
            # a coasting track's gate has grown to take in anyone: picked up far from where its person
            # was last seen near the arm, it may be someone else, so where that person could be is
            # handed to the unseen space before the track moves away (a review found the hidden person
            # then tracked by nobody); if it was them, the cameras clear it as they see it empty
            self._handed_over.append((tr.last_xy, self._reach(tr, t)))
            self.stats["handed_over_on_pickup"] += 1
        dt = t - tr.t
        tr.kf.predict(F=self.F(dt), Q=self.Q(dt))
        if h0_d is not None:
            self._rebase(tr, h0_d)
        _schmidt_update(tr.kf, z, H, R)
        tr.version += 1
        tr.t = t
        tr.t_last_hit = t
        tr.last_xy = (float(tr.kf.x[0, 0]), float(tr.kf.x[1, 0]))
        tr.z_last = _z_d(tr.kf.P[:2, :2])
        tr.evidence_lost, tr.t_clear = False, -math.inf
        tr.hits += 1
        if tr.hits >= self.cfg.confirm_hits:
            tr.confirmed = True
        self.stats["updates"] += 1

    def _rebase(self, tr: _Track, h0_d: float) -> None:
        """REBASE_DETECTIONS detections in a row whose prior mean the width
        bound or the short-person hypothesis lowered under this track's
        height estimate (by REBASE_MARGIN_M)
        while the track's b is still mostly prior (one camera has seen them,
        or none measured their height): the track takes the most lenient of
        those means as if it had been born with it.  b's mean moves by
        db = (h0 - b) - h0_cap and the state with it along its covariance,
        x += P[:, 4] / P_bb db (the positions by about -B db: nearer the
        camera), P unchanged.  Only ever lower: a person who stands up again
        keeps the lower estimate, nearer, while the track lives."""
        x, P = tr.kf.x, tr.kf.P
        height = tr.h0 - float(x[4, 0])
        p_bb = float(P[4, 4])
        # only a mean the width bound or the short-person hypothesis lowered (under the configured prior's)
        # re-bases: an uncapped detection of a track whose height estimate is above the prior's mean is no
        # evidence that the person is shorter
        if not (h0_d < min(height - REBASE_MARGIN_M, self.cfg.person_height_m)
                and p_bb >= REBASE_MIN_VAR_SHARE * self.cfg.height_sigma_m ** 2):
            tr.cap_run, tr.cap_run_max = 0, -math.inf
            return
        tr.cap_run += 1
        tr.cap_run_max = max(tr.cap_run_max, h0_d)
        if tr.cap_run < REBASE_DETECTIONS:
            return
        db = height - tr.cap_run_max
        tr.cap_run, tr.cap_run_max = 0, -math.inf
        if db <= REBASE_MARGIN_M:
            return
        tr.kf.x = x + P[:, 4:5] / p_bb * db
        tr.cap_shift += db
        self.stats["rebased"] += 1

    def _cap_back(self, tr: _Track, P: FloatArray) -> float:
        """The height a lowered prior mean (width bound, short-person
        hypothesis) took off a track, added back to its
        reported height (the capsule), in the share that b is still prior:
        once cameras measure the height (P_bb shrinks), the measurement
        stands."""
        if tr.cap_shift == 0.0:
            return 0.0
        return tr.cap_shift * min(1.0, float(P[4, 4]) / self.cfg.height_sigma_m ** 2)

    def _birth(self, t: float, det: Detection, m: tuple[FloatArray, FloatArray, FloatArray, float | None]) -> None:
        """A tentative track from one detection: a vague prior on position
        (SIGMA_BIRTH_M), velocity ~ N(0, SIGMA_V0^2), b ~ N(0, sigma_h^2),
        updated with the detection (so P_pp ~ R_xy + B sigma_h^2 B^T and the
        position-b correlation -B sigma_h^2 come out of the filter itself)."""
        z, H, R, h0_d = m
        h0 = h0_d if h0_d is not None else self.cfg.person_height_m
        cap_shift = max(self.cfg.person_height_m - h0, 0.0)      # born with a capped prior
        kf = KalmanFilter(dim_x=DIM_X, dim_z=DIM_Z)
        kf.x = np.array([z[0], z[1], 0.0, 0.0, 0.0]).reshape(DIM_X, 1)
        kf.P = np.diag([SIGMA_BIRTH_M**2, SIGMA_BIRTH_M**2, SIGMA_V0_MPS**2, SIGMA_V0_MPS**2,
                        self.cfg.height_sigma_m**2])
        _schmidt_update(kf, z, H, R)
        self._tracks.append(_Track(id=self._next_id, kf=kf, t=t, t_first=t, t_last_hit=t, hits=1,
                                   h0=h0, confirmed=self.cfg.confirm_hits <= 1,
                                   last_xy=(float(kf.x[0, 0]), float(kf.x[1, 0])), cap_shift=cap_shift))
        self._next_id += 1
        self.stats["births"] += 1

    # ------------------------------------------------------------------
    def _lifecycle(self, t: float, evidence: bool = False) -> None:
        """Delete the tracks that should go; with ``evidence`` (once per
        processed frame set, ``update(..., now=t)``), first look whether the
        cameras still see every place each coasting person near the arm
        could have reached."""
        keep = []
        for tr in self._tracks:
            if evidence:
                self._watch(tr, t)
            why = self._should_delete(tr, t)
            if why is not None:
                instead = self._hand_over_instead(tr, t, why)
                if instead is not None:
                    self._handed_over.append((tr.last_xy, self._reach(tr, t)))
                    self.stats[instead] += 1
                else:
                    self.stats["deleted"] += 1
            elif self._should_hand_over(tr, t):
                self._handed_over.append((tr.last_xy, self._reach(tr, t)))
                self.stats["handed_over"] += 1
            else:
                keep.append(tr)
        self._tracks = keep

    def pop_handed_over(self) -> list[tuple[tuple[float, float], float]]:
        """The reaches ((x, y), radius) of the tracks handed over since the
        last call (module doc, Lifecycle), for ``UnseenSpace.seed``."""
        out, self._handed_over = self._handed_over, []
        return out

    def _should_hand_over(self, tr: _Track, t: float) -> bool:
        return (self.hand_over_to_unseen and tr.confirmed and tr.evidence_lost and self._near_arm(tr)
                and t - tr.t_last_hit > self.cfg.coast_max_s)

    def _reach(self, tr: _Track, t: float) -> float:
        """Where a coasting person could be by t: within this of where they were last seen."""
        return tr.z_last + self.cfg.coast_reach_speed_mps * (t - tr.t_last_hit)

    def _should_delete(self, tr: _Track, t: float) -> str | None:
        """Why the track should go now (``_lifecycle`` may hand it over instead), or None."""
        x, P = self._predicted(tr, t)
        if self._outside_room(x[:2], P[:2, :2]):
            return "left the room"
        unseen = t - tr.t_last_hit
        if not tr.confirmed:
            return "tentative timeout" if unseen > self.cfg.tentative_timeout_s else None
        if unseen <= self.cfg.coast_after_s:
            return None
        near = self._near_arm(tr)
        if not (near and self.hand_over_to_unseen):
            # (a track last seen near the arm is left to the rules below when the unseen space can take
            # it over: the filter's 3 sigma says where the person went if they kept walking, the
            # hand-over's reach where they could be if they turned back)
            z_d = _z_d(P[:2, :2])
            meaningless = z_d > self.cfg.coast_max_zd_m
            cannot_reach = float(np.hypot(x[0], x[1])) - z_d > self.arm_reach_m + self.cfg.person_radius_m
            if meaningless and cannot_reach:
                return "meaningless and cannot reach the arm"
        # Negative evidence: the cameras cover the whole cell except the arm's own shadow, so a person
        # last seen away from the arm who came closer would have been seen again.  Such a track is
        # dropped after coast_max_s (its Z_d grows without bound, so the rule above alone would keep it
        # forever, covering the cell).  A person last seen near the arm (possibly hidden behind its
        # column) is kept, coasting, until seen again, unless every place they could have walked to since
        # (a disc around where they were last seen, growing at coast_reach_speed_mps) has been in a ready
        # camera's clear view at every cycle, with nobody detected there, for coast_visible_s
        # (safetyd.line_of_sight).  One unseen place, once, and the track is kept: fail-safe.
        if not near:
            return "coasted away from the arm" if unseen > self.cfg.coast_max_s else None
        if (not tr.evidence_lost and t - tr.t_clear <= EVIDENCE_FRESH_S
                and unseen >= self.cfg.coast_after_s + self.cfg.coast_visible_s):
            return "seen clear"
        return None

    def _hand_over_instead(self, tr: _Track, t: float, why: str) -> str | None:
        """With the unseen space on, a confirmed coasting track due for deletion whose person could
        still come to the arm is handed over (its reach) instead of forgotten; the stats key, or None.

        - Last seen near the arm and "left the room" (a filter that runs away at several m/s): the
          person may have turned back, as for the near-arm rules.
        - Last seen away from the arm, coasted coast_max_s, and its predicted 3-sigma region reaches the
          arm: someone walking in whom no camera saw again.  (The region only decides; what is handed
          over is the reach, z_last + coast_reach_speed_mps x the time unseen, the bound every hand-over
          uses: after 3 s it is ~6 m, the 3-sigma radius ~10 m.)
        """
        if not (self.hand_over_to_unseen and tr.confirmed and t - tr.t_last_hit > self.cfg.coast_after_s):
            return None
        if why == "left the room":
            return "handed_over" if self._near_arm(tr) else None
        if why != "coasted away from the arm":
            return None
        x, P = self._predicted(tr, t)
        z_d = _z_d(P[:2, :2])
        if math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(z_d) and \
                math.hypot(x[0], x[1]) - z_d > self.arm_reach_m + self.cfg.person_radius_m:
            return None
        return "handed_over_far"

    def _near_arm(self, tr: _Track) -> bool:
        return math.hypot(*tr.last_xy) <= self.arm_reach_m + self.cfg.person_radius_m + self.cfg.coast_keep_near_m

    def _watch(self, tr: _Track, t: float) -> None:
        """Negative evidence for a confirmed track unseen since t_last_hit and
        last seen near the arm: is everything it could have reached since
        (Z_d at the last detection + coast_reach_speed_mps x the time unseen)
        in a ready camera's clear view now?  Once not, never again for this
        gap: the person may have stepped into the unseen place."""
        unseen = t - tr.t_last_hit
        if not tr.confirmed or tr.evidence_lost or unseen <= 0.0 or not self._near_arm(tr):
            return
        reach = self._reach(tr, t)
        if self._clear is not None and self._clear(tr.last_xy, reach):
            tr.t_clear = t
        else:
            tr.evidence_lost = True

    def _outside_room(self, xy: FloatArray, cov: FloatArray) -> bool:
        """The 3-sigma ellipse lies wholly beyond one of the room's walls."""
        ex, ey = 3.0 * math.sqrt(max(cov[0, 0], 0.0)), 3.0 * math.sqrt(max(cov[1, 1], 0.0))
        hx, hy = self.room_half
        return bool(xy[0] - ex > hx or xy[0] + ex < -hx or xy[1] - ey > hy or xy[1] + ey < -hy)

    # ------------------------------------------------------------------
    def tracks_at(self, now: float) -> tuple[Track, ...]:
        """Every live track predicted to ``now`` (filter state unchanged)."""
        out = []
        for tr in self._tracks:
            x, P = self._predicted(tr, now)
            if not tr.confirmed:
                status = TrackStatus.TENTATIVE
            elif now - tr.t_last_hit > self.cfg.coast_after_s:
                status = TrackStatus.COASTING
            else:
                status = TrackStatus.CONFIRMED
            p, v = x[:2].copy(), x[2:4].copy()
            rng = float(np.hypot(p[0], p[1]))
            # speed toward the arm's base axis: -v . p / |p|
            toward = float(-(v @ p) / rng) if rng > 1e-9 else float(np.hypot(v[0], v[1]))
            out.append(Track(id=tr.id, status=status, stamp=float(now), xy=p, v=v,
                             cov=P[:4, :4].copy(), speed_toward_arm=toward, z_d=_z_d(P[:2, :2]),
                             radius_m=self.cfg.person_radius_m,
                             height_m=float(tr.h0 - x[4]) + self._cap_back(tr, P)))
        return tuple(sorted(out, key=lambda tk: tk.id))


def _schmidt_update(kf: KalmanFilter, z: FloatArray, H: FloatArray, R: FloatArray) -> None:
    """Kalman update in which the height error b is a *consider* state for
    the position rows (Schmidt-Kalman): the position of a detection moves
    b's covariance terms but not its estimate, since the gain B that couples
    them is computed from the same noisy incidence as the position (errors in
    variables: letting the position rows estimate b biases it).  Only the
    height row (a multi-camera fit's measured height) updates b.

    z (3,), H (3, 5), R (3, 3).  kf.x (5, 1), kf.P (5, 5) are updated in place.
    """
    x, P = kf.x, kf.P
    # y = z - H x
    y = z.reshape(DIM_Z, 1) - H @ x
    # S = H P H^T + R
    S = H @ P @ H.T + R
    SI = np.linalg.inv(S)
    # K = P H^T S^-1, then K[b, (x, y)] = 0
    K = P @ H.T @ SI
    K[4, :2] = 0.0
    # x = x + K y
    kf.x = x + K @ y
    # P = (I - K H) P (I - K H)^T + K R K^T      (Joseph form: right for any gain)
    I_KH = np.eye(DIM_X) - K @ H
    P = I_KH @ P @ I_KH.T + K @ R @ K.T
    kf.P = 0.5 * (P + P.T)
    kf.y, kf.S, kf.SI, kf.K = y, S, SI, K


def _gate(x: FloatArray, P: FloatArray, z2: FloatArray, H2: FloatArray, R2: FloatArray
          ) -> tuple[FloatArray, FloatArray]:
    """Mahalanobis d^2 and ln det S of n detections against one prediction.

    x (5,), P (5, 5): the track at the detections' stamp; z2 (n, 2), H2 (n, 2, 5),
    R2 (n, 2, 2): the detections' position rows.  y = z - H x, S = H P H^T + R
    (2, 2) per detection, inverted in closed form (S is symmetric positive definite).
    """
    y = z2 - H2 @ x                                              # (n, 2)
    S = H2 @ P @ H2.transpose(0, 2, 1) + R2                      # (n, 2, 2)
    a, b, c, d = S[:, 0, 0], S[:, 0, 1], S[:, 1, 0], S[:, 1, 1]
    det = a * d - b * c
    # y^T S^-1 y with S^-1 = [[d, -b], [-c, a]] / det
    d2 = (y[:, 0] * (d * y[:, 0] - b * y[:, 1]) + y[:, 1] * (a * y[:, 1] - c * y[:, 0])) / det
    return d2, np.log(np.maximum(det, 1e-300))


def _z_d(P_xy: FloatArray) -> float:
    """3-sigma radius of the largest eigenvalue of a (2, 2) covariance:
    lambda_max = (a + c) / 2 + sqrt(((a - c) / 2)^2 + b^2), from the lower triangle."""
    a, b, c = float(P_xy[0, 0]), float(P_xy[1, 0]), float(P_xy[1, 1])
    lam = 0.5 * (a + c) + math.hypot(0.5 * (a - c), b)
    return 3.0 * math.sqrt(max(lam, 0.0))


def _finite_detection(d: Detection) -> bool:
    return (math.isfinite(d.stamp) and bool(np.all(np.isfinite(d.xy)))
            and bool(np.all(np.isfinite(d.cov))))


def _detection_key(d: Detection) -> tuple:
    """What makes two deliveries the same measurement: stamp, cameras, position."""
    xy = np.asarray(d.xy, dtype=float)
    return (float(d.stamp), tuple(d.cameras), float(xy[0]), float(xy[1]))
