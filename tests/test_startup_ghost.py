"""F12, fixed: a ghost of a person in the initial background model (tests/data/startup-ghost.yaml).

The scenario is campaign run c4-0017 (the only false stop of the 50-run pixel campaign of stop 13) cut to 9 s. The
person walks toward the arm during STARTUP along nearly one azimuth of the right camera and stands next to it, so
their body covered the same pixels in more than half of the initial model's 16 samples and the median kept them.
Before the fix the ghost merged with their blob when they left (the left camera's azimuth bent 6-8 deg for 1.2 s,
an orphaned track coasted into the arm's protective zone: a false stop at 6.93 s) and, in the right camera, stood
in for them (a static blob at 59.6 deg incidence for over 3 s while they were at 70-76 deg).

Fixed in perception (docs/perception.md, "Someone who arrived during the initial window"): the initial model
takes the first samples' value where someone arrived and stood, if those colours are the scene's around it
(``MedianInitialiser.heal_arrivals``); and ``relit_model`` no longer takes a person standing over a textured
ceiling for the model relit (the left camera had then absorbed them as a ghost). What is left: pixels the person
covered in every sample (their approach, radial in the right camera) hold a smaller ghost, which bends the right
camera's azimuth by up to 3.9 deg while they walk back over it (the strict xfail below).
"""

import math
from pathlib import Path

import pytest

from safetyd.scenario import load_scenario
from sim.people import path_state
from sim.replay import run_scenario

DATA = Path(__file__).parent / "data"
KNOWN = pytest.mark.xfail(strict=True, raises=AssertionError,
                          reason="perception: the pixels a person covered in every initial sample (docs/perception.md)")


@pytest.fixture(scope="module")
def run():
    ls = load_scenario(DATA / "startup-ghost.yaml")
    return ls, run_scenario(ls, keep_cycles=True)


def test_safety_holds_while_the_ghost_is_there(run):
    _, res = run
    assert res.metrics["protective_violations"] == 0


def test_no_false_stop(run):
    _, res = run
    assert res.metrics["false_stops"] == 0, res.transitions


def _blob_errors(run, camera: str, t0: float, t1: float) -> list[tuple]:
    """(t, azimuth error, top incidence error, feet incidence less top (deg), area) of every blob of a ready
    camera in [t0, t1], against the person's centre, head and feet."""
    ls, res = run
    h = ls.scenario.humans[0]
    path = [(w.t, float(w.xy[0]), float(w.xy[1])) for w in h.path]
    cam = next(c for c in ls.zones.cameras if c.name == camera)
    cx, cy, cz = (float(v) for v in cam.position_m)
    out = []
    for c in res.cycles:
        for o in c.outputs:
            if o.health.camera != camera or not o.health.ready or not t0 <= o.health.stamp <= t1:
                continue
            p, _ = path_state(path, o.health.stamp)
            dx, dy, dz = p[0] - cx, p[1] - cy, h.height_m - cz
            az, inc = math.atan2(dy, dx), math.atan2(math.hypot(dx, dy), dz)
            feet = math.atan2(math.hypot(dx, dy), -cz)
            for b in o.blobs:
                d_az = (b.azimuth - az + math.pi) % (2 * math.pi) - math.pi
                out.append((round(o.health.stamp, 2), round(math.degrees(d_az), 1),
                            round(math.degrees(b.incidence_top - inc), 1),
                            round(math.degrees(feet - b.incidence_top), 1), b.area_px))
    return out


@pytest.mark.parametrize("camera", ["left", "right"])
def test_each_camera_reports_the_person_standing_next_to_the_arm_from_ready(run, camera):
    """Ready at 3.0 s, the person stands next to the arm until 3.96 s: every frame has one blob, at their
    head's incidence (within 3 deg) and azimuth (within 1 deg). Before the fix the right camera saw nothing
    (they were the model) and, with only the first part of the fix, the left one absorbed them as a ghost."""
    errs = _blob_errors(run, camera, 3.05, 3.95)
    frames = {e[0] for e in errs}
    assert len(frames) >= 13 and len(errs) == len(frames), errs
    assert all(abs(e[1]) <= 1.0 and abs(e[2]) <= 3.0 for e in errs), errs


def test_the_right_camera_sees_the_person_not_their_ghost(run):
    """From 3 s to the end every right-camera blob is on the person: within 4 deg of their azimuth, its top
    no higher than 3 deg above their head and no lower than their feet; the largest blob of each frame has
    their head's incidence within 3 deg. With the ghost, one blob sat at 59.6 deg, above their head at
    62-76 deg, from 4.9 to 9.0 s (a phantom nearer than them)."""
    errs = _blob_errors(run, "right", 3.0, 9.0)
    assert len(errs) >= 85
    off = [e for e in errs if abs(e[1]) > 4.0 or e[2] < -3.0 or e[3] < 0.0]
    assert not off, f"{len(off)} right-camera blobs off the person (t, d_az, d_top, feet - top, area): {off[:5]}"
    largest = {}
    for e in errs:
        if e[0] not in largest or e[4] > largest[e[0]][4]:
            largest[e[0]] = e
    assert all(abs(e[2]) <= 3.0 for e in largest.values()), sorted(largest.values())


@KNOWN
def test_the_right_camera_azimuth_is_not_bent_by_the_rest_of_the_ghost(run):
    """The pixels the person covered in every initial sample keep them in the model; walking back over them
    (5-7.5 s) they are a hole in the blob, whose centroid's azimuth is then up to 3.9 deg off."""
    errs = _blob_errors(run, "right", 3.0, 9.0)
    off = [e for e in errs if abs(e[1]) > 2.0]
    assert not off, f"{len(off)} right-camera blobs more than 2 deg off in azimuth: {off[:5]}"
