"""How much full speed could any perception buy?  An upper bound of the campaign's full-speed fraction.

    .venv/bin/python bench/availability_bound.py [--n N] [--seed S] [--duration D] [--jobs J] [--zones Z]

Issue 9 asks for a full-speed fraction >= 0.95 over random campaign runs.  SPEC section 6 owes full
speed whenever every person is beyond the *true* warning distance (no track uncertainty, the
configured reaction time) and in no fixed zone, while SPEC section 3 makes the supervisor add the
track uncertainty Z_d and the measured latency to S_p, hold SLOW for the zone file's release
hysteresis and dwell, and slow in warning zones.  This benchmark runs the same generated campaign
runs (``safetyd campaign``'s generator, detections fidelity) through the daemon five times:

1. ``pipeline``: the daemon as it is (the campaign's figure);
2. ``true tracks``: the tracker's output replaced by the simulator's ground truth, every person a
   confirmed track at their true position and velocity, with their true size, Z_d = 0, and no
   unseen-space stand-ins; the pipeline's measured latency still in T_r;
3. ``no latency``: also no measured latency in T_r: a perfect perception that takes no time, the
   upper bound for any perception under the zone file's release rule;
4. ``short dwell``: also ``restart.release_dwell_s`` 0.3 s instead of the zone file's value;
5. ``no hysteresis``: also ``restart.hysteresis_m`` and ``release_dwell_s`` at 0 (SPEC section 3
   asks for a hysteresis and a dwell; their values are the zone file's).

Everything else (the supervisor, the SSM, zones, faults, light steps, resets, the arm, the metric)
is the product's own code.  Besides the fraction it prints the time spent in RUN while full speed was
*not* owed (someone truly within the warning distance or in a zone): the fraction alone would give a
supervisor that never slows 1.000.  It is a measurement, not a product mode: the oracle exists only
in this file.

The last line is ``full-speed fraction: pipeline A, true tracks B, no latency C, short dwell D, no hysteresis E``.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MODES = ("pipeline", "true tracks", "no latency", "short dwell", "no hysteresis")
SHORT_DWELL_S = 0.3


def _oracle_daemon(mode: str):
    """A Daemon subclass whose tracks are the simulator's truth (modes after ``pipeline``)."""
    import numpy as np

    from safetyd.daemon import Daemon
    from safetyd.types import Track, TrackStatus

    class OracleDaemon(Daemon):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            world = self.hw.world

            def truth_tracks(now: float):
                out = []
                for i, p in enumerate(world.ground_truth().people):
                    if not p.in_room:
                        continue
                    rng = math.hypot(float(p.xy[0]), float(p.xy[1]))
                    toward = float(-(p.v @ p.xy) / rng) if rng > 1e-9 else float(np.hypot(*p.v))
                    out.append(Track(id=i + 1, status=TrackStatus.CONFIRMED, stamp=float(now), xy=p.xy.copy(),
                                     v=p.v.copy(), cov=np.zeros((4, 4)), speed_toward_arm=toward, z_d=0.0,
                                     radius_m=p.radius_m, height_m=p.height_m))
                return tuple(out)

            self.tracker.tracks_at = truth_tracks
            if self.unseen_space is not None:
                self.unseen_space.virtual_people = lambda links: ()
            if mode in ("no latency", "short dwell", "no hysteresis"):
                self._latency_hold.add = lambda now, latency: 0.0

    return OracleDaemon


def run_one(mode: str, index: int, file: str) -> tuple[str, int, float, float, dict, float]:
    """One scenario in one mode: (mode, index, owed s, run s, owed-but-lost s by 'STATE reason',
    s in RUN while full speed was not owed)."""
    from safetyd import simulator
    from safetyd.campaign.run import record_of
    from safetyd.scenario import load_scenario
    from safetyd.scoring import _dt, owes_full_speed

    sim = simulator.load()
    loaded = load_scenario(file)
    release = {"short dwell": {"release_dwell_s": SHORT_DWELL_S},
               "no hysteresis": {"hysteresis_m": 0.0, "release_dwell_s": 0.0}}.get(mode)
    if release is not None:
        z = loaded.zones
        loaded.zones = z.model_copy(update={"restart": z.restart.model_copy(update=release)})
    import sim.replay as replay
    original = replay.Daemon
    if mode != "pipeline":
        replay.Daemon = _oracle_daemon(mode)
    try:
        t0 = time.perf_counter()
        res = sim.run_scenario(loaded, keep_cycles=True)
        rec = record_of(index, file, loaded, res, time.perf_counter() - t0)
    finally:
        replay.Daemon = original
    started, unowed_run = False, 0.0
    for i, smp in enumerate(res.samples):
        started = started or smp.state != "STARTUP"
        if started and smp.state == "RUN" and not owes_full_speed(smp):
            unowed_run += _dt(res.samples, i)
    return mode, index, rec.owed_full_speed_s, rec.run_s, rec.owed_lost_s, unowed_run


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--zones", default=str(ROOT / "zones" / "lab.yaml"))
    args = ap.parse_args(argv)

    from rich.progress import Progress

    from safetyd.campaign.folder import write_scenarios

    with tempfile.TemporaryDirectory(prefix="safetyd-bound-") as tmp:
        files = write_scenarios(args.n, args.seed, args.zones, Path(tmp), args.duration, "detections")
        jobs = [(m, i, f) for m in MODES for i, f in enumerate(files)]
        owed = {m: 0.0 for m in MODES}
        run = {m: 0.0 for m in MODES}
        lost: dict[str, dict[str, float]] = {m: {} for m in MODES}
        unowed = {m: 0.0 for m in MODES}
        rows: dict[str, list] = {m: [None] * len(files) for m in MODES}
        t0 = time.perf_counter()
        with Progress() as bar, ProcessPoolExecutor(max_workers=max(1, args.jobs),
                                                    mp_context=multiprocessing.get_context("spawn")) as pool:
            task = bar.add_task("runs", total=len(jobs))
            for fut in as_completed([pool.submit(run_one, *j) for j in jobs]):
                m, i, o, r, l, u = fut.result()
                rows[m][i] = (o, r, l, u)
                bar.advance(task)
        for m in MODES:                         # pooled in run order: the same figures whatever the job count
            for o, r, l, u in rows[m]:
                owed[m] += o
                run[m] += r
                unowed[m] += u
                for k, v in l.items():
                    lost[m][k] = lost[m].get(k, 0.0) + v
        wall = time.perf_counter() - t0

    print(f"{args.n} runs x {args.duration:g} s, seed {args.seed}, {Path(args.zones).name}, detections fidelity; "
          f"{wall:.0f} s on {args.jobs} job(s)")
    print()
    print("| mode | owed full speed (s) | in RUN (s) | full-speed fraction | lost, largest causes (s) "
          "| in RUN while not owed (s) |")
    print("|---|---:|---:|---:|---|---:|")
    frac = {}
    for m in MODES:
        frac[m] = run[m] / owed[m] if owed[m] > 0 else float("nan")
        top = sorted(lost[m].items(), key=lambda kv: -kv[1])[:4]
        causes = "; ".join(f"{k} {v:.1f}" for k, v in top) or "none"
        print(f"| {m} | {owed[m]:.1f} | {run[m]:.1f} | {frac[m]:.4f} | {causes} | {unowed[m]:.2f} |")
    print()
    print("full-speed fraction: " + ", ".join(f"{m} {frac[m]:.3f}" for m in MODES))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
