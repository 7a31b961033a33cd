"""The pipeline latency that enters T_r is held over a frame period (safetyd.daemon.LatencyHold).

The daemon cycles at 30 Hz, the cameras deliver at 15 fps: the newest frame's age alternates between
cycles with and without a new frame. Fed to the SSM cycle by cycle, that sawtooth made the SLOW speed
scale chatter at the frame rate.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from safetyd.daemon import LatencyHold

ROOT = Path(__file__).resolve().parents[1]


def test_the_hold_is_the_sawtooths_peak_and_never_below_the_latency_now():
    hold = LatencyHold(1 / 15 + 0.5 / 30)
    out = []
    for k in range(60):                                 # 30 Hz cycles, a new frame every other one
        lat = 0.067 if k % 2 == 0 else 0.100
        out.append(hold.add(k / 30, lat))
        assert out[-1] >= lat
    assert out[0] == 0.067 and set(out[1:]) == {0.100}


def test_a_latency_spike_is_held_one_frame_period_then_released():
    hold = LatencyHold(0.0834)
    for k in range(10):
        hold.add(k / 30, 0.05)
    assert hold.add(10 / 30, 0.40) == 0.40              # a late frame
    assert hold.add(11 / 30, 0.05) == 0.40              # still within the window
    assert hold.add(12 / 30, 0.05) == 0.40
    assert hold.add(13 / 30, 0.05) == 0.05              # 0.1 s later: gone


def test_a_non_finite_latency_goes_through_for_the_supervisor_to_refuse():
    hold = LatencyHold(0.1)
    hold.add(0.0, 0.05)
    assert math.isnan(hold.add(1 / 30, float("nan")))
    assert hold.add(2 / 30, 0.05) == 0.05              # and is not kept


def test_the_slow_speed_scale_does_not_chatter_at_the_frame_rate():
    from safetyd.scenario import load_scenario
    from sim.replay import run_scenario
    res = run_scenario(load_scenario(ROOT / "scenarios" / "lab.yaml"), fidelity="detections", keep_cycles=True)
    c = res.cycles
    # T_r's measured part is the same with and without a new frame once the window has filled
    tr = {round(x.terms["T_r"], 6) for x in c[30:] if x.state.name == "SLOW" and "T_r" in x.terms}
    assert len(tr) == 1, tr
    s = np.array([x.speed_scale for x in c])
    slow = [k for k in range(1, len(c)) if c[k].state.name == c[k - 1].state.name == "SLOW"
            and 0 < s[k] < 1 and 0 < s[k - 1] < 1]
    steps = np.abs(s[slow] - s[np.array(slow) - 1])
    assert len(slow) > 100
    # cycle-to-cycle change of the scale while slowed: 0.110 on average when the latency was fed
    # cycle by cycle (the rest is Z_d growing between frames and shrinking at each update)
    assert steps.mean() < 0.06, steps.mean()
