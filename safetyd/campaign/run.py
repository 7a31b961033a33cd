"""Running a campaign's scenario files, in parallel, into ``RunRecord``s.

Each worker process imports the simulator itself (``safetyd.simulator.load``;
a pybullet DIRECT client is per process) and runs whole scenarios; the parent
only collects records by run index, so nothing downstream depends on the job
count or the order in which runs finish.  Workers are started with the
``spawn`` method: the parent may hold a progress bar's thread and must not be
forked.

A record keeps what the summary and the report need -- the metrics, the time
the arm owed full speed, every time-to-stop, and a diagnosis of each
protective violation and false stop (what the supervisor saw and did at that
moment, and which stage looks wrong) -- not the per-cycle timeline.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

from safetyd.scoring import BLIND_REASONS, MOVING_MPS

TRACK_MATCH_M = 0.5          # a confirmed track within this of a true person "sees" that person
TIMING_KEYS = ("cycle_p50_ms", "cycle_p99_ms")     # wall-clock metrics: kept out of the deterministic summary


@dataclass
class RunRecord:
    """One run of a campaign (JSON-able; ``timing`` is the only part that
    depends on the machine)."""

    index: int
    name: str
    file: str                       # the scenario file, as given to the runner
    seed: int
    duration_s: float
    description: str
    passed: bool
    failed_expectations: list[str]
    metrics: dict                   # SPEC section 6 (without cycle times)
    owed_full_speed_s: float        # time the arm owed full speed (the denominator of full_speed_fraction)
    run_s: float                    # of which in RUN
    owed_lost_s: dict               # owed time spent outside RUN, by "STATE reason"
    stop_times_s: list[float]       # time to stop from each true protective-distance entry while moving
    brake_times_s: list[float] = field(default_factory=list)   # STOP/FAULT decided while moving -> arm at rest
    violations: list[dict] = field(default_factory=list)
    false_stops: list[dict] = field(default_factory=list)
    lost_episodes: list[dict] = field(default_factory=list)     # full speed owed but not in RUN, diagnosed
    transitions: list[dict] = field(default_factory=list)
    timing: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return asdict(self)


# ----------------------------------------------------------------------
# One run
# ----------------------------------------------------------------------
def _nearest_person(s) -> tuple[str | None, tuple[float, float] | None]:
    best, xy = None, None
    for pid, p in s.person_xy.items():
        if xy is None or math.hypot(*p) < math.hypot(*xy):
            best, xy = pid, (float(p[0]), float(p[1]))
    return best, xy


def _nearest_track(tracks_xy: dict, xy) -> tuple[float, tuple[float, float] | None]:
    best, bxy = math.inf, None
    for p in tracks_xy.values():
        d = math.hypot(p[0] - xy[0], p[1] - xy[1])
        if d < best:
            best, bxy = d, (float(p[0]), float(p[1]))
    return best, bxy


def _f(v) -> float | None:
    return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else round(float(v), 4)


def diagnose_violation(samples, cycles, a: int, b: int, s_min_m: float = math.inf) -> dict:
    """What happened in violation episode samples[a..b] (safetyd.scoring.is_violation: the arm
    moving while a person is within S_min, at a sample or between two; or non-finite truth), and
    which stage looks wrong.  An episode that begins between two samples (the sample itself not
    violating; s_min_m = C + Z_r) is diagnosed from the cycle before: its decision was in force
    over those steps."""
    from safetyd.scoring import arm_moving, truth_invalid, violation_separation

    worst = min(range(a, b + 1), key=lambda i: violation_separation(samples[i]))
    first = samples[a]
    between_only = (first.between_min_moving_separation_m < s_min_m
                    and not (arm_moving(first) and first.min_separation_m < s_min_m))
    i0 = a - 1 if between_only and a > 0 else a
    s, c = samples[i0], cycles[i0] if cycles else None
    pid, pxy = _nearest_person(s)
    d_track, txy = _nearest_track(s.tracks_xy, pxy) if pxy else (math.inf, None)
    # when did the supervisor last decide to stop, and was the arm then still fast?
    stop_i = next((i for i in range(a, -1, -1) if samples[i].state not in ("STOP", "FAULT", "STARTUP")), None)
    stop_since = samples[stop_i + 1].t if stop_i is not None and stop_i + 1 <= a else samples[0].t
    held = s.state in ("STOP", "FAULT", "STARTUP")
    bad = next((samples[i] for i in range(a, b + 1) if truth_invalid(samples[i])), None)
    if bad is not None:
        stage = "ground truth"
        why = (f"non-finite truth at t={bad.t:.2f} s (arm speed {bad.arm_speed_mps}, separation "
               f"{bad.min_separation_m}): the simulator's state is broken, nothing shows the arm safe")
    elif held:
        stage = "arm/braking"
        why = (f"supervisor already in {s.state} ({s.reason}) since t={stop_since:.2f} s, "
               f"but the arm still moves at {s.arm_speed_mps:.3f} m/s")
    elif d_track > TRACK_MATCH_M:
        stage = "perception/tracking"
        why = (f"person {pid} at {pxy} has no confirmed track within {TRACK_MATCH_M} m "
               f"(nearest {('%.2f m at %s' % (d_track, txy)) if txy else 'none'}); supervisor in {s.state}")
    elif c is not None and c.separation_m > s.min_separation_m + 0.3:
        stage = "localisation/proximity"
        why = (f"track {d_track:.2f} m from person {pid}, but supervisor separation {c.separation_m:.2f} m "
               f"vs true {s.min_separation_m:.2f} m; supervisor in {s.state}")
    else:
        stage = "ssm/supervisor"
        why = (f"person tracked ({d_track:.2f} m off) and separation estimated {c.separation_m if c else float('nan'):.2f} m "
               f"(true {s.min_separation_m:.2f} m) but the supervisor kept {s.state} at scale {s.speed_scale:.2f}")
    if between_only:
        why = f"between the samples at t={s.t:.2f} s and t={first.t:.2f} s (true {first.between_min_moving_separation_m:.3f} m): {why}"
    return {"t": round(s.t, 4), "t_end": round(samples[b].t, 4), "min_separation_m": _f(violation_separation(samples[worst])),
            "between_cycles": bool(between_only),
            "arm_speed_mps": _f(max(samples[i].arm_speed_mps for i in range(a, b + 1))), "state": s.state,
            "reason": s.reason, "person": pid, "person_xy": pxy, "nearest_track_m": _f(d_track),
            "supervisor_separation_m": _f(c.separation_m if c else None),
            "supervisor_protective_m": _f(c.protective_distance_m if c else None), "stage": stage, "why": why}


def _ghosts(s, c) -> list[dict]:
    """The supervisor's tracks (tentative ones too: it acts on them) with no
    true person within TRACK_MATCH_M."""
    out = []
    for t in (c.tracks if c is not None else ()):
        d = min((math.hypot(t.xy[0] - p[0], t.xy[1] - p[1]) for p in s.person_xy.values()), default=math.inf)
        if d > TRACK_MATCH_M:
            out.append({"track": int(t.id), "status": t.status.value, "xy": [_f(t.xy[0]), _f(t.xy[1])],
                        "z_d_m": _f(t.z_d), "nearest_person_m": _f(d)})
    return out


def diagnose_false_stop(samples, cycles, a: int) -> dict:
    """A STOP begun at samples[a] with every true person beyond the warning
    distance: what the supervisor believed."""
    s, c = samples[a], cycles[a] if cycles else None
    ghosts = _ghosts(s, c)
    if ghosts:
        kinds = sorted({g["status"] for g in ghosts})
        stage = "tracking" if "tentative" not in kinds else "perception/tracking (tentative track acted on)"
        far = [g for g in ghosts if g["nearest_person_m"] is None or g["nearest_person_m"] > 2.0]
        why = (f"{s.reason}: track(s) where nobody is ({', '.join(kinds)}): {ghosts}"
               + ("; during an injected fault or light step" if s.recent_disturbance else "")
               + ("; nobody in the room" if not s.person_xy else ""))
        if far and all(g["status"] == "coasting" for g in ghosts):
            stage = "tracking (coasting track never deleted)"
    elif c is not None:
        stage = "ssm/proximity"
        why = (f"supervisor separation {c.separation_m:.2f} m <= its S_p {c.protective_distance_m:.2f} m, "
               f"true separation {s.min_separation_m:.2f} m > true warning distance {s.warning_distance_m:.2f} m")
    else:
        stage, why = "supervisor", f"STOP for {s.reason}"
    return {"t": round(s.t, 4), "reason": s.reason, "true_separation_m": _f(s.min_separation_m),
            "true_warning_m": _f(s.warning_distance_m), "supervisor_separation_m": _f(c.separation_m if c else None),
            "supervisor_protective_m": _f(c.protective_distance_m if c else None),
            "recent_disturbance": bool(s.recent_disturbance),
            "people": {k: [_f(v[0]), _f(v[1])] for k, v in s.person_xy.items()},
            "ghost_tracks": ghosts, "stage": stage, "why": why}


def diagnose_lost(samples, cycles, a: int, b: int) -> dict:
    """Full speed owed (``safetyd.scoring.owes_full_speed``: nobody truly within the warning
    distance or in a fixed zone, no recent fault or light step) but not in RUN over samples[a..b]: why."""
    s, c = samples[a], cycles[a] if cycles else None
    ghosts = _ghosts(s, c)
    if s.state == "FAULT":
        stage, why = "fault latch", f"FAULT ({s.reason}) still latched 2 s after the fault ended (reset refused or late)"
    elif ghosts:                 # first: a track where nobody is can also be what reaches a warning zone
        stage, why = "tracking", f"{s.state} {s.reason} held by track(s) where nobody is: {ghosts}"
    elif s.reason == "warning_zone":
        stage, why = "warning zone", ("SLOW for a warning zone nobody is truly in: a person's track reaches into it "
                                      "(its Z_d or position error), or the zone's release hysteresis and dwell hold it")
    elif c is not None and s.state in ("SLOW", "STOP"):
        thr, what = (c.warning_distance_m, "warning distance") if s.state == "SLOW" else \
            (c.protective_distance_m, "protective distance")
        z_d = max((t.z_d for t in c.tracks), default=0.0)
        numbers = (f"supervisor separation {c.separation_m:.2f} m vs its {what} {thr:.2f} m (largest Z_d {z_d:.2f} m); "
                   f"true separation {s.min_separation_m:.2f} m vs true warning distance {s.warning_distance_m:.2f} m")
        if c.separation_m <= thr:
            stage = "ssm margin"
            why = f"{s.state}: inside the supervisor's own {what} (Z_d, measured latency), outside the true one: {numbers}"
        else:
            stage = "release hysteresis/dwell"
            why = f"{s.state}: past the entry threshold, waiting out restart.hysteresis_m and release_dwell_s: {numbers}"
    else:
        stage, why = "supervisor", f"{s.state} {s.reason}"
    return {"t": round(s.t, 4), "duration_s": round(samples[b].t - s.t + _dt_of(samples), 4), "state": s.state,
            "reason": s.reason, "ghost_tracks": ghosts, "stage": stage, "why": why}


def _dt_of(samples) -> float:
    return samples[1].t - samples[0].t if len(samples) > 1 else 0.0


def record_of(index: int, file: str, loaded, res, wall_s: float) -> RunRecord:
    """Turn a ReplayResult (with samples and cycles) into a RunRecord."""
    from safetyd.scoring import _dt, _episodes, arm_moving, owes_full_speed, violation_episodes
    from safetyd.scoring import stop_times as scoring_stop_times

    samples, cycles = res.samples, res.cycles
    cfg = loaded.zones
    s_min = cfg.ssm.intrusion_distance_m + cfg.robot.position_uncertainty_m
    # full speed owed, as in safetyd.scoring.score
    owed = run = 0.0
    lost: dict[str, float] = {}        # owed time not in RUN, by "STATE reason"
    started = False
    for i, s in enumerate(samples):
        started = started or s.state != "STARTUP"
        if not started or s.state == "STARTUP":
            continue
        if owes_full_speed(s):
            dt = _dt(samples, i)
            owed += dt
            if s.state == "RUN":
                run += dt
            else:
                key = f"{s.state} {s.reason}"
                lost[key] = lost.get(key, 0.0) + dt
    def owed_not_run(s) -> bool:
        return s.state not in ("RUN", "STARTUP") and owes_full_speed(s)
    first = next((i for i, s in enumerate(samples) if s.state != "STARTUP"), len(samples))
    lost_episodes = [diagnose_lost(samples, cycles, a + first, b + first)
                     for a, b in _episodes(samples[first:], owed_not_run)]
    stop_times = [round(t, 4) for t in scoring_stop_times(samples)]
    brake_times = []           # from each STOP/FAULT decision taken while the arm moved to the arm at rest
    for a, _ in _episodes(samples, lambda s: s.state in ("STOP", "FAULT")):
        if a > 0 and arm_moving(samples[a - 1]):
            rest = next((s.t for s in samples[a:] if s.arm_speed_mps <= MOVING_MPS), samples[-1].t)
            brake_times.append(round(rest - samples[a].t, 4))
    # the same episodes as result.json's protective_violations (a review found those found between
    # two cycles counted there and missing here)
    violations = [diagnose_violation(samples, cycles, a, b, s_min) for a, b in violation_episodes(samples, s_min)]
    false_stops = [diagnose_false_stop(samples, cycles, a) for a, _ in _episodes(samples, lambda s: s.state == "STOP")
                   if samples[a].reason not in BLIND_REASONS and samples[a].min_separation_m > samples[a].warning_distance_m]
    metrics = {k: v for k, v in res.metrics.items() if k not in TIMING_KEYS}
    sc = loaded.scenario
    return RunRecord(
        index=index, name=sc.name, file=file, seed=int(res.seed), duration_s=float(sc.duration_s),
        description=sc.description, passed=bool(res.passed),
        failed_expectations=[e["expect"] for e in res.expectations if not e["passed"]],
        metrics=metrics, owed_full_speed_s=round(owed, 6), run_s=round(run, 6),
        owed_lost_s={k: round(v, 6) for k, v in sorted(lost.items())}, stop_times_s=stop_times,
        brake_times_s=brake_times,
        violations=violations, false_stops=false_stops, lost_episodes=lost_episodes, transitions=res.transitions,
        timing={"wall_s": round(wall_s, 3), **{k: res.metrics.get(k) for k in TIMING_KEYS}})


_SIM = None


PARENT_POLL_S = 1.0           # a worker checks this often that the campaign that started it is still there


def _exit_with_parent(parent: int, poll_s: float = PARENT_POLL_S) -> None:
    """In a worker: end this process once the campaign process that started
    it is gone (killed, or ended by a signal without shutting its pool down),
    instead of finishing its run, and taking the next, for nobody: a pixel
    run takes minutes, and orphans kept both cores busy for 20 min."""
    import threading

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="campaign-parent-watch", daemon=True).start()


def _init_worker(parent: int | None = None) -> None:
    global _SIM
    from safetyd import simulator
    if parent is not None:
        _exit_with_parent(parent)
    _SIM = simulator.load()


def run_one(index: int, file: str, events_dir: str | None = None) -> RunRecord:
    """Run one scenario file exactly as ``safetyd replay`` would (its own
    seed and fidelity) and return its record; the events go to
    ``events_dir/<name>.events.jsonl`` when given."""
    from safetyd.scenario import load_scenario

    if _SIM is None:
        _init_worker()
    loaded = load_scenario(file)
    events = None
    if events_dir is not None:
        Path(events_dir).mkdir(parents=True, exist_ok=True)
        events = Path(events_dir) / f"{loaded.scenario.name}.events.jsonl"
    t0 = time.perf_counter()
    res = _SIM.run_scenario(loaded, events_path=events, keep_cycles=True)
    return record_of(index, file, loaded, res, time.perf_counter() - t0)


def run_campaign(files: list[str], jobs: int | None = None, events_dir: str | None = None,
                 progress=None) -> list[RunRecord]:
    """Run every file (index = position in ``files``) over ``jobs`` worker
    processes (default: the machine's cores).  progress: optional
    callable(done, total, record) after each run.  Returns the records in
    index order."""
    jobs = max(1, int(jobs or os.cpu_count() or 1))
    records: list[RunRecord | None] = [None] * len(files)
    if jobs == 1 or len(files) <= 1:
        for i, f in enumerate(files):
            records[i] = run_one(i, f, events_dir)
            if progress is not None:
                progress(i + 1, len(files), records[i])
        return records  # type: ignore[return-value]
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(jobs, len(files)), mp_context=ctx, initializer=_init_worker,
                             initargs=(os.getpid(),)) as pool:
        futures = {pool.submit(run_one, i, f, events_dir): i for i, f in enumerate(files)}
        done = 0
        for fut in as_completed(futures):
            i = futures[fut]
            records[i] = fut.result()
            done += 1
            if progress is not None:
                progress(done, len(files), records[i])
    return records  # type: ignore[return-value]
