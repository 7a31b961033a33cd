"""Unseen space: the floor no ready camera keeps in view counts as possibly occupied
(safetyd.unseen_space; campaign finding F11)."""

import math

import numpy as np
import pytest

from safetyd.arm_model import ArmModel
from safetyd.camera.fisheye import FisheyeCamera
from safetyd.config import load_zones
from safetyd.types import LinkState, Reason, State, Track, TrackStatus
from safetyd.unseen_space import UnseenSpace
from sim.arm import make_task

from helpers_supervisor import cfg_from, inputs

CFG = load_zones("zones/lab.yaml")
ARM = ArmModel.load("pa10")
CAMS = [FisheyeCamera.from_config(c) for c in CFG.cameras]       # left (-0.35, 0), right (0.35, 0)
UP = tuple(ARM.link_states(np.zeros(7), np.zeros(7)))             # the arm straight up over the base
SPEED = 2.0


def space(**kw):
    return UnseenSpace(CAMS, 1.75, 0.25, SPEED, **kw)


def nearest(u, where=lambda xy: np.ones(len(xy), bool)):
    """Distance from the base axis of the nearest possibly occupied watched cell (inf: none)."""
    xy = u.occupied_xy()
    xy = xy[where(xy)] if len(xy) else xy
    return float(np.hypot(xy[:, 0], xy[:, 1]).min()) if len(xy) else math.inf


def test_both_cameras_see_all_the_floor_around_the_upright_arm():
    u = space()
    u.update(0.0, UP, ["left", "right"])
    assert len(u.occupied_xy()) == 0
    assert u.virtual_people() == ()


def test_with_one_camera_the_shadow_of_the_column_fills_from_outside_at_walking_speed():
    u = space()
    u.update(0.0, UP, ["left", "right"])                        # all clear
    behind = lambda xy: (xy[:, 0] > 0.2) & (np.abs(xy[:, 1]) < 0.6)   # noqa: E731  (the left camera's shadow)
    front = lambda xy: xy[:, 0] < -0.2                            # noqa: E731
    t = 0.0
    fronts = {}
    while t < 2.5:
        t = round(t + 1 / 15, 6)
        u.update(t, UP, ["left"])
        fronts[t] = nearest(u, behind)
    # the front comes in from the watch edge (3.5 m) no faster than 2 m/s, and no slower (+- 2 cells)
    for t, d in fronts.items():
        expect = 3.5 - SPEED * t
        if expect > 0.6:
            assert d >= expect - 0.3, (t, d)                        # never faster than walking (+ 2 cells)
            assert d <= expect + 0.45 or expect > 3.5 - 0.3, (t, d)  # and not slower, once inside the edge
    assert fronts[max(fronts)] < 0.6                               # it reaches the column
    assert nearest(u, front) == math.inf                           # what the left camera sees stays clear
    vp = u.virtual_people()
    assert vp and all(t.id < 0 and t.status == TrackStatus.TENTATIVE for t in vp)
    assert min(math.hypot(*t.xy) for t in vp) < 0.6 and all(t.xy[0] > 0.2 for t in vp)
    assert vp[0].z_d == pytest.approx(0.15 * (1 + math.sqrt(2) / 2))


def test_at_first_look_an_open_shadow_is_occupied_at_once_and_a_person_casts_one():
    u = space()
    person = ((2.0, 0.0), 0.25, 1.75)                            # on the x axis: both cameras look past it
    track = Track(1, TrackStatus.CONFIRMED, 0.0, np.array([2.0, 0.0]), np.zeros(2), np.eye(4) * 0.01, 0.0, 0.1)
    u.update(0.0, UP, ["left", "right"], [person], [track])
    xy = u.occupied_xy()
    assert len(xy) > 10
    from_person = np.hypot(xy[:, 0] - 2.0, xy[:, 1])
    assert from_person.min() > 0.5 - 1e-9                         # never within two radii of the person
    assert np.all(xy[:, 0] > 2.0)                                 # and behind them


def test_a_track_owns_its_floor_and_garbage_makes_everything_occupied():
    u = space()
    u.update(0.0, UP, ["left", "right"])
    bad = list(UP)
    bad[2] = LinkState(bad[2].name, np.array([np.nan, 0, 1.0]), bad[2].b, bad[2].radius, bad[2].va, bad[2].vb)
    u.update(0.1, bad, ["left", "right"])
    assert len(u.occupied_xy()) == int(u.watched.sum())


def test_no_ready_camera_sees_nothing():
    u = space()
    u.update(0.0, UP, [])
    assert nearest(u) < 0.6


# ----------------------------------------------------------------------
# the supervisor acts on the stand-ins like on people, with its own reason, and needs no reset

def test_supervisor_stops_for_unseen_space_next_to_the_arm_and_releases_by_itself():
    from safetyd.supervisor import Supervisor

    cfg = cfg_from(restart={"after_stop": "manual", "release_dwell_s": 0.5, "hysteresis_m": 0.1})
    sup = Supervisor(cfg, ARM)
    st = sup.initial_state(0.0)
    ghost = Track(-1, TrackStatus.TENTATIVE, 0.0, np.array([0.45, 0.0]), np.zeros(2), np.zeros((4, 4)), 0.0, 0.26)
    st = sup.step(st, inputs(cfg, 0.0)).state                      # leave STARTUP (nobody)
    assert st.state == State.RUN
    d = sup.step(st, inputs(cfg, 0.1, unseen=(ghost,)))
    assert d.state.state == State.STOP and d.state.reason == Reason.UNSEEN_SPACE
    assert not d.state.needs_reset
    assert any(e.reason == "unseen_space" and "no ready camera sees the floor" in e.detail for e in d.events)
    st = d.state
    t = 0.1
    while t < 1.0:
        t = round(t + 0.1, 6)
        st = sup.step(st, inputs(cfg, t)).state
    assert st.state == State.RUN                                   # seen again: released, no reset


def test_far_unseen_space_only_slows_the_arm():
    from safetyd.supervisor import Supervisor

    cfg = cfg_from()
    sup = Supervisor(cfg, ARM)
    st = sup.step(sup.initial_state(0.0), inputs(cfg, 0.0)).state
    ghost = Track(-1, TrackStatus.TENTATIVE, 0.0, np.array([2.1, 0.0]), np.zeros(2), np.zeros((4, 4)), 0.0, 0.26)
    d = sup.step(st, inputs(cfg, 0.1, unseen=(ghost,)))
    assert d.state.state == State.SLOW and d.state.reason == Reason.UNSEEN_SPACE


# ----------------------------------------------------------------------
# safetyd check --coverage: the same computation, for the integrator laying out cameras

def test_check_coverage_reports_each_camera_down_and_draws_the_map(tmp_path, capsys):
    from safetyd.cli import main

    assert main(["check", "zones/lab.yaml", "zones/four_cameras.yaml", "--coverage", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "zones/lab.yaml: ok" in out
    lab = out.split("zones/four_cameras.yaml")[0]
    assert "all cameras: every place within 3.5 m is seen" in lab
    # in the lab, either camera down leaves the other's column shadow unseen, right next to the arm
    for cam in ("left", "right"):
        line = next(l for l in lab.splitlines() if l.strip().startswith(f"{cam} down:"))
        assert float(line.split(" from ")[1].split(" m")[0]) < 0.6, line
    four = out.split("zones/four_cameras.yaml")[1]
    assert four.count("every place within 3.5 m is seen") == 5       # all up, and each of four down
    assert (tmp_path / "lab-coverage.png").stat().st_size > 10_000
    assert (tmp_path / "four_cameras-coverage.png").stat().st_size > 10_000


def test_check_coverage_refuses_a_pose_of_the_wrong_length(tmp_path, capsys):
    from safetyd.cli import main

    assert main(["check", "zones/lab.yaml", "--coverage", str(tmp_path), "--pose-deg", "0,60"]) == 2
    out = capsys.readouterr()
    assert "--pose-deg: expected 7 joint angles for pa10, got 2" in out.err
    assert "ok" not in out.out                       # not "ok" and then an error for the same file


def test_blind_the_unseen_floor_closes_in_at_walking_speed_and_after_a_long_gap_is_everywhere():
    v = space()
    v.update(0.0, UP, ["left", "right"])
    assert len(v.occupied_xy()) == 0
    v.update(0.05, UP, [])                            # 10 cm of walk: not a whole cell yet
    assert len(v.occupied_xy()) == 0
    v.update(1.0, UP, [])                             # 2 m of walk in from the 3.5 m edge
    assert 1.5 - 0.3 <= nearest(v) <= 1.5 + 0.45
    v.update(1.0 + 10.0, UP, [])                      # 20 m of walk without a look: anywhere but the arm
    a, b, r = v._occluders(UP, [])
    assert len(v.occupied_xy()) == int(v.watched.sum()) - int(v._inside_arm(a, b, r - v.margin).sum())


def test_a_handed_over_reach_keeps_only_its_unseen_places():
    """A coasting track handed over by the tracker (its reach: 1.2 m around (1.0, 0.0)) seeds the
    possibly occupied set; the next update keeps the cells of that disc no ready camera sees (here the
    left camera's view behind the column, the right camera being down), and empties the ones it sees."""
    u = space()
    u.update(0.0, UP, ["left", "right"])
    assert len(u.occupied_xy()) == 0
    u.seed((1.0, 0.0), 1.2)
    seeded = u.occupied_xy()
    assert len(seeded) > 150 and np.hypot(seeded[:, 0] - 1.0, seeded[:, 1]).max() <= 1.2 + 0.11
    u.update(1 / 15, UP, ["left"])
    xy = u.occupied_xy()
    assert 0 < len(xy) < 0.6 * len(seeded)
    assert np.all(xy[:, 0] > 0.1)                                  # behind the column as the left camera sees it
    assert len(seeded) - len(xy) > 100                             # the rest of the disc it sees: emptied
    vp = u.virtual_people()
    assert vp and min(math.hypot(*t.xy) for t in vp) < 0.5         # a stand-in next to the arm: the SSM answers
    u.update(2 / 15, UP, ["left", "right"])                       # both cameras: nobody can hide there
    assert len(u.occupied_xy()) == 0
    u.seed((1.0, 0.0), float("nan"))                              # garbage: everything
    assert u.occupied[u.watched].all()


def test_a_seed_given_before_the_first_update_is_kept_in_a_closed_off_shadow():
    """A review found a seed made before the first update ignored: that update keeps only the unseen
    cells connected to the outside, so a hand-over on the first cycle (a SIGHUP that turns coverage on
    with a person coasting next to the column) counted a closed-off shadow as empty."""
    track = Track(1, TrackStatus.CONFIRMED, 0.0, np.array([1.0, 0.0]), np.zeros(2), np.eye(4) * 0.01, 0.0, 0.1)
    plain, seeded = space(), space()
    seeded.seed((0.5, 0.0), 0.6)                                  # a person who could be behind the column
    for u in (plain, seeded):
        u.update(0.0, UP, ["left"], [], [track])                  # the track's floor closes the column's shadow
    assert nearest(plain) > 1.3                                   # the closed shadow: empty at first look
    assert nearest(seeded) < 0.5                                  # the seed's unseen cells stay occupied
    extra = {tuple(c) for c in seeded.occupied_xy().round(3)} - {tuple(c) for c in plain.occupied_xy().round(3)}
    assert extra and all(math.hypot(x - 0.5, y) <= 0.6 + 0.15 for x, y in extra)    # and only those
    assert all(x > 0.2 for x, _ in extra)                         # in the left camera's shadow


def _called_seen_but_unreported(u, q, ready, height, within_m=2.5, radius_m=0.22):
    """Of the watched cells within ``within_m`` of the base axis that the arm at q does not fill:
    (how many ``u`` calls seen by a camera of ``ready`` though a person of ``height`` standing there is
    reported by none of them, how many it calls unseen though one would report them, how many cells).
    "Reported" is the detections fidelity's rule (sim/detections.py): 30 % of the 18 body points facing
    a camera in its view and clear of the arm's links."""
    from sim.detections import VISIBLE_FRACTION_MIN, SimDetections, _Lens
    from sim.ground_truth import person_truth

    links = ARM.link_states(q, np.zeros(ARM.n))
    a, b, r = u._occluders(links, [])
    every = np.arange(len(u._w))
    cells = every[~u._inside_arm_cells(a, b, r - u.margin, every) & (u._cell_rho <= within_m)]
    ks = np.array(sorted(u._cam_index[n] for n in ready))
    seen = u._seen(ks, a, b, r, len(links), cells, np.arange(len(cells)))
    xy = u._wxy[cells]
    arm = (np.array([l.a for l in links]), np.array([l.b for l in links]), np.array([l.radius for l in links]))
    lenses = [_Lens(c) for c in CAMS if c.name in ready]
    reported = np.zeros(len(cells), bool)
    for c0 in range(0, len(cells), 40):                     # 40 people at a time, none hiding another
        ppl = [(i, person_truth(str(i), p, np.zeros(2), height, radius_m, True)) for i, p in enumerate(xy[c0:c0 + 40])]
        far = (np.full((len(ppl), 3), 1e3), np.full((len(ppl), 3), 1e3), np.full(len(ppl), 1e-3))
        for sight in SimDetections._sights(SimDetections, lenses, (ppl, arm, far)):
            reported[c0:c0 + len(ppl)] |= np.array(sight.vis) >= VISIBLE_FRACTION_MIN
    return int((seen & ~reported).sum()), int((~seen & reported).sum()), len(cells)


def test_no_place_called_seen_hides_a_short_or_a_standing_person_from_every_ready_camera():
    """The unseen space samples a standing person's axis (0.3, 0.6, 0.9 of 1.75 m, two of three clear),
    so a place whose upper points are clear might hide a child or someone crouching.  Checked against
    the simulator's reporting rule, one camera ready (the other down: the case where the unseen space
    decides), ten poses of the sweep and pick-and-place tasks, every cell within 2.5 m the arm does not
    fill: no place it calls seen hides a 0.95 m or a 1.75 m person.  (A wider study, 45 poses, every
    cell to 3.5 m, people 0.95, 1.1, 1.3, 1.5 and 1.75 m tall, one camera and both: 2 of 150,724
    one-camera checks hid someone, both a 1.5 m person within 2.5 m; none with both cameras.)  The price of the rule is the other way: places called unseen where a person would be
    reported (6 % of these cells).  With one clear point instead of two the same check finds places
    that hide a short person: the count rule is what keeps them covered."""
    poses = [np.asarray(make_task(t, ARM.n).q(s), float) for t in ("sweep", "pick_place") for s in (0, 3, 6, 9, 12)]
    totals = {}
    for need, heights in ((2, (0.95, 1.75)), (1, (0.95,))):
        u = space(min_clear_points=need)
        for q in poses:
            for ready in (("left",), ("right",)):
                for h in heights:
                    hidden, cost, n = _called_seen_but_unreported(u, q, ready, h)
                    t = totals.setdefault((need, h), [0, 0, 0])
                    t[0] += hidden; t[1] += cost; t[2] += n
    assert totals[(2, 0.95)][0] == 0 and totals[(2, 1.75)][0] == 0
    assert totals[(2, 0.95)][2] > 10_000                                    # the cells checked
    assert 0.01 < totals[(2, 0.95)][1] / totals[(2, 0.95)][2] < 0.08        # conservative, at a price
    assert totals[(1, 0.95)][0] >= 5                                        # one clear point: hidden children


def test_azimuth_range_sigma_is_the_worst_direction_of_the_bearings_information():
    from safetyd.coverage import azimuth_range_sigma

    s = math.radians(1.0)
    cell = np.array([[0.0, 0.0]])
    both = np.ones((2, 1), bool)
    # two cameras at right angles, 2 m and 3 m away: each pins the position across its own line
    assert azimuth_range_sigma(cell, np.array([[2.0, 0.0], [0.0, 3.0]]), both, s)[0] == pytest.approx(3.0 * s)
    # one camera, or two on one line through the cell (either side): no range at all
    assert azimuth_range_sigma(cell, np.array([[2.0, 0.0], [0.0, 3.0]]), np.array([[True], [False]]), s)[0] == math.inf
    assert azimuth_range_sigma(cell, np.array([[2.0, 0.0], [-3.0, 0.0]]), both, s)[0] == math.inf
    # 10 degrees apart at 3 m: sigma ~ d s / sin(5 deg) / sqrt(2) in the worst direction
    cams = 3.0 * np.array([[math.cos(math.radians(a)), math.sin(math.radians(a))] for a in (-5.0, 5.0)])
    expect = 3.0 * s / (math.sqrt(2.0) * math.sin(math.radians(5.0)))
    assert azimuth_range_sigma(cell, cams, both, s)[0] == pytest.approx(expect, rel=1e-9)


def test_coverage_marks_the_floor_two_cameras_do_not_range_and_a_child_there_is_read_too_far():
    """The lab's two cameras are 0.7 m apart on the x axis: their azimuths range a person near the y
    axis, not along the x axis (the door's line) or far out.  The map says so, and the localiser agrees:
    a 1.0 m child 2.5-3.5 m out (both cameras seeing them, bearing noise 0.7 deg, one draw per cell) is
    read 0.75 m off (median; 90th percentile 4.2 m) where the map says "not ranged", 0.16 m (0.41 m)
    where it says ranged; a standing person, whose height the prior knows, 0.11-0.13 m in both."""
    from blobsim import Person, observe
    from safetyd.coverage import coverage_cases
    from safetyd.localisation import Localiser

    case = coverage_cases(CFG)[0]                                    # every camera up, the arm upright
    assert case.name == "all cameras" and 0.5 < case.ranged_fraction < 0.75           # 0.61
    unranged = {tuple(c) for c in case.unranged_xy.round(3)}
    assert all((x, 0.0) in unranged for x in (-3.0, -1.95, 1.95, 3.0))            # the x axis
    assert all((0.0, y) not in unranged for y in (-3.0, -1.95, 1.95, 3.0))        # the y axis
    four = coverage_cases(load_zones("zones/four_cameras.yaml"))[0]
    assert four.ranged_fraction > 0.9                                              # 0.93

    loc = Localiser(CAMS, CFG.tracking)
    rng = np.random.default_rng(0)
    errors = {}
    for xy in space().watched_xy:
        if not 2.5 <= math.hypot(*xy) <= 3.5:
            continue
        where = "unranged" if tuple(xy.round(3)) in unranged else "ranged"
        for h in (1.0, 1.75):
            dets = loc.locate(observe(CAMS, [Person(tuple(xy), h, 0.22)], 0.0, rng=rng, sigma_deg=0.7, width=True))
            errors.setdefault((where, h), []).append(min(float(np.hypot(*(np.asarray(d.xy)[:2] - xy))) for d in dets))
    med = {k: float(np.median(v)) for k, v in errors.items()}
    assert all(len(v) > 300 for v in errors.values())
    assert med[("unranged", 1.0)] > 0.5 and med[("ranged", 1.0)] < 0.25
    assert med[("unranged", 1.75)] < 0.2 and med[("ranged", 1.75)] < 0.2
