"""Real-time factor of scenario replay at each fidelity (a benchmark, not a test).

    ./dev bench replay [--scenario scenarios/approach-front.yaml]

Runs the same 20 s two-camera scenario at ``detections`` and at ``pixels``
fidelity in this process and prints simulated seconds per wall second (the
best of ``--repeat`` runs), and per CPU second of this process (the best
run's CPU time: less sensitive to other work on the machine).
Goals (issue 6): detections >= 50x, pixels (2 cameras, 640x480, 15 fps) >= 1x.
The last line is ``real-time factor: detections D pixels P`` (wall time).
"""

from __future__ import annotations

import argparse
import time

import cv2

from safetyd.scenario import load_scenario
from sim.replay import run_scenario


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="scenarios/approach-front.yaml")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    ls = load_scenario(args.scenario)
    run_scenario(ls, fidelity="detections", keep_cycles=False)       # warm up imports and caches
    out = {}
    for fid in ("detections", "pixels"):
        best = best_cpu = None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            cpu0 = time.process_time()
            res = run_scenario(ls, fidelity=fid, keep_cycles=False)
            wall = time.perf_counter() - t0
            cpu = time.process_time() - cpu0
            best = wall if best is None else min(best, wall)
            best_cpu = cpu if best_cpu is None else min(best_cpu, cpu)
        rtf = ls.scenario.duration_s / best
        out[fid] = rtf
        print(f"{fid:10s}: {ls.scenario.duration_s:.0f} s simulated in {best:.2f} s wall ({best_cpu:.2f} s CPU): "
              f"{rtf:.2f}x real time ({ls.scenario.duration_s / best_cpu:.2f}x per CPU second); "
              f"cycle p50 {res.metrics['cycle_p50_ms']:.2f} ms, p99 {res.metrics['cycle_p99_ms']:.2f} ms; "
              f"passed {res.passed}")
    print(f"real-time factor: detections {out['detections']:.2f} pixels {out['pixels']:.2f}")


if __name__ == "__main__":
    main()
