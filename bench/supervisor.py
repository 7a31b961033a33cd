"""Benchmark: one supervisor cycle -- FCL for 13 links x 10 people, SSM, state machine.

Runs ``Supervisor.step`` on a fixed, seeded scene (the PA10's 12 capsules: 7 links and
the mark's 5 balls, plus a gripper capsule; 10 people at 1.8-4.2 m from the base, one
inside the warning distance) with the time advancing 1/30 s per cycle.  Target: median
<= 0.5 ms on one core.  A scene that faults, or measures no pair, is an error (exit 1):
a figure of the fault path would say nothing.

    .venv/bin/python bench/supervisor.py [--cycles N]

The last line printed is the median in milliseconds.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from safetyd.arm_model import ArmModel  # noqa: E402
from safetyd.config import load_zones  # noqa: E402
from safetyd.supervisor import Supervisor, SupervisorInputs  # noqa: E402
from safetyd.types import CameraHealth, JointState, LinkState, Track, TrackStatus  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def scene(seed: int = 1):
    cfg = load_zones(ROOT / "zones" / "lab.yaml")
    arm = ArmModel.load(cfg.robot.model)
    rng = np.random.default_rng(seed)
    q = np.array([0.3, 0.6, 0.0, 1.0, 0.0, 0.5, 0.0])
    qd = np.array([0.5, -0.3, 0.2, 0.4, 0.1, 0.3, 0.2])
    links = list(arm.link_states(q, qd))
    w2 = next(l for l in links if l.name == "w2")                     # the tool link (the mark's balls follow it)
    u = (w2.b - w2.a) / np.linalg.norm(w2.b - w2.a)
    links.append(LinkState("gripper", w2.b, w2.b + 0.12 * u, 0.05, w2.vb, w2.vb))   # 13th capsule
    tracks = []
    for i in range(10):
        r = 1.8 + 2.4 * i / 9
        a = rng.uniform(-np.pi, np.pi)
        xy = np.array([r * np.cos(a), r * np.sin(a)])
        v = rng.normal(0, 0.5, 2)
        tracks.append(Track(i + 1, TrackStatus.CONFIRMED, 0.0, xy, v, np.eye(4) * 0.01,
                            float(-v @ xy / np.linalg.norm(xy)), 0.05))
    return cfg, arm, tuple(links), tuple(tracks), JointState(0.0, q, qd, qd)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3000)
    args = ap.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})    # one core
    cfg, arm, links, tracks, js = scene()
    sup = Supervisor(cfg, arm)
    st = sup.initial_state(0.0)
    times = []
    for i in range(args.cycles + 200):
        now = i / 30.0
        ch = {c.name: CameraHealth(c.name, now, i, True) for c in cfg.cameras}
        inp = SupervisorInputs(now, tracks, links, ch, {c.name: now for c in cfg.cameras},
                               JointState(now, js.positions, js.velocities, js.nominal_velocities),
                               0.004, 0.03, False, False)
        t0 = time.perf_counter()
        d = sup.step(st, inp)
        dt = time.perf_counter() - t0
        st = d.state
        if i >= 200:
            times.append(dt)
    ms = np.array(times) * 1e3
    print(f"state {st.state.name} reason {d.reason.value} scale {d.speed_scale:.3f} pairs {len(d.pairs)}")
    if st.state.name == "FAULT" or len(d.pairs) != len(links) * len(tracks):
        print(f"bench/supervisor.py: the scene ended in {st.state.name} ({d.reason.value}) with {len(d.pairs)} "
              f"pairs, not {len(links)} x {len(tracks)}: not the path this benchmark measures", file=sys.stderr)
        return 1
    print(f"cycles {len(ms)}  p50 {np.percentile(ms, 50):.3f} ms  p90 {np.percentile(ms, 90):.3f} ms  "
          f"p99 {np.percentile(ms, 99):.3f} ms  (target median <= 0.5 ms)")
    print(f"{statistics.median(ms):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
