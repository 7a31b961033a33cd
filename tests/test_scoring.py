"""Ground-truth metrics of SPEC section 6 on hand-made timelines."""

import math

import numpy as np
import pytest

from safetyd.scoring import TruthSample, capsule_distance, score, segment_distance

S_MIN = 0.12


def tl(states, seps, speeds, reasons=None, warn=2.0, sp=1.0, dt=0.1, **kw):
    reasons = reasons or ["r"] * len(states)
    return [TruthSample(t=i * dt, state=s, reason=r, speed_scale=1.0, min_separation_m=d, arm_speed_mps=v,
                        protective_distance_m=sp, warning_distance_m=warn, recent_disturbance=False, **kw)
            for i, (s, d, v, r) in enumerate(zip(states, seps, speeds, reasons))]


def test_protective_violation_counts_episodes_of_motion_below_s_min():
    s = tl(["RUN"] * 6, [1.0, 0.1, 0.1, 0.5, 0.05, 0.05], [0.5, 0.5, 0.5, 0.5, 0.0, 0.5])
    m = score(s, S_MIN)
    assert m["protective_violations"] == 2          # two separate episodes
    assert m["min_separation_m"] == pytest.approx(0.05)
    assert m["min_separation_while_moving_m"] == pytest.approx(0.05)


def test_a_violation_between_two_samples_counts():
    """The samples bracket a braking that ends at 0.058 m: at the earlier one the arm moved 0.125 m
    away, at the later one it is at rest; between them, at the simulator's own steps, it was still
    moving inside S_min (a review's case, which once-a-cycle scoring counted as no violation)."""
    from dataclasses import replace

    s = tl(["RUN", "STOP", "STOP"], [0.5, 0.125, 0.058], [0.5, 0.06, 0.0])
    assert score(s, S_MIN)["protective_violations"] == 0
    s[2] = replace(s[2], between_min_separation_m=0.09, between_min_moving_separation_m=0.09)
    m = score(s, S_MIN)
    assert m["protective_violations"] == 1
    assert m["min_separation_while_moving_m"] == pytest.approx(0.09)
    assert m["min_separation_m"] == pytest.approx(0.058)


def test_close_person_with_arm_at_rest_is_not_a_violation():
    s = tl(["STOP"] * 4, [0.05] * 4, [0.0] * 4)
    m = score(s, S_MIN)
    assert m["protective_violations"] == 0
    assert m["min_separation_while_moving_m"] is None


def test_time_to_stop_from_protective_entry():
    # entry at t=0.1 (sep <= S_p = 1.0) while moving; speed below 0.01 from t=0.4
    s = tl(["RUN", "STOP", "STOP", "STOP", "STOP"], [2.0, 0.9, 0.8, 0.8, 0.8], [0.5, 0.5, 0.3, 0.1, 0.0])
    assert score(s, S_MIN)["max_time_to_stop_s"] == pytest.approx(0.3)


def test_an_arm_that_starts_moving_with_someone_already_inside_s_p_is_timed_too():
    """Someone came in while the arm was stopped, and it moved again with them still there: that is an
    entry while moving as well (a review found it never measured: 0.0)."""
    s = tl(["STOP", "STOP", "RUN", "RUN", "RUN", "STOP", "STOP"], [0.2] * 7, [0.0, 0.0, 0.5, 0.5, 0.5, 0.2, 0.0])
    assert score(s, S_MIN)["max_time_to_stop_s"] == pytest.approx(0.4)


def test_false_stop_only_when_everybody_is_beyond_warning_and_not_blind():
    s = tl(["RUN", "STOP", "RUN", "STOP", "RUN", "STOP"], [3.0, 3.0, 3.0, 3.0, 1.0, 1.0], [0.5] * 6,
           reasons=["clear", "stale", "clear", "blind_perception", "clear", "protective_distance"])
    m = score(s, S_MIN)
    assert m["false_stops"] == 1
    assert m["blind_stops"] == 1
    assert m["blind_stop_time_s"] == pytest.approx(0.1)
    assert m["stop_episodes"] == 3


def test_full_speed_fraction_counts_only_owed_time():
    s = tl(["STARTUP", "RUN", "SLOW", "RUN", "SLOW"], [9, 9, 9, 9, 1.0], [0.5] * 5)
    # owed: samples 1..3 (sample 4 has somebody within warning): RUN 2 of 3
    assert score(s, S_MIN)["full_speed_fraction"] == pytest.approx(2 / 3)


def test_reorient_error_is_measured_at_the_end_of_each_episode():
    s = tl(["RUN", "REORIENT", "REORIENT", "RUN"], [3] * 4, [0.1] * 4,
           nearest_person_azimuth=1.0, arm_azimuth=1.0 + math.radians(4))
    assert score(s, S_MIN)["reorient_error_deg"] == pytest.approx(4.0)


def test_tracking_metrics_recall_switches_rmse():
    s = []
    for i in range(20):
        p = {"a": np.array([2.0, 0.1 * i])}
        tracks = {} if i < 2 else {(1 if i < 10 else 2): np.array([2.1, 0.1 * i])}
        s.append(TruthSample(t=i * 0.1, state="RUN", reason="", speed_scale=1, min_separation_m=3, arm_speed_mps=0,
                             protective_distance_m=1, warning_distance_m=2, recent_disturbance=False,
                             person_xy=p, tracks_xy=tracks))
    m = score(s, S_MIN)
    assert m["track_recall"] == pytest.approx(18 / 20)
    assert m["id_switches"] == 1
    assert m["position_rmse_m"] == pytest.approx(0.1)


def _motmetrics_tracking(samples):
    """tracking_metrics as motmetrics' MOTAccumulator computes it (the reference)."""
    import motmetrics as mm

    from safetyd.scoring import TRACK_MATCH_M, TRACK_RANGE_M

    acc = mm.MOTAccumulator(auto_id=True)
    any_obj = False
    oid: dict = {}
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


@pytest.mark.parametrize("seed", range(12))
def test_tracking_metrics_are_motmetrics_figures_exactly(seed):
    """Crowded random timelines (people crossing, tracks swapping ids, lost, doubled, gated out, out of
    range, STARTUP cycles): the same recall, switches and RMSE as motmetrics, bit for bit."""
    from safetyd.scoring import tracking_metrics

    rng = np.random.default_rng(seed)
    n_people, n_tracks = int(rng.integers(1, 5)), int(rng.integers(1, 7))
    start = rng.uniform(-6, 6, (n_people, 2))
    vel = rng.uniform(-0.3, 0.3, (n_people, 2))
    samples = []
    for i in range(int(rng.integers(40, 160))):
        people = {f"p{k}": start[k] + vel[k] * i * 0.1 for k in range(n_people) if rng.random() > 0.1}
        tracks = {}
        for k, xy in people.items():
            if rng.random() < 0.8:
                tid = int(rng.integers(1, n_tracks + 1)) if rng.random() < 0.2 else int(k[1:]) + 1
                tracks[tid] = xy + rng.normal(0, 0.25, 2)
        if rng.random() < 0.2:
            tracks[int(rng.integers(1, n_tracks + 3))] = rng.uniform(-6, 6, 2)
        state = "STARTUP" if i < 3 else "RUN"
        samples.append(TruthSample(t=i * 0.1, state=state, reason="", speed_scale=1, min_separation_m=3,
                                   arm_speed_mps=0, protective_distance_m=1, warning_distance_m=2,
                                   recent_disturbance=False, person_xy=people, tracks_xy=tracks))
    assert tracking_metrics(samples) == _motmetrics_tracking(samples)


@pytest.mark.parametrize("p0,p1,q0,q1,d", [
    ((0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0), 1.0),          # parallel
    ((0, 0, 0), (1, 0, 0), (0.5, -1, 1), (0.5, 1, 1), 1.0),     # crossing, 1 apart in z
    ((0, 0, 0), (1, 0, 0), (2, 0, 0), (3, 0, 0), 1.0),          # collinear, end to end
    ((0, 0, 0), (0, 0, 0), (3, 4, 0), (3, 4, 0), 5.0),          # points
])
def test_segment_distance_known_cases(p0, p1, q0, q1, d):
    assert segment_distance(p0, p1, q0, q1) == pytest.approx(d)


def test_capsule_distance_against_brute_force():
    rng = np.random.default_rng(3)
    for _ in range(200):
        a0, a1, b0, b1 = rng.uniform(-1, 1, (4, 3))
        s = np.linspace(0, 1, 201)
        pa = a0 + s[:, None] * (a1 - a0)
        pb = b0 + s[:, None] * (b1 - b0)
        brute = np.min(np.linalg.norm(pa[:, None] - pb[None], axis=2))
        assert segment_distance(a0, a1, b0, b1) <= brute + 1e-12
        assert segment_distance(a0, a1, b0, b1) == pytest.approx(brute, abs=0.02)
    assert capsule_distance((0, 0, 0), (0, 0, 1), 0.3, (1, 0, 0), (1, 0, 1), 0.3) == pytest.approx(0.4)
    assert capsule_distance((0, 0, 0), (0, 0, 1), 0.6, (1, 0, 0), (1, 0, 1), 0.6) == 0.0


def test_full_speed_is_not_owed_while_a_person_is_in_a_fixed_zone():
    s = tl(["RUN", "SLOW", "SLOW", "RUN"], [9] * 4, [0.5] * 4)
    s[1] = s[1].__class__(**{**s[1].__dict__, "in_zone": True})
    s[2] = s[2].__class__(**{**s[2].__dict__, "in_zone": True})
    assert score(s, S_MIN)["full_speed_fraction"] == pytest.approx(1.0)
    assert score(tl(["RUN", "SLOW", "SLOW", "RUN"], [9] * 4, [0.5] * 4), S_MIN)["full_speed_fraction"] == pytest.approx(0.5)


# ----------------------------------------------------------------------
# Non-finite truth (a review: NaN read as "at rest, not close")
# ----------------------------------------------------------------------
def test_a_nan_arm_speed_or_separation_counts_as_a_violation():
    """Every comparison with NaN is false, so a NaN speed read as "at rest" and a NaN separation as
    "not close".  The choice: count them as protective violations rather than fail the run by an
    exception -- score() is a pure function of a recorded timeline, and a violation fails the safety
    goal every test and campaign checks, keeps the other metrics, and is diagnosed per run (a raise
    would stop a whole campaign at the first broken run)."""
    nan = math.nan
    touching_nan_speed = score(tl(["RUN"] * 3, [0.0] * 3, [nan] * 3), S_MIN)
    assert touching_nan_speed["protective_violations"] == 1
    assert touching_nan_speed["min_separation_while_moving_m"] == 0.0     # a NaN speed is not "at rest"
    nan_sep = score(tl(["RUN"] * 3, [nan] * 3, [1.0] * 3), S_MIN)
    assert nan_sep["protective_violations"] == 1 and nan_sep["min_separation_m"] == 0.0
    # non-finite truth cannot show the arm safe, far or at rest alike
    assert score(tl(["RUN"] * 3, [3.0, nan, 3.0], [0.0] * 3), S_MIN)["protective_violations"] == 1
    assert score(tl(["RUN"] * 3, [3.0] * 3, [0.0, math.inf, 0.0]), S_MIN)["protective_violations"] == 1
    # nobody in the room (inf) and an arm at rest stay legitimate
    assert score(tl(["RUN"] * 3, [math.inf] * 3, [0.0] * 3), S_MIN)["protective_violations"] == 0


def test_a_nan_between_two_samples_counts_too():
    from dataclasses import replace

    s = tl(["RUN"] * 3, [3.0] * 3, [0.5] * 3)
    s[1] = replace(s[1], between_min_separation_m=math.nan, between_min_moving_separation_m=math.nan)
    m = score(s, S_MIN)
    assert m["protective_violations"] == 1
    assert m["min_separation_m"] == 0.0 and m["min_separation_while_moving_m"] == 0.0


@pytest.mark.parametrize("key", ["min_separation_m", "min_separation_while_moving_m"])
def test_minima_do_not_depend_on_where_a_nan_sits(key):
    a = score(tl(["RUN"] * 2, [math.nan, 0.05], [1.0, 1.0]), S_MIN)[key]
    b = score(tl(["RUN"] * 2, [0.05, math.nan], [1.0, 1.0]), S_MIN)[key]
    assert a == b == 0.0


def test_nan_truth_from_the_simulator_is_not_an_arm_at_rest():
    """NaN joints in the simulated arm (the review's s11b reached them with a NaN speed scale, which
    the simulated controller now refuses: the arm holds) must give a NaN truth speed and separation,
    not 0.0 m/s / far."""
    from safetyd.scenario import load_scenario
    from safetyd.types import Command, CommandMode
    from sim.ground_truth import arm_speed, min_separation
    from sim.replay import _person_separation, world_spec
    from sim.world import World

    w = World(world_spec(load_scenario("scenarios/approach-front.yaml")))
    try:
        w.step_to(1.0)
        w.apply(Command(1.0, CommandMode.MOVE, float("nan")))
        w.step_to(1.5)
        assert np.isfinite(w.ground_truth().q).all() and w.controller.command.mode == CommandMode.HOLD
        w._q = [float("nan")] * len(w._q)                 # NaN joints by other means
        w._qd = [float("nan")] * len(w._qd)
        w._cache.clear()
        gt = w.ground_truth()
        assert np.isnan(gt.q).all()
        assert math.isnan(gt.max_link_speed) and math.isnan(arm_speed(w.model, gt))
        people = [p for p in gt.people if p.in_room]
        assert people and math.isnan(min_separation(gt))
        plan = [(l, float(l.a[0]), float(l.a[1]), float(l.b[0]), float(l.b[1])) for l in gt.links]
        assert math.isnan(_person_separation(people[0], plan, math.inf))
    finally:
        w.close()


def test_capsule_distance_keeps_nan():
    assert math.isnan(capsule_distance((0, 0, math.nan), (0, 0, 1), 0.1, (1, 0, 0), (1, 0, 1), 0.1))


# ----------------------------------------------------------------------
# The truth's arm speed includes rotation about a link's own axis (a review: a wrist roll "at rest")
# ----------------------------------------------------------------------
def _surface_speed_fd(model, q, qd, dt=1e-7):
    """The fastest point on any capsule's surface, by finite differences of the link poses."""
    P0, P1 = model.link_poses(q), model.link_poses(q + qd * dt)
    best = 0.0
    for c in model.capsules:
        if c.link == model.root:
            continue
        ax = c.b_L - c.a_L
        L = np.linalg.norm(ax)
        u = ax / L if L > 0 else np.array([0.0, 0.0, 1.0])
        e1 = np.cross(u, [1.0, 0.0, 0.0])
        e1 = e1 if np.linalg.norm(e1) > 1e-6 else np.cross(u, [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        for s in np.linspace(0, 1, 5):
            for th in np.linspace(0, 2 * np.pi, 24, endpoint=False):
                pL = np.r_[c.a_L + s * ax + c.radius * (np.cos(th) * e1 + np.sin(th) * e2), 1.0]
                best = max(best, np.linalg.norm((P1[c.link] @ pL - P0[c.link] @ pL)[:3]) / dt)
    return best


def test_truth_arm_speed_bounds_the_surface_speed_of_a_link_turning_about_its_axis():
    from safetyd.arm_model import ArmModel, capsule_angular_speeds
    from sim.arm import HOME_DEG
    from sim.ground_truth import GroundTruth, arm_speed, link_speeds

    m = ArmModel.load("pa10")
    q = np.radians(HOME_DEG)

    def truth(qd):
        links = tuple(m.link_states(q, qd))
        return GroundTruth(0.0, (), q, qd, links, link_speeds(links), np.zeros(3), 0.0, 1.0)

    qd = np.zeros(7)
    qd[6] = 6.28                                       # wrist roll only: w2's segment end points are at rest
    gt = truth(qd)
    assert gt.link_speeds["w2"] < 1e-12                # the end-point figure, as before
    # the fastest surface: the mark's spheres (collision spheres since 7864328), centres 0.07 m off the
    # roll axis, radius 0.03: their centres orbit (end-point speed 0.44 m/s), their surfaces spin on top
    fd = _surface_speed_fd(m, q, qd)
    assert fd == pytest.approx(6.28 * (0.07 + 0.03), rel=1e-3)
    assert gt.max_link_speed == pytest.approx(6.28 * 0.07, rel=1e-3)
    v = arm_speed(m, gt)
    assert v >= fd - 1e-6 and v > MOVING_MPS_
    assert v == pytest.approx(fd, rel=1e-3)            # about its axis the bound is the surface speed
    # an ordinary motion: the bound holds, and is not far above the surface's fastest point
    rng = np.random.default_rng(3)
    for _ in range(5):
        qd = rng.uniform(-1, 1, 7) * m.max_velocity
        gt = truth(qd)
        fd, v = _surface_speed_fd(m, q, qd), arm_speed(m, gt)
        assert fd - 1e-5 <= v <= fd * 1.6
        assert v >= gt.max_link_speed
    # omega_link = sum of z_i qdot_i over the joints that move it: the base link's first capsule turns with j1
    w = capsule_angular_speeds(m, q, np.r_[0.5, np.zeros(6)])
    assert np.allclose(w, 0.5)


MOVING_MPS_ = 0.01


def test_a_wrist_roll_next_to_a_person_is_a_violation_in_the_replay(monkeypatch):
    """The review's s03c: only joint 7 turns (the wrist's end points at rest), a person stands 3 cm
    from the wrist; the arm is made to ignore the daemon (always MOVE 1.0) so that the scoring alone is
    under test.  Before the fix (and before the mark's spheres were collision shapes): 0 violations and no
    motion at all in result.json."""
    import sim.hardware as H
    from safetyd.scenario import load_scenario
    from safetyd.scoring import MOVING_MPS
    from safetyd.types import Command, CommandMode
    from sim.replay import run_scenario

    assert MOVING_MPS == MOVING_MPS_
    monkeypatch.setattr(H.SimHardware, "send", lambda self, c: self.world.apply(Command(c.stamp, CommandMode.MOVE, 1.0)))
    ls = load_scenario("tests/data/wrist-roll-person.yaml")
    res = run_scenario(ls, keep_cycles=False)
    m = res.metrics
    assert m["protective_violations"] >= 1
    assert m["min_separation_while_moving_m"] == pytest.approx(m["min_separation_m"], abs=0.01)
    # the fastest surface is the mark's (0.07 m off the roll axis, radius 0.03; w2's own surface: 0.28 m/s)
    assert max(s.arm_speed_mps for s in res.samples) == pytest.approx(6.28 * (0.07 + 0.03), rel=0.05)
