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
    arm_speed_mps: float                  # true: fastest point of any arm link
    protective_distance_m: float          # true S_p at the arm's current speed (no track uncertainty)
    warning_distance_m: float             # true S_p at full speed + warning margin
    recent_disturbance: bool              # a fault or light step injected in the last 2 s
    compute_s: float = 0.0
    in_zone: bool = False                 # a true person is inside a fixed warning or protective zone
    person_xy: dict = field(default_factory=dict)    # id -> (2,) true floor positions of people in the room
    tracks_xy: dict = field(default_factory=dict)    # track id -> (2,) confirmed tracks
    nearest_person_azimuth: float | None = None      # true azimuth of the nearest person from the base axis
    arm_azimuth: float | None = None                 # azimuth the arm's tool points to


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


def _dt(samples: list[TruthSample], i: int) -> float:
    if len(samples) < 2:
        return 0.0
    j = min(i + 1, len(samples) - 1)
    return samples[j].t - samples[j - 1].t


def tracking_metrics(samples: list[TruthSample]) -> dict:
    """Recall, identity switches and position RMSE with motmetrics, on
    position distances (its IoU helper is not used).  Cycles in STARTUP
    (background models still being built) are not scored."""
    import motmetrics as mm

    acc = mm.MOTAccumulator(auto_id=True)
    any_obj = False
    oid: dict = {}            # motmetrics wants numeric ids
    for s in samples:
        if s.state == "STARTUP":
            continue
        objs = [k for k, p in s.person_xy.items() if math.hypot(p[0], p[1]) <= TRACK_RANGE_M]
        hyps = list(s.tracks_xy)
        if not objs and not hyps:
            continue
        any_obj = any_obj or bool(objs)
        o = np.array([s.person_xy[k] for k in objs], float).reshape(-1, 2)
        h = np.array([s.tracks_xy[k] for k in hyps], float).reshape(-1, 2)
        d = mm.distances.norm2squared_matrix(o, h, max_d2=TRACK_MATCH_M ** 2)
        acc.update([oid.setdefault(k, len(oid)) for k in objs], [int(k) for k in hyps], d)
    if not any_obj:
        return {"track_recall": None, "id_switches": 0, "position_rmse_m": None}
    ev = acc.mot_events
    matches = ev[ev["Type"].isin(["MATCH", "SWITCH"])]
    n_obj = int((ev["OId"].notna() & ev["Type"].isin(["MATCH", "SWITCH", "MISS"])).sum())
    recall = len(matches) / n_obj if n_obj else None
    rmse = float(np.sqrt(matches["D"].astype(float).mean())) if len(matches) else None
    return {"track_recall": recall, "id_switches": int((ev["Type"] == "SWITCH").sum()), "position_rmse_m": rmse}


def score(samples: list[TruthSample], s_min_m: float) -> dict:
    """Every metric of SPEC section 6.  s_min_m = C + Z_r."""
    if not samples:
        return {}
    moving = [s for s in samples if s.arm_speed_mps > MOVING_MPS]
    m: dict = {}
    m["min_separation_m"] = min(s.min_separation_m for s in samples)
    m["min_separation_while_moving_m"] = min((s.min_separation_m for s in moving), default=math.inf)
    # protective violations: moving while closer than S_min
    m["protective_violations"] = len(_episodes(samples, lambda s: s.arm_speed_mps > MOVING_MPS and s.min_separation_m < s_min_m))
    # time to stop from each true protective-distance entry
    worst = 0.0
    entries = _episodes(samples, lambda s: s.min_separation_m <= s.protective_distance_m)
    for a, _ in entries:
        if samples[a].arm_speed_mps <= MOVING_MPS:
            continue
        stop_t = next((s.t for s in samples[a:] if s.arm_speed_mps <= MOVING_MPS), samples[-1].t)
        worst = max(worst, stop_t - samples[a].t)
    m["max_time_to_stop_s"] = worst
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
        # owed: nobody within the warning distance, nobody in a fixed zone (SPEC section 3 requires SLOW
        # or STOP there), no fault or light step in the last 2 s
        if s.min_separation_m > s.warning_distance_m and not s.recent_disturbance and not s.in_zone:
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
    """Surface distance between two capsules; 0 when they touch or overlap."""
    return max(0.0, segment_distance(a0, a1, b0, b1) - ra - rb)
