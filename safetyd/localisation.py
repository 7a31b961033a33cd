"""Localisation: fisheye blobs -> people on the floor plane (SPEC section 1).

Model
-----
A person stands upright at (x, y) with height h; the head is a sphere of
radius r_h (tracking.head_radius_m) under the head top, the feet a sphere of
radius r (tracking.person_radius_m) on the floor.  The unknowns of one person
are q = (x, y, h).  Each camera C that sees the person measures, from its
blob (camera frame, safetyd.types.Blob):

    theta          azimuth of the body axis          = atan2(y_C, x_C) of s_top
    alpha_top      incidence of the head's near edge = angle(s_top, z_C) - asin(r_h / |s_top|)
    alpha_bottom   incidence of the feet's near edge = angle(s_bot, z_C) + asin(r / |s_bot|)
                   (used only when the feet are inside the field of view)

with s_top = R_CB ((x, y, h - r_h) - c_B) and s_bot = R_CB ((x, y, r) - c_B)
in the camera frame: a sphere of radius r seen from the camera spans
asin(r / |s|) around its centre's direction, so its nearest point to the
optical axis is at the centre's incidence minus that (r_h = 0: the head top
on the axis).  The height has a prior h ~ N(h0, sigma_h^2) (tracking.person_height_m,
tracking.height_sigma_m).

Weighted least squares (Gauss-Newton) over q, whitened residuals

    e = [ (z_i - f_i(q)) / sigma_i ;  (h0 - h) / sigma_h ]       theta errors wrapped to (-pi, pi]
    A = [ J_i / sigma_i ;  e_h^T / sigma_h ]                      J_i = d f_i / d q
    dq = (A^T A)^-1 A^T e

and at the solution Sigma = (A^T A)^-1 (3, 3).  Two or more cameras: the
azimuths intersect on the floor (and the incidences fix h); rays nearly
parallel leave A^T A nearly singular along them, so Sigma is large along the
rays, and the incidences with the height prior still bound it.  One camera:
the range comes from alpha_top and the height prior; Sigma says how unsure
(sigma_rho ~ tan(alpha) sigma_h from the prior alone).

Honest uncertainty for a filter
-------------------------------
The height prior's error b = h0 - h_true is the same in every frame of one
person, so a filter that averaged single-camera detections as if their errors
were independent would shrink its covariance below the truth.  The error of
the estimate splits (linearised) into a white part and a part driven by b:

    q_hat - q = Sigma J^T W v  +  Sigma Lambda0 e_h b          Lambda0 = e_h e_h^T / sigma_h^2
    R_noise   = Sigma (J^T W J) Sigma                          (3, 3), white, new every frame
    B         = Sigma e_h / sigma_h^2                          (3,), gain of the shared bias b

(R_noise + B sigma_h^2 B^T = Sigma).  `LocatedDetection` carries both; the
tracker keeps b as a state (safetyd.tracking).

Width bound
-----------
A crouching or short person read through the height prior alone is placed
too far away: their head top's incidence is that of a 1.75 m person farther
out (a 1.0 m person 0.9 m from a camera reads about 2 m away).  The blob's width
does not depend on height: an upright body of half-width r at horizontal
range rho from the camera's axis spans asin(r / rho) on each side of its
azimuth (``Blob.half_width``, beta), so with nobody wider than r_max
(tracking.person_max_radius_m)

    rho <= rho_max = r_max / sin(beta)

and, at the blob's top incidence, the height is at most the one that puts the
person at rho_max (upright camera): the head's centre at dz above the camera
with its near edge at alpha_top, phi - asin(r_h sin(phi) / rho_max) = alpha_top
(``_head_height``; phi = alpha_top when r_h = 0),

    h <= h_cap = z_c + r_h + rho_max / tan(phi)

The height prior's mean for a cluster is the largest h_cap of its blobs when
every blob has one below h0, else h0 (``_prior_mean``; never below the height
bounds' floor); its spread stays sigma_h, and the detection carries that mean
as its ``h0``.  The bound only ever lowers the prior, so it only ever moves a
person nearer the camera: a blob the arm narrows gives a weaker bound, two
people in one blob a nearer one.  No bound comes from a blob whose top the arm
may hide (``top_occluded``), one without a width (NaN), one whose top is beyond
MAX_CAP_INCIDENCE_RAD (80 deg: near the horizon the cap would bring a blob
fragment read tens of metres out, which no zone ever reached, into the room
with a spread of metres that does), or one from a camera whose optical axis is more than
UPRIGHT_TOLERANCE_RAD off the vertical (the geometry above is an upright
camera's; a tilted one would cap standing people); nor from a cluster holding
one of them.  The most lenient camera decides because a blob is far more often
wider than its person (a ghost of the background model joined to it, two
people) than narrower: a ghost-widened blob in one camera must not pull a
person two cameras place far away to the arm (arrive-during-startup did).
With r_max 0.30 m and people of 0.18-0.27 m it binds only for people the
height prior places at least 1.1-1.7x too far (less the pipeline's own width
bias, about +5 %: docs/tracking.md).

Short-person hypothesis
-----------------------
Where two or more cameras see a person whose top is beyond the width bound's
reach (a child or someone crouching, a few metres out), the cameras' rays
and the standing prior disagree: a 0.98 m person 4.5 m out was fitted 9 m
out in a simulated frame (chi-square 7.7 against 0.5 under 1.10 m;
noise-free 6.7 m, 10.8 against 0.3), and a filter that refers such detections
to its own height through the gain B, linearised 0.8 m of height away, ends
up confident and wrong (in the simulator the track drifted to the arm's
base, which then stopped for good).  So a cluster with blobs of two or more
cameras whose standing fit pulls the height at least SHORT_TRY_PULL_SIGMA
sigma_h under the prior mean is fitted again under a second prior mean,
tracking.short_height_m (1.10 m, same sigma_h: 0.5-1.7 m at 3 sigma), and
that fit is taken when its chi-square is lower by more than
SHORT_CHI2_PENALTY (2 ln 9: prior odds of 9 to 1 for standing).  The
detection carries 1.10 as its ``h0``, so the tracker treats it as it treats
a width-capped one.  One camera alone cannot tell the two apart (the prior
row is fitted exactly under either), so it never takes the hypothesis.  A
lower prior mean moves a fit nearer the cameras, so the short fit is never
farther out than the standing fit it replaces; that is nearer the arm only
for cameras near the arm's axis (within SHORT_CAMERA_AXIS_M, the product's
cameras on the base: the hypothesis is not tried with others, which can
read a person near the arm farther from it).  Against the truth it is not
always nearer: a person shorter than 1.10 m is read somewhat beyond where
they stand (a 0.98 m person 4.5 m out, noise-free: 0.15 m beyond, against
2.1 m beyond under the standing prior).  On the line through two cameras
(their baseline) the rays carry no range and the hypothesis cannot be told
from the standing prior: a child there is read as far as before.  In the association
below the hypothesis pays its odds: a blob whose joining makes the cluster
short costs its chi-square rise over the cluster's own fit plus
SHORT_CHI2_PENALTY (else a blob of one person and another's
in the next camera, fitted as a short person where their rays cross, undercut
the right pairs: a ghost near the arm).

Association compares chi-squares under one prior mean: when a blob joining a
cluster changes its mean, the cluster alone is refitted under the joined
cluster's mean for the cost (else the rise is inflated and a person splits).

The tracker refers every detection to its track's own h0, and re-bases a
track whose height is still mostly prior when a detection's capped mean is
under its height estimate (safetyd.tracking); the reported height (the
capsule) is never lowered by the bound.

Association across cameras
--------------------------
Cameras are taken in order; each blob of the next camera either joins an
existing cluster (a person already seen by earlier cameras) or starts one.
The cost of blob j joining cluster i is the rise of the fit's chi-square when
j is added (2 more residuals: a chi-square with 2 degrees of freedom for the
right pairing); pairs above ``ASSOCIATION_GATE_CHI2`` are refused and the rest
are assigned with scipy's linear_sum_assignment.  A ray pointing away from the
person gives a theta residual near pi, so "behind the camera" is refused by
the same gate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from safetyd.camera import FisheyeCamera
from safetyd.config import TrackingConfig
from safetyd.types import Blob, Detection, FloatArray

# chi-square, 2 degrees of freedom, 99.99 %: a blob that fits a cluster worse
# than this is another person.
ASSOCIATION_GATE_CHI2 = 18.4
# Pairs whose first-order chi-square rise exceeds this many gates are not
# even fitted (the linearisation is rough for a one-camera cluster, hence the margin).
PREGATE_FACTOR = 4.0
# The pre-gate's own cost is skipped for pairs whose azimuth residual alone
# bounds the rise above this many pre-gates (the bound is exact, the margin
# covers rounding in an ill-conditioned S: the same pairs are refused).
AZIMUTH_BOUND_MARGIN = 2.0
# Feet nearer the edge of the field of view than this are taken as clipped
# by the lens (the blob's bottom is then the image circle, not the feet).
BOTTOM_CLIP_MARGIN_RAD = math.radians(1.0)
# Speed used to turn a time skew between cameras' blobs into bearing noise.
SKEW_SPEED_MPS = 2.0
GN_ITERATIONS = 12
GN_TOLERANCE_M = 1e-5
MAX_RANGE_M = 30.0
# Width bound (module doc): half widths outside (0, this) give none (a blob around
# the principal point), nor do tops at or beyond this incidence (no height to cap).
MAX_HALF_WIDTH_RAD = math.radians(60.0)
MAX_CAP_INCIDENCE_RAD = math.radians(80.0)
# ... and only cameras whose optical axis is this close to the vertical (the cap's geometry is an
# upright camera's: azimuth spans and heights are measured about the vertical through the lens)
UPRIGHT_TOLERANCE_RAD = math.radians(1.0)
HEIGHT_BOUNDS_M = (0.5, 2.5)
# Short-person hypothesis (module doc): the standing prior must explain the cameras worse by
# more than this (chi-square) before the short one is taken: 2 ln(9), prior odds of 9 to 1 for
# standing; and it is only tried when the standing fit already pulls the height down by this
# many sigma_h (else the short fit cannot win by that margin: it is not computed).
SHORT_CHI2_PENALTY = 2.0 * math.log(9.0)
SHORT_TRY_PULL_SIGMA = 0.5
# ... and only from cameras this close to the arm's base axis (horizontally): for them a fit nearer the
# camera is a fit nearer the arm, for a camera out in the room it need not be
SHORT_CAMERA_AXIS_M = 1.0
SIGMA_FLOOR_INFO = 1e-6     # 1/m^2: at most 1000 m of standard deviation along an unobserved direction


@dataclass(frozen=True)
class LocatedDetection(Detection):
    """A Detection plus the split of its error that a filter needs.

    h0: the height prior's mean (m) used for this detection.
    R_noise: (3, 3) white error covariance of (x, y, h).
    B: (3,) gain of the shared height-prior error b = h0 - h_true:
        (x, y, h)_detected = (x, y, h)_true + B b + white.
    chi2, dof: goodness of the fit (chi2 of the whitened residuals).
    """

    h0: float = 1.75
    R_noise: FloatArray | None = field(default=None, repr=False)
    B: FloatArray | None = field(default=None, repr=False)
    chi2: float = 0.0
    dof: int = 0


@dataclass(frozen=True)
class _Fit:
    q: FloatArray          # (3,) x, y, h
    Sigma: FloatArray      # (3, 3)
    JtWJ: FloatArray       # (3, 3) information from the measurements alone
    chi2: float
    n_meas: int
    h0: float              # the height prior's mean used (``_prior_mean``, or the short-person hypothesis's)
    penalty: float = 0.0   # -2 ln of that mean's prior odds (SHORT_CHI2_PENALTY for the short-person hypothesis)


class Localiser:
    """Blobs of one time step (any cameras) -> Detections on the floor."""

    def __init__(self, cameras: list[FisheyeCamera], cfg: TrackingConfig):
        self.cameras = {c.name: c for c in cameras}
        self.order = [c.name for c in cameras]
        self.cfg = cfg
        self.sigma_theta = math.radians(cfg.bearing_sigma_deg)
        self.sigma_alpha = math.radians(cfg.incidence_sigma_deg)
        self.sigma_h = cfg.height_sigma_m
        self.h0 = cfg.person_height_m
        self.r = cfg.person_radius_m
        self.r_head = cfg.head_radius_m
        self.r_max = cfg.person_max_radius_m
        self.h_short = cfg.short_height_m
        self._R_CB = {c.name: c.X_CB[:3, :3].copy() for c in cameras}
        self._c_B = {c.name: c.position_B for c in cameras}
        self._R_CB_list = {n: R.tolist() for n, R in self._R_CB.items()}
        self._c_B_list = {n: [float(v) for v in c] for n, c in self._c_B.items()}
        self._a_clip = {c.name: c.max_incidence - BOTTOM_CLIP_MARGIN_RAD for c in cameras}
        # the width bound's cameras: optical axis (R_CB's third row, in the base frame) up
        self._upright = {n: float(R[2, 2]) >= math.cos(UPRIGHT_TOLERANCE_RAD) for n, R in self._R_CB.items()}
        # the short-person hypothesis's cameras: on the base, near the arm's axis (module doc)
        self._near_axis = {n: math.hypot(c[0], c[1]) <= SHORT_CAMERA_AXIS_M for n, c in self._c_B_list.items()}

    # ------------------------------------------------------------------
    def locate(self, blobs: list[Blob]) -> list[Detection]:
        """Associate blobs across cameras, then fit each person.

        Blobs of cameras this Localiser does not know are ignored.  When a
        camera brings blobs of several frames, they are taken in rounds: the
        oldest frame of every camera together, then the next, ...  The
        detection's stamp is the mean of its blobs' stamps.
        """
        frames: dict[str, dict[float, list[Blob]]] = {}
        for b in blobs:
            if b.camera in self.cameras and _finite_blob(b):
                frames.setdefault(b.camera, {}).setdefault(b.stamp, []).append(b)
        rounds = max((len(f) for f in frames.values()), default=0)
        out: list[Detection] = []
        for k in range(rounds):
            by_cam = {}
            for name, f in frames.items():
                stamps = sorted(f)
                if k < len(stamps):
                    by_cam[name] = f[stamps[k]]
            out.extend(self._locate_round(by_cam))
        return out

    def _locate_round(self, by_cam: dict[str, list[Blob]]) -> list[Detection]:
        clusters: list[list[Blob]] = []
        fits: list[_Fit] = []
        for name in self.order:
            cam_blobs = sorted(by_cam.get(name, []), key=lambda b: (b.azimuth, b.pattern_id))
            if not cam_blobs:
                continue
            matched: dict[int, int] = {}
            if clusters:
                cost = np.full((len(clusters), len(cam_blobs)), np.inf)
                trial: dict[tuple[int, int], _Fit] = {}
                pregate = PREGATE_FACTOR * ASSOCIATION_GATE_CHI2
                for i, (members, fit) in enumerate(zip(clusters, fits)):
                    q, Sigma = fit.q.tolist(), fit.Sigma.tolist()
                    for j, b in enumerate(cam_blobs):
                        if self._azimuth_bound(q, Sigma, b) > AZIMUTH_BOUND_MARGIN * pregate:
                            continue
                        if self._innovation_chi2(fit, b, Sigma) > pregate:
                            continue
                        f = self._with_short(members + [b], self._fit(members + [b], q_init=fit.q))
                        trial[i, j] = f
                        if f.penalty > fit.penalty:
                            # joining makes the cluster short: the rise over the cluster's own fit plus the
                            # hypothesis's odds (without them one person's blob in one camera and another's in
                            # the next, fitted as a short person where their rays cross, undercut the right
                            # pairs: a ghost near the arm, campaign run c2-0022; against the cluster refitted
                            # under the short mean, its poor fit there paid the odds back)
                            cost[i, j] = f.chi2 + (f.penalty - fit.penalty) - fit.chi2
                        else:
                            # the rise against the cluster's own fit under the same prior (the width bound
                            # can give the joined cluster another prior mean than the cluster's alone)
                            base = fit.chi2 if f.h0 == fit.h0 else self._fit(members, q_init=fit.q, h0=f.h0).chi2
                            cost[i, j] = f.chi2 - base
                big = 1e9
                rows, cols = linear_sum_assignment(np.where(np.isfinite(cost), cost, big))
                for i, j in zip(rows, cols):
                    if cost[i, j] <= ASSOCIATION_GATE_CHI2:
                        matched[j] = i
                        clusters[i] = clusters[i] + [cam_blobs[j]]
                        fits[i] = trial[i, j]
            for j, b in enumerate(cam_blobs):
                if j not in matched:
                    clusters.append([b])
                    fits.append(self._fit([b]))
        return [self._detection(m, f) for m, f in zip(clusters, fits)
                if np.all(np.isfinite(f.Sigma))]

    # ------------------------------------------------------------------
    def _detection(self, members: list[Blob], fit: _Fit) -> LocatedDetection:
        Sigma = fit.Sigma
        # R_noise = Sigma (J^T W J) Sigma ;  B = Sigma e_h / sigma_h^2
        R_noise = Sigma @ fit.JtWJ @ Sigma
        B = Sigma[:, 2] / self.sigma_h**2
        return LocatedDetection(
            stamp=_mean([b.stamp for b in members]),
            xy=fit.q[:2].copy(), cov=0.5 * (Sigma[:2, :2] + Sigma[:2, :2].T),
            cameras=tuple(sorted({b.camera for b in members})),
            height_m=float(fit.q[2]), h0=fit.h0,
            R_noise=0.5 * (R_noise + R_noise.T), B=B,
            chi2=fit.chi2, dof=fit.n_meas - 2,
        )

    def _innovation_chi2(self, fit: _Fit, b: Blob, Sigma: list[list[float]] | None = None) -> float:
        """First-order rise of the chi-square if blob b joined the fit:
        nu^T S^-1 nu with S = J Sigma J^T + I in whitened units (exact for a
        linear model; used as a cheap pre-gate before the full fit).  Scalar
        arithmetic (S is at most 3 x 3 and positive definite: Cholesky);
        Sigma: the fit's as lists, if the caller has them."""
        rows, res, n = self._linearise([b], tuple(fit.q.tolist()), b.stamp, fit.h0)
        S_ = fit.Sigma.tolist() if Sigma is None else Sigma
        (s00, s01, s02), (s10, s11, s12), (s20, s21, s22) = S_
        # u_i = Sigma J_i^T;  S_ij = J_j . u_i + delta_ij
        U = []
        for i in range(n):
            j0, j1, j2 = rows[i]
            U.append((s00 * j0 + s01 * j1 + s02 * j2, s10 * j0 + s11 * j1 + s12 * j2,
                      s20 * j0 + s21 * j1 + s22 * j2))
        L: list[list[float]] = []
        z: list[float] = []
        for i in range(n):
            Li = []
            ji = rows[i]
            for j in range(i + 1):
                u = U[j]
                v = ji[0] * u[0] + ji[1] * u[1] + ji[2] * u[2] + (1.0 if i == j else 0.0)
                Lj = Li if i == j else L[j]
                for k in range(j):
                    v -= Li[k] * Lj[k]
                if i == j:
                    if not v > 0.0:               # not positive definite in floating point: numpy decides
                        J, nu = np.array(rows[:n]), np.array(res[:n])
                        S = J @ fit.Sigma @ J.T + np.eye(n)
                        return float(nu @ np.linalg.solve(S, nu))
                    Li.append(math.sqrt(v))
                else:
                    Li.append(v / L[j][j])
            L.append(Li)
            zi = res[i]
            for k in range(i):
                zi -= Li[k] * z[k]
            z.append(zi / Li[i])
        return math.fsum(v * v for v in z)

    def _azimuth_bound(self, q: list[float], Sigma: list[list[float]], b: Blob) -> float:
        """A lower bound of ``_innovation_chi2(fit, b)`` from the azimuth
        residual alone (q, Sigma: the fit's, as lists): for any unit vector u,
        nu^T S^-1 nu >= (u^T nu)^2 / (u^T S u) (Cauchy-Schwarz), here with u
        the azimuth row: nu_theta^2 / (g Sigma g^T + sigma_theta^2) in
        unwhitened units.  Scalar arithmetic, a few microseconds: a person at
        another azimuth is refused without linearising."""
        R, c = self._R_CB_list[b.camera], self._c_B_list[b.camera]
        R0, R1 = R[0], R[1]
        px, py, pz = q[0] - c[0], q[1] - c[1], q[2] - self.r_head - c[2]
        s0 = R0[0] * px + R0[1] * py + R0[2] * pz
        s1 = R1[0] * px + R1[1] * py + R1[2] * pz
        d = max(s0 * s0 + s1 * s1, 1e-12)
        # g = d theta / d q = (-s1, s0, 0) R_CB / rho^2
        g0, g1, g2 = (-s1 * R0[0] + s0 * R1[0]) / d, (-s1 * R0[1] + s0 * R1[1]) / d, (-s1 * R0[2] + s0 * R1[2]) / d
        (S00, S01, S02), (S10, S11, S12), (S20, S21, S22) = Sigma
        var = self.sigma_theta ** 2 + (g0 * S00 * g0 + g0 * S01 * g1 + g0 * S02 * g2
                                       + g1 * S10 * g0 + g1 * S11 * g1 + g1 * S12 * g2
                                       + g2 * S20 * g0 + g2 * S21 * g1 + g2 * S22 * g2)
        nu = _wrap(b.azimuth - math.atan2(s1, s0))
        return nu * nu / var if var > 0.0 else 0.0

    def _prior_mean(self, members: list[Blob]) -> float:
        """The height prior's mean for a cluster: h0, capped by the width
        bound when every blob of the cluster has one below h0 (the most
        lenient of them; module doc, "Width bound")."""
        h0 = self.h0
        if self.r_max <= 0.0:
            return h0
        r_head = self.r_head
        cap = -math.inf
        for b in members:
            beta, a_top = b.half_width, b.incidence_top
            # (comparisons with NaN are false: a blob without a width gives no bound)
            if b.top_occluded or not (0.0 < beta < MAX_HALF_WIDTH_RAD) or not (0.0 < a_top < MAX_CAP_INCIDENCE_RAD) \
                    or not self._upright[b.camera]:
                return h0
            h_cap = self._c_B_list[b.camera][2] + r_head + _head_height(self.r_max / math.sin(beta), a_top, r_head)
            if h_cap >= h0:
                return h0
            cap = max(cap, h_cap)
        return max(cap, HEIGHT_BOUNDS_M[0]) if members else h0

    def _initial(self, b: Blob, h0: float | None = None) -> FloatArray:
        """Single-camera guess: range from alpha_top and the prior height,
        rho = (h0 - r_h - z_c) tan(alpha_top) + r_h (upright camera)."""
        h0 = self.h0 if h0 is None else h0
        R_BC = self._R_CB[b.camera].T
        c = self._c_B[b.camera]
        d_B = R_BC @ np.array([math.cos(b.azimuth), math.sin(b.azimuth), 0.0])
        n = math.hypot(d_B[0], d_B[1])
        u = d_B[:2] / n if n > 1e-9 else np.array([1.0, 0.0])
        dz = max(h0 - self.r_head - c[2], 0.1)
        alpha = min(max(b.incidence_top, 0.0), math.radians(88.0))
        rho = min(dz * math.tan(alpha) + self.r_head, MAX_RANGE_M)
        return np.array([c[0] + rho * u[0], c[1] + rho * u[1], h0])

    def _fit(self, members: list[Blob], q_init: FloatArray | None = None, h0: float | None = None) -> _Fit:
        """Gauss-Newton over q = (x, y, h) for blobs of one person.

        Returns the solution, its covariance Sigma (3, 3), the measurements'
        information J^T W J (3, 3) and the chi-square of the whitened residuals.
        The iterations accumulate A^T A and A^T e directly (``_normal_sums``).
        h0: the height prior's mean (default ``_prior_mean(members)``).
        """
        h0 = self._prior_mean(members) if h0 is None else h0
        q = (self._initial(members[0], h0) if q_init is None else np.array(q_init, dtype=float))
        t_mean = _mean([b.stamp for b in members])
        plan = self._plan(members, t_mean)
        x, y, h = (float(v) for v in q)
        lo, hi = HEIGHT_BOUNDS_M
        p_h = 1.0 / self.sigma_h                  # the height prior's row (0, 0, 1 / sigma_h)
        for _ in range(GN_ITERATIONS):
            n00, n01, n02, n11, n12, n22, g0, g1, g2 = self._normal_sums(plan, x, y, h)
            # the prior row last, as in _sums (its zero entries add exact zeros)
            n22 += p_h * p_h
            g2 += p_h * ((h0 - h) / self.sigma_h)
            # dq = argmin |A dq - e|^2 = (A^T A)^-1 A^T e.  The prior row fixes h only: with a degenerate
            # bearing (a person right over a camera) x, y can be undetermined: then (and whenever A^T A is
            # ill-conditioned) least squares (minimum-norm step), never an inverse of a singular matrix
            step3 = _cholesky_step(n00, n01, n02, n11, n12, n22, g0, g1, g2)
            if step3 is None:
                rows, res, _n = self._linearise(members, (x, y, h), t_mean, h0)
                step3 = _lstsq_step(rows, res)
            dx, dy, dh = step3
            step = math.sqrt(dx * dx + dy * dy)
            if step > 2.0:                       # trust region: at most 2 m per step
                f = 2.0 / step
                dx, dy, dh = dx * f, dy * f, dh * f
            x, y, h = x + dx, y + dy, min(max(h + dh, lo), hi)
            if math.sqrt(dx * dx + dy * dy + dh * dh) < GN_TOLERANCE_M:
                break
        res: list[float] = []
        n00, n01, n02, n11, n12, n22 = self._normal_sums(plan, x, y, h, res)[:6]
        n_meas = len(res)
        res.append((h0 - h) / self.sigma_h)
        M = np.array([[n00, n01, n02], [n01, n11, n12], [n02, n12, n22]])   # without the prior row
        # Sigma = (A^T A)^-1; a direction the measurements do not fix gets a huge, honest variance
        # (the person's Z_d then covers the cell and the supervisor stops) instead of an exception
        F = SIGMA_FLOOR_INFO
        Sigma = np.linalg.inv(np.array([[n00 + F, n01, n02], [n01, n11 + F, n12],
                                        [n02, n12, (n22 + p_h * p_h) + F]]))
        return _Fit(q=np.array([x, y, h]), Sigma=Sigma, JtWJ=M, chi2=math.fsum(v * v for v in res), n_meas=n_meas,
                    h0=h0)

    def _with_short(self, members: list[Blob], fit: _Fit) -> _Fit:
        """The cluster's fit under the short-person hypothesis when it explains
        the cameras clearly better than ``fit`` (its fit under ``_prior_mean``),
        else ``fit`` (module doc, "Short-person hypothesis")."""
        h_s = self.h_short
        cams = {b.camera for b in members}
        if (0.0 < h_s < fit.h0 and fit.q[2] < fit.h0 - SHORT_TRY_PULL_SIGMA * self.sigma_h
                and len(cams) > 1 and all(self._near_axis[c] for c in cams)):
            short = self._fit(members, fit.q, h_s)
            if short.chi2 + SHORT_CHI2_PENALTY < fit.chi2:
                return replace(short, penalty=SHORT_CHI2_PENALTY)
        return fit

    def _plan(self, members: list[Blob], t_mean: float) -> list[tuple]:
        """Per-blob constants of a fit (camera pose, time skew, which rows it has), once per fit."""
        multi = len(members) > 1
        plan = []
        for b in members:
            R0, R1, R2 = self._R_CB_list[b.camera]
            c0, c1, c2 = self._c_B_list[b.camera]
            a_clip = self._a_clip[b.camera]
            plan.append((R0, R1, R2, c0, c1, c2, SKEW_SPEED_MPS * abs(b.stamp - t_mean), b.azimuth,
                         not (b.top_occluded and multi), b.top_occluded, b.incidence_top,
                         b.incidence_bottom < a_clip, b.incidence_bottom, a_clip))
        return plan

    def _normal_sums(self, plan: list[tuple], qx: float, qy: float, qh: float,
                     res: list[float] | None = None, rows: list | None = None) -> tuple[float, ...]:
        """The measurement model, linearised at q: the six entries of A^T A and
        A^T e (n00, n01, n02, n11, n12, n22, g0, g1, g2) of the blobs' whitened
        rows (azimuth, head top, feet; module doc), the height prior's row left
        to the caller.  ``_edge_incidence`` and ``_top_measurement`` are written
        out (they are the definitions; tests/test_localisation.py checks this
        code against them to the bit).  With ``res`` / ``rows``, the whitened
        residuals / Jacobian rows are appended to them (``_linearise``)."""
        out: list[tuple[float, float, float, float]] = []     # (row, residual) in order
        r, r_head = self.r, self.r_head
        sigma_theta, sigma_alpha = self.sigma_theta, self.sigma_alpha
        r_eff2, rh_eff2 = (1.05 * r) ** 2, (1.05 * r_head) ** 2
        rr, rhrh = r * r, r_head * r_head
        beta_cap = 1.0 / 1.05
        pi, two_pi = math.pi, 2.0 * math.pi
        sqrt, atan2, asin, hypot = math.sqrt, math.atan2, math.asin, math.hypot
        for R0, R1, R2, c0, c1, c2, skew, azimuth, use_top, occluded, a_top, bottom, a_bot, a_clip in plan:
            px, py, pz = qx - c0, qy - c1, qh - r_head - c2
            s0 = R0[0] * px + R0[1] * py + R0[2] * pz
            s1 = R1[0] * px + R1[1] * py + R1[2] * pz
            s2 = R2[0] * px + R2[1] * py + R2[2] * pz
            rho2 = s0 * s0 + s1 * s1
            d = max(rho2, 1e-12)
            rho = sqrt(d)
            n2 = rho2 + s2 * s2
            n = sqrt(n2)
            if skew != 0.0:
                sig_t = hypot(sigma_theta, skew / rho)
                sig_a = hypot(sigma_alpha, skew / max(n, 1e-6))
            else:                                   # hypot(s, 0) == s exactly
                sig_t, sig_a = sigma_theta, sigma_alpha
            # azimuth row
            gx, gy = -s1 / d, s0 / d
            a0 = (gx * R0[0] + gy * R1[0]) / sig_t
            a1 = (gx * R0[1] + gy * R1[1]) / sig_t
            a2 = (gx * R0[2] + gy * R1[2]) / sig_t
            e = ((azimuth - atan2(s1, s0) + pi) % two_pi - pi) / sig_t
            out.append((a0, a1, a2, e))
            if use_top:
                # _edge_incidence(s, r_head, -1)
                beta = asin(min(r_head / n, beta_cap))
                k = rho * n2
                kb = r_head / (n2 * sqrt(max(n2, rh_eff2) - rhrh))
                alpha = atan2(rho, s2) - beta
                h0_, h1_, h2_ = s0 * s2 / k + kb * s0, s1 * s2 / k + kb * s1, -rho / n2 + kb * s2
                sig_top = sig_a if not occluded else hypot(sig_a, a_top / 3.0)
                a0 = (h0_ * R0[0] + h1_ * R1[0] + h2_ * R2[0]) / sig_top
                a1 = (h0_ * R0[1] + h1_ * R1[1] + h2_ * R2[1]) / sig_top
                a2 = (h0_ * R0[2] + h1_ * R1[2] + h2_ * R2[2]) / sig_top
                e = (a_top - alpha) / sig_top
                out.append((a0, a1, a2, e))
            if bottom:
                pz = r - c2
                t0 = R0[0] * px + R0[1] * py + R0[2] * pz
                t1 = R1[0] * px + R1[1] * py + R1[2] * pz
                t2 = R2[0] * px + R2[1] * py + R2[2] * pz
                # _edge_incidence(t, r, +1)
                trho2 = t0 * t0 + t1 * t1
                trho = sqrt(max(trho2, 1e-12))
                tn2 = trho2 + t2 * t2
                ab = atan2(trho, t2) + asin(min(r / sqrt(tn2), beta_cap))
                if ab < a_clip:
                    k = trho * tn2
                    kb = -r / (tn2 * sqrt(max(tn2, r_eff2) - rr))
                    h0_, h1_, h2_ = t0 * t2 / k + kb * t0, t1 * t2 / k + kb * t1, -trho / tn2 + kb * t2
                    a0 = (h0_ * R0[0] + h1_ * R1[0] + h2_ * R2[0]) / sig_a
                    a1 = (h0_ * R0[1] + h1_ * R1[1] + h2_ * R2[1]) / sig_a
                    a2 = 0.0
                    e = (a_bot - ab) / sig_a
                    out.append((a0, a1, a2, e))
        n00 = n01 = n02 = n11 = n12 = n22 = g0 = g1 = g2 = 0.0
        for a0, a1, a2, e in out:                 # row by row, in order (the sums' rounding depends on it)
            n00 += a0 * a0
            n01 += a0 * a1
            n02 += a0 * a2
            n11 += a1 * a1
            n12 += a1 * a2
            n22 += a2 * a2
            g0 += a0 * e
            g1 += a1 * e
            g2 += a2 * e
        if res is not None:
            res.extend(o[3] for o in out)
        if rows is not None:
            rows.extend(o[:3] for o in out)
        return n00, n01, n02, n11, n12, n22, g0, g1, g2

    def _linearise(self, members: list[Blob], q: tuple[float, float, float], t_mean: float,
                   h0: float | None = None) -> tuple[list[tuple[float, float, float]], list[float], int]:
        """Whitened Jacobian A (m+1 rows of 3) and residuals e (m+1) at q, as
        lists; the last row is the height prior (mean h0, default
        ``_prior_mean(members)``).  The rows are the ones
        ``_normal_sums`` accumulates (one implementation of the measurement
        model), for the least-squares fallback and the pre-gate."""
        rows: list[tuple[float, float, float]] = []
        res: list[float] = []
        self._normal_sums(self._plan(members, t_mean), q[0], q[1], q[2], res, rows)
        n_meas = len(res)
        # height prior: (h0 - h) / sigma_h
        rows.append((0.0, 0.0, 1.0 / self.sigma_h))
        h0 = self._prior_mean(members) if h0 is None else h0
        res.append((h0 - q[2]) / self.sigma_h)
        return rows, res, n_meas


# Cholesky pivots below this share of their diagonal (A^T A ill-conditioned) hand the step to lstsq
CHOLESKY_MIN_PIVOT = 1e-8


def _cholesky_step(n00: float, n01: float, n02: float, n11: float, n12: float, n22: float,
                   g0: float, g1: float, g2: float) -> tuple[float, float, float] | None:
    """(A^T A)^-1 A^T e from the six entries of A^T A and A^T e by a 3x3
    Cholesky factorisation in scalar arithmetic; None when a pivot is below
    ``CHOLESKY_MIN_PIVOT`` of its diagonal (then least squares)."""
    if n00 > 0.0:
        l00 = math.sqrt(n00)
        l10, l20 = n01 / l00, n02 / l00
        d11 = n11 - l10 * l10
        if d11 > CHOLESKY_MIN_PIVOT * n11:
            l11 = math.sqrt(d11)
            l21 = (n12 - l20 * l10) / l11
            d22 = n22 - l20 * l20 - l21 * l21
            if d22 > CHOLESKY_MIN_PIVOT * n22:
                l22 = math.sqrt(d22)
                # L z = g, then L^T dq = z
                z0 = g0 / l00
                z1 = (g1 - l10 * z0) / l11
                z2 = (g2 - l20 * z0 - l21 * z1) / l22
                d2 = z2 / l22
                d1 = (z1 - l21 * d2) / l11
                d0 = (z0 - l10 * d1 - l20 * d2) / l00
                return d0, d1, d2
    return None


def _lstsq_step(rows: list[tuple[float, float, float]], res: list[float]) -> tuple[float, float, float]:
    """Minimum-norm least squares argmin |A dq - e| (numpy) for an ill-conditioned A^T A."""
    dq = np.linalg.lstsq(np.array(rows), np.array(res), rcond=None)[0]
    return float(dq[0]), float(dq[1]), float(dq[2])


def _edge_incidence(s0: float, s1: float, s2: float, r: float, sign: float) -> tuple[float, float, float, float]:
    """Incidence of the near (sign=-1) or far (sign=+1) edge of a sphere of
    radius r centred at s (camera frame), and its gradient d alpha / d s:
    (alpha, g0, g1, g2).

        alpha = atan2(rho, s_z) + sign asin(r / n),   rho = |s_xy|, n = |s|
        d atan2 / d s = (s_x s_z / (rho n^2), s_y s_z / (rho n^2), -rho / n^2)
        d asin(r/n) / d s = -r s / (n^2 sqrt(n^2 - r^2))
    """
    rho = math.sqrt(max(s0 * s0 + s1 * s1, 1e-12))
    n2 = s0 * s0 + s1 * s1 + s2 * s2
    n = math.sqrt(n2)
    n_eff2 = max(n2, (1.05 * r) ** 2)
    beta = math.asin(min(r / n, 1.0 / 1.05))
    k = rho * n2
    kb = sign * -r / (n2 * math.sqrt(n_eff2 - r * r))
    return (math.atan2(rho, s2) + sign * beta, s0 * s2 / k + kb * s0, s1 * s2 / k + kb * s1, -rho / n2 + kb * s2)


def _head_height(rho: float, a_top: float, r_head: float) -> float:
    """Height dz of a head's centre above an upright camera, at horizontal
    range rho, whose near edge (a sphere of radius r_head) is seen at
    incidence a_top: phi = a_top + asin(r_head sin(phi) / rho), the centre's
    incidence, by fixed-point iteration (a contraction while r_head is well
    under rho: its derivative is about r_head cos(phi) / rho), then
    dz = rho / tan(phi); 0 when the centre would be at or below the camera."""
    phi = a_top
    if r_head > 0.0:
        k = min(r_head / max(rho, 1e-9), 1.0)
        for _ in range(60):
            nxt = a_top + math.asin(k * math.sin(phi))
            if abs(nxt - phi) < 1e-12:
                phi = nxt
                break
            phi = nxt
    return rho / math.tan(phi) if phi < 0.5 * math.pi else 0.0


def _wrap(a: float) -> float:
    """An angle wrapped to [-pi, pi) (scalar; the sign at exactly pi does not matter here)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _top_measurement(b: Blob, sig_a: float) -> tuple[float, float]:
    """(value, sigma) of a single camera's head-top incidence.  A top the arm
    may hide (``Blob.top_occluded``) is only an upper bound: the true top is
    anywhere in [0, incidence_top], the person anywhere between the camera's
    axis and the range the top suggests.  With other cameras in the fit it is
    left out (``_linearise``): their azimuths and tops fix the range.  Alone,
    it keeps its value (so the person's track keeps its detections; a value
    moved to the interval's middle starts a second track nearer the camera)
    with a spread whose 3 sigma reaches 0, so one frame's Z_d covers every
    nearer range.  Repeated over many frames it does not narrow the track's
    spread around the far end: each frame carries less range than the
    tracker's process noise adds (tests/test_occluded_head.py)."""
    if not b.top_occluded:
        return b.incidence_top, sig_a
    return b.incidence_top, math.hypot(sig_a, b.incidence_top / 3.0)


def _mean(values: list[float]) -> float:
    """np.mean of a short list of floats, to the bit: numpy adds fewer than 8
    values in order from 0 (pairwise summation starts at 8), then divides by the count."""
    n = len(values)
    if n >= 8:
        return float(np.mean(values))
    total = 0.0
    for v in values:
        total += v
    return float(total / n)


def _finite_blob(b: Blob) -> bool:
    return all(math.isfinite(v) for v in (b.azimuth, b.incidence_top, b.incidence_bottom, b.stamp))
