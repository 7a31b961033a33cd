"""Metrics of a replayed run against the simulator's ground truth (SPEC section 6).

The replay harness records one ``TruthSample`` per supervisor cycle (what the
daemon decided and what was really there); ``score`` turns the timeline into
the metrics of SPEC section 6.  Pure functions: no simulator needed, so every
metric is unit-tested on hand-made timelines.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# STOP reasons that are the perception not seeing, not the supervisor acting on a person: all of the
# perception blind, or a place next to the arm no ready camera sees (safetyd.unseen_space)
BLIND_REASONS = ("blind_perception", "unseen_space")

MOVING_MPS = 0.01          # "moves faster than 0.01 m/s" (SPEC section 6)
RECENT_EVENT_S = 2.0       # full_speed_fraction ignores 2 s after an injected fault or light step
TRACK_MATCH_M = 0.5        # a track within this of a true person counts as that person
TRACK_RANGE_M = 5.0        # people scored for tracking when within this of the arm's base axis


@dataclass(frozen=True)
class TruthSample:
    t: float
    state: str
    reason: str
    speed_scale: float
    min_separation_m: float               # true: smallest person-link distance (inf when nobody)
    arm_speed_mps: float                  # true: fastest surface point of any arm link (upper bound: sim.ground_truth)
    protective_distance_m: float          # true S_p at the arm's current speed (no track uncertainty)
    warning_distance_m: float             # true S_p at full speed + warning margin
    recent_disturbance: bool              # a fault or light step injected in the last 2 s
    compute_s: float = 0.0
    in_zone: bool = False                 # a true person is inside a fixed warning or protective zone
    person_xy: dict = field(default_factory=dict)    # id -> (2,) true floor positions of people in the room
    tracks_xy: dict = field(default_factory=dict)    # track id -> (2,) confirmed tracks
    nearest_person_azimuth: float | None = None      # true azimuth of the nearest person from the base axis
    arm_azimuth: float | None = None                 # azimuth the arm's tool points to
    # between the previous sample and this one, at the simulator's own steps, wherever the true
    # separation could have come within S_min (inf: it could not, or nobody): the smallest separation,
    # and the smallest while the arm moved faster than MOVING_MPS
    between_min_separation_m: float = math.inf
    between_min_moving_separation_m: float = math.inf


def _episodes(samples: list[TruthSample], pred) -> list[tuple[int, int]]:
    """[(first index, last index)] of maximal runs where pred(sample) holds."""
    out, start = [], None
    for i, s in enumerate(samples):
        if pred(s):
            start = i if start is None else start
        elif start is not None:
            out.append((start, i - 1))
            start = None
    if start is not None:
        out.append((start, len(samples) - 1))
    return out


def arm_moving(s: TruthSample) -> bool:
    """The arm moves faster than MOVING_MPS at this sample; a NaN speed is not "at rest"."""
    return not s.arm_speed_mps <= MOVING_MPS


def truth_invalid(s: TruthSample) -> bool:
    """The truth at this sample cannot show the arm safe: a NaN or infinite arm speed, or a NaN
    separation at the sample or between it and the previous one (inf separation is legitimate:
    nobody in the room).  Counted as a protective violation (``is_violation``)."""
    return (not math.isfinite(s.arm_speed_mps) or math.isnan(s.min_separation_m)
            or math.isnan(s.between_min_separation_m) or math.isnan(s.between_min_moving_separation_m))


def _sep(d: float) -> float:
    """A separation for the minima: NaN (unknown) taken as 0.0 (touching), so that no minimum
    depends on where in the timeline a NaN sits, and none reads as "far"."""
    return 0.0 if d != d else d


def is_violation(s: TruthSample, s_min_m: float) -> bool:
    """The one test of a protective violation at a sample (``score`` and the campaign's diagnosis):
    the arm moving while the true separation is below S_min at the sample, or at a simulator step
    between the previous sample and this one, or truth that cannot show it safe (``truth_invalid``)."""
    return ((arm_moving(s) and s.min_separation_m < s_min_m) or s.between_min_moving_separation_m < s_min_m
            or truth_invalid(s))


def violation_separation(s: TruthSample) -> float:
    """The smallest true separation while moving that this sample stands for: at the sample (if the
    arm moves then) or between it and the previous one; NaN as 0.0 (``_sep``)."""
    at = _sep(s.min_separation_m) if arm_moving(s) else math.inf
    return min(at, _sep(s.between_min_moving_separation_m))


def stop_times(samples: list[TruthSample]) -> list[float]:
    """Time to stop (s) from each true protective-distance entry while moving: each start of "the arm
    moves (> MOVING_MPS) with someone within the true S_p", whether the person came in or the arm
    started moving with them already there (a review found the second never measured), to the first
    sample with the arm at rest (the run's end if it never stops: then a lower bound)."""
    out = []
    for a, _ in _episodes(samples, lambda s: arm_moving(s) and _sep(s.min_separation_m) <= s.protective_distance_m):
        stop_t = next((s.t for s in samples[a:] if s.arm_speed_mps <= MOVING_MPS), samples[-1].t)
        out.append(stop_t - samples[a].t)
    return out


def owes_full_speed(s: TruthSample) -> bool:
    """Is full speed owed at this sample (after STARTUP)?  Nobody truly within the warning distance,
    nobody truly in a fixed zone (SPEC section 3 requires SLOW or STOP there), no fault or light
    step injected in the last 2 s.  The one definition: result.json's ``full_speed_fraction`` and
    the campaign's pooled figure and lost-time causes all use it."""
    return s.min_separation_m > s.warning_distance_m and not s.recent_disturbance and not s.in_zone


def _dt(samples: list[TruthSample], i: int) -> float:
    if len(samples) < 2:
        return 0.0
    j = min(i + 1, len(samples) - 1)
    return samples[j].t - samples[j - 1].t


def tracking_metrics(samples: list[TruthSample]) -> dict:
    """Recall, identity switches and position RMSE: the CLEAR-MOT events of
    motmetrics' ``MOTAccumulator`` (one frame per sample, squared position
    distances, pairs farther than TRACK_MATCH_M not allowed), computed here
    without its per-frame DataFrame bookkeeping.  Cycles in STARTUP
    (background models still being built) are not scored.

    Per frame, as ``MOTAccumulator.update``: every true person still allowed
    to pair with the track it was last matched to keeps it (MATCH); the rest
    are assigned by motmetrics' own ``linear_sum_assignment`` (a pair counts
    as SWITCH when the person was last matched to another track); the
    people left over are MISSes.  tests/test_scoring.py checks the figures
    against motmetrics itself."""
    d2_max = TRACK_MATCH_M ** 2
    any_obj = False
    oid: dict = {}            # person id -> index (motmetrics wanted numeric ids; kept for the same order)
    last: dict = {}           # person index -> track id it was last matched to (MOTAccumulator.m)
    match_d: list[float] = [] # squared distance of every MATCH and SWITCH, in event order
    n_obj = n_switch = 0
    for s in samples:
        if s.state == "STARTUP":
            continue
        objs = [k for k, p in s.person_xy.items() if math.hypot(p[0], p[1]) <= TRACK_RANGE_M]
        hyps = list(s.tracks_xy)
        if not objs and not hyps:
            continue
        any_obj = any_obj or bool(objs)
        n_obj += len(objs)
        if not objs or not hyps:
            continue          # all MISS (counted above) or all false positives
        oids = [oid.setdefault(k, len(oid)) for k in objs]
        hids = [int(k) for k in hyps]
        # squared distances as motmetrics.distances.norm2squared_matrix: dx^2 + dy^2, None beyond the gate
        ox = [(float(s.person_xy[k][0]), float(s.person_xy[k][1])) for k in objs]
        hx = [(float(s.tracks_xy[k][0]), float(s.tracks_xy[k][1])) for k in hyps]
        D = []
        for x, y in ox:
            row = []
            for u, v in hx:
                dx, dy = x - u, y - v
                d = dx * dx + dy * dy
                row.append(d if d <= d2_max else None)
            D.append(row)
        o_done = [False] * len(oids)
        h_done = [False] * len(hids)
        # 1. carry forward the previous pairings that are still allowed
        for i, o in enumerate(oids):
            if o not in last:
                continue
            j = next((j for j, h in enumerate(hids) if not h_done[j] and h == last[o]), None)
            if j is not None and D[i][j] is not None:
                o_done[i] = h_done[j] = True
                match_d.append(D[i][j])
        # 2. the rest: minimum-cost assignment over the allowed pairs
        free = [(i, j) for i in range(len(oids)) if not o_done[i]
                for j in range(len(hids)) if not h_done[j] and D[i][j] is not None]
        if len(free) == 1:
            pairs = free              # one allowed pair: every optimal assignment takes it
        elif free:
            pairs = _assign(D, o_done, h_done)
        else:
            pairs = []
        for i, j in pairs:
            o, h = oids[i], hids[j]
            if o in last and last[o] != h:
                n_switch += 1
            match_d.append(D[i][j])
            last[o] = h
    if not any_obj:
        return {"track_recall": None, "id_switches": 0, "position_rmse_m": None}
    recall = len(match_d) / n_obj if n_obj else None
    # the mean as pandas takes it (numpy's pairwise sum over the events in order)
    rmse = float(np.sqrt(np.array(match_d, dtype=float).sum() / len(match_d))) if match_d else None
    return {"track_recall": recall, "id_switches": n_switch, "position_rmse_m": rmse}


def _assign(D: list, o_done: list, h_done: list) -> list[tuple[int, int]]:
    """[(row, column)] of motmetrics' linear_sum_assignment on the distance
    matrix with the taken rows and columns and the disallowed pairs as NaN
    (exactly its call in MOTAccumulator.update), allowed pairs only, in its order."""
    from motmetrics.lap import linear_sum_assignment

    C = np.array([[np.nan if (o_done[i] or h_done[j] or d is None) else d for j, d in enumerate(row)]
                  for i, row in enumerate(D)], dtype=float)
    rids, cids = linear_sum_assignment(C)
    return [(int(i), int(j)) for i, j in zip(rids, cids) if np.isfinite(C[i, j])]


def violation_episodes(samples: list[TruthSample], s_min_m: float) -> list[tuple[int, int]]:
    """[(first, last)] sample indices of each protective-violation episode (``is_violation``)."""
    return _episodes(samples, lambda s: is_violation(s, s_min_m))


def score(samples: list[TruthSample], s_min_m: float) -> dict:
    """Every metric of SPEC section 6.  s_min_m = C + Z_r."""
    if not samples:
        return {}
    moving = [s for s in samples if arm_moving(s)]
    m: dict = {}
    # the cycle's samples, and between them the simulator's steps wherever S_min was within reach
    # (a NaN separation as 0.0: _sep)
    m["min_separation_m"] = min(min(_sep(s.min_separation_m), _sep(s.between_min_separation_m)) for s in samples)
    m["min_separation_while_moving_m"] = min(min((_sep(s.min_separation_m) for s in moving), default=math.inf),
                                             min(_sep(s.between_min_moving_separation_m) for s in samples))
    # protective violations: moving while closer than S_min, at a sample or between two, or truth
    # that cannot show the arm safe (NaN / inf): is_violation
    m["protective_violations"] = len(violation_episodes(samples, s_min_m))
    m["max_time_to_stop_s"] = max(stop_times(samples), default=0.0)
    # stop episodes and their causes
    stops = _episodes(samples, lambda s: s.state == "STOP")
    blind = [(a, b) for a, b in stops if samples[a].reason in BLIND_REASONS]
    m["stop_episodes"] = len(stops)
    m["false_stops"] = sum(1 for a, b in stops if samples[a].reason not in BLIND_REASONS
                           and samples[a].min_separation_m > samples[a].warning_distance_m)
    m["blind_stops"] = len(blind)
    m["blind_stop_time_s"] = sum(sum(_dt(samples, i) for i in range(a, b + 1)) for a, b in blind)
    m["fault_stops"] = len(_episodes(samples, lambda s: s.state == "FAULT"))
    m["slow_time_s"] = sum(_dt(samples, i) for i, s in enumerate(samples) if s.state == "SLOW")
    # full speed fraction over the time it is owed
    owed = run = 0.0
    started = False
    for i, s in enumerate(samples):
        started = started or s.state != "STARTUP"
        if not started or s.state == "STARTUP":
            continue
        if owes_full_speed(s):
            dt = _dt(samples, i)
            owed += dt
            run += dt if s.state == "RUN" else 0.0
    m["full_speed_fraction"] = run / owed if owed > 0 else None
    # reorient error at the end of each REORIENT episode
    reo = _episodes(samples, lambda s: s.state == "REORIENT")
    m["reorient_episodes"] = len(reo)
    errs = []
    for a, b in reo:
        s = samples[b]
        if s.nearest_person_azimuth is not None and s.arm_azimuth is not None:
            d = math.remainder(s.arm_azimuth - s.nearest_person_azimuth, 2 * math.pi)
            errs.append(abs(math.degrees(d)))
    m["reorient_error_deg"] = max(errs) if errs else None
    m.update(tracking_metrics(samples))
    c = np.array([s.compute_s for s in samples]) * 1e3
    m["cycle_p50_ms"] = float(np.percentile(c, 50))
    m["cycle_p99_ms"] = float(np.percentile(c, 99))
    return {k: (None if isinstance(v, float) and math.isinf(v) else v) for k, v in m.items()}


def segment_distance(p0, p1, q0, q1) -> float:
    """Smallest distance between segments p0-p1 and q0-q1 (3-D), in closed
    form (Ericson, Real-Time Collision Detection, 5.1.9).  Independent of
    FCL on purpose: the ground truth must not share code with the
    proximity stage it scores."""
    p0, p1, q0, q1 = (np.asarray(v, float) for v in (p0, p1, q0, q1))
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    eps = 1e-12
    if a <= eps and e <= eps:
        return float(np.linalg.norm(r))
    if a <= eps:
        s, t = 0.0, min(max(f / e, 0.0), 1.0)
    else:
        c = d1 @ r
        if e <= eps:
            t, s = 0.0, min(max(-c / a, 0.0), 1.0)
        else:
            b = d1 @ d2
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > eps else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t, s = 0.0, min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t, s = 1.0, min(max((b - c) / a, 0.0), 1.0)
    return float(np.linalg.norm((p0 + d1 * s) - (q0 + d2 * t)))


def capsule_distance(a0, a1, ra: float, b0, b1, rb: float) -> float:
    """Surface distance between two capsules; 0 when they touch or overlap; NaN for NaN input."""
    d = segment_distance(a0, a1, b0, b1) - ra - rb
    return d if d != d else max(0.0, d)
