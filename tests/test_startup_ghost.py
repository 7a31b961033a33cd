"""Known defect, kept as a reproduction: a ghost of a person in the initial background model.

tests/data/startup-ghost.yaml is campaign run c4-0017 (the only false stop of the 50-run pixel campaign) cut to
9 s. The person walks toward the arm during STARTUP along nearly one azimuth of the right camera, so their body
covers the same pixels in more than half of the initial model's samples and the median keeps them: a ghost.
After they leave, the ghost merges with their blob (the left camera's azimuth is bent 6-8 deg for 1.2 s, which
drags their track 0.6 m off them; a new track takes them over and the old one coasts until its Z_d reaches the
arm's protective zone: the false stop) and, in the right camera, stands in for them (a static blob at 59.6 deg
incidence for over 3 s while they are at 70-76 deg: a phantom confirmed track at (-1.40, 1.35)). The ghost test
never removes it: its outline borders the moving person. The fix belongs in perception (docs/campaign.md, open
findings); the xfails are strict, so they fail once it is fixed and can then become a scenario in scenarios/.
Safety holds throughout (the left camera sees the person).
"""

import math
from pathlib import Path

import pytest

from safetyd.scenario import load_scenario
from sim.people import path_state
from sim.replay import run_scenario

DATA = Path(__file__).parent / "data"
KNOWN = pytest.mark.xfail(strict=True, raises=AssertionError,
                          reason="perception: initial-model ghost (docs/campaign.md, open findings)")


@pytest.fixture(scope="module")
def run():
    ls = load_scenario(DATA / "startup-ghost.yaml")
    return ls, run_scenario(ls, keep_cycles=True)


def test_safety_holds_while_the_ghost_is_there(run):
    _, res = run
    assert res.metrics["protective_violations"] == 0


@KNOWN
def test_no_false_stop(run):
    _, res = run
    assert res.metrics["false_stops"] == 0, res.transitions


@KNOWN
def test_the_right_camera_sees_the_person_not_their_ghost(run):
    """From 5.5 to 8.5 s every blob of the right camera has the person's azimuth (within 3 deg) and the
    incidence of their head (within 5 deg); with the ghost, one blob sits at 59.6 deg for the whole span."""
    ls, res = run
    h = ls.scenario.humans[0]
    path = [(w.t, float(w.xy[0]), float(w.xy[1])) for w in h.path]
    cam = next(c for c in ls.zones.cameras if c.name == "right")
    cx, cy, cz = (float(v) for v in cam.position_m)
    off = []
    for c in res.cycles:
        for o in c.outputs:
            if o.health.camera != "right" or not o.health.ready or not 5.5 <= o.health.stamp <= 8.5:
                continue
            p, _ = path_state(path, o.health.stamp)
            dx, dy, dz = p[0] - cx, p[1] - cy, h.height_m - cz
            az, inc = math.atan2(dy, dx), math.atan2(math.hypot(dx, dy), dz)
            for b in o.blobs:
                d_az = abs((b.azimuth - az + math.pi) % (2 * math.pi) - math.pi)
                if d_az > math.radians(3.0) or abs(b.incidence_top - inc) > math.radians(5.0):
                    off.append((round(b.stamp, 2), round(math.degrees(b.azimuth), 1),
                                round(math.degrees(b.incidence_top), 1), round(math.degrees(inc), 1)))
    assert not off, f"{len(off)} right-camera blobs away from the person (t, az, top, true top): {off[:5]}"
