"""Tracking: Kalman filters per person, gating, lifecycle, time, honesty.

Unit tests feed hand-made Detections (or tests/blobsim.py blobs through the
Localiser); the evidence tests at the end run the simulator's ``detections``
fidelity (sim.World + sim.detections) and score with motmetrics
(tests/tracking_eval.py).
"""

import math

import numpy as np
import pytest

from blobsim import Person, cameras, observe
from safetyd.config import TrackingConfig
from safetyd.localisation import Localiser
from safetyd.tracking import REBASE_MIN_VAR_SHARE, Tracker
from safetyd.types import Detection, TrackStatus
from tracking_eval import run_sim

CFG = TrackingConfig()


def det(t, xy, sigma=0.05):
    return Detection(stamp=t, xy=np.asarray(xy, float), cov=np.eye(2) * sigma**2, cameras=("x",))


def feed(trk, path, t0, t1, hz=15.0, sigma=0.05, rng=None):
    """Detections of xy = path(t) every 1/hz s on [t0, t1]."""
    for k in range(int(round((t1 - t0) * hz)) + 1):
        t = t0 + k / hz
        xy = np.asarray(path(t), float)
        if rng is not None:
            xy = xy + rng.normal(0.0, sigma, 2)
        trk.update([det(t, xy, sigma)], now=t)
    return t


# ----------------------------------------------------------------------
# model
def test_process_noise_is_the_same_predicted_in_one_step_or_in_five():
    trk = Tracker(CFG)
    F1, Q1 = trk.F(0.2), trk.Q(0.2)
    P = np.diag([0.01, 0.02, 0.3, 0.4, 0.0225])
    one = F1 @ P @ F1.T + Q1
    five = P
    for _ in range(5):
        five = trk.F(0.04) @ five @ trk.F(0.04).T + trk.Q(0.04)
    assert np.allclose(one, five, atol=1e-12)
    # q = a_max^2 / 9: velocity variance grows by q per second
    assert math.isclose(trk.Q(1.0)[2, 2], CFG.max_accel_mps2**2 / 9.0)


def test_constant_velocity_walker_gives_velocity_and_speed_toward_the_arm():
    trk = Tracker(CFG)
    rng = np.random.default_rng(0)
    t = feed(trk, lambda t: (4.0 - 1.0 * t, 0.5), 0.0, 2.5, rng=rng)
    (tr,) = trk.tracks_at(t)
    assert tr.status == TrackStatus.CONFIRMED
    dv = tr.v - (-1.0, 0.0)
    assert float(dv @ np.linalg.solve(tr.cov[2:, 2:], dv)) <= 9.0    # inside the reported 3 sigma
    assert np.linalg.norm(dv) < 0.4
    assert tr.speed_toward_arm == pytest.approx(-(tr.v @ tr.xy) / np.linalg.norm(tr.xy))
    assert tr.speed_toward_arm > 0.6
    assert tr.z_d == pytest.approx(3.0 * math.sqrt(np.linalg.eigvalsh(tr.cov[:2, :2])[-1]))
    assert np.linalg.norm(tr.xy - (4.0 - t, 0.5)) < 0.1


def test_track_is_tentative_until_confirm_hits_then_confirmed():
    trk = Tracker(CFG)
    for k in range(CFG.confirm_hits):
        assert all(tr.status == TrackStatus.TENTATIVE for tr in trk.tracks_at(k / 15))
        trk.update([det(k / 15, (2.0, 1.0))])
    (tr,) = trk.tracks_at(CFG.confirm_hits / 15)
    assert tr.status == TrackStatus.CONFIRMED and tr.id == 1


def test_a_tentative_track_seen_once_is_dropped_after_its_timeout():
    trk = Tracker(CFG)
    trk.update([det(0.0, (2.0, 1.0))])
    trk.update([], now=CFG.tentative_timeout_s - 0.01)
    assert len(trk.tracks_at(0.3)) == 1
    trk.update([], now=CFG.tentative_timeout_s + 0.01)
    assert trk.tracks_at(0.4) == ()


def test_a_detection_outside_the_gate_starts_a_new_track():
    trk = Tracker(CFG)
    feed(trk, lambda t: (2.0, 1.0), 0.0, 1.0)
    trk.update([det(1.0 + 1 / 15, (2.0, 1.0)), det(1.0 + 1 / 15, (-2.0, 3.0))])
    tracks = trk.tracks_at(1.1)
    assert [t.id for t in tracks] == [1, 2]
    assert np.linalg.norm(tracks[0].xy - (2.0, 1.0)) < 0.1


# ----------------------------------------------------------------------
# time
def test_tracks_at_predicts_without_changing_the_filter():
    trk = Tracker(CFG)
    t = feed(trk, lambda t: (3.0 - 0.8 * t, 1.0), 0.0, 1.0)
    before = trk.tracks_at(t)
    later = trk.tracks_at(t + 0.5)
    again = trk.tracks_at(t)
    assert np.array_equal(before[0].xy, again[0].xy) and np.array_equal(before[0].cov, again[0].cov)
    assert later[0].xy[0] < before[0].xy[0] - 0.3                 # moved on by ~0.4 m
    assert np.trace(later[0].cov) > np.trace(before[0].cov)


def test_a_late_frame_updates_at_its_own_stamp_not_at_now():
    # the person walks at 1 m/s; the frame of t = 1.0 arrives at 1.2
    a, b = Tracker(CFG), Tracker(CFG)
    feed(a, lambda t: (4.0 - t, 0.0), 0.0, 0.9333)
    feed(b, lambda t: (4.0 - t, 0.0), 0.0, 0.9333)
    a.update([det(1.0, (3.0, 0.0))])
    b.update([det(1.0, (3.0, 0.0))], now=1.2)
    ta, tb = a.tracks_at(1.2)[0], b.tracks_at(1.2)[0]
    assert np.allclose(ta.xy, tb.xy) and np.allclose(ta.cov, tb.cov)
    assert ta.xy[0] == pytest.approx(2.8, abs=0.05)              # extrapolated 0.2 s, not 3.0


def test_a_frame_older_than_the_last_update_is_not_applied():
    trk = Tracker(CFG)
    feed(trk, lambda t: (2.0, 1.0), 0.0, 1.0)
    x_before = trk.tracks_at(1.0)[0]
    trk.update([det(0.5, (2.6, 1.0))])                           # out of sequence
    x_after = trk.tracks_at(1.0)[0]
    assert np.array_equal(x_before.xy, x_after.xy)
    assert trk.stats["out_of_sequence"] == 1
    assert len(trk.tracks_at(1.0)) == 1                           # and it starts no new track


def test_a_detection_delivered_twice_updates_its_track_once():
    once, twice = Tracker(CFG), Tracker(CFG)
    for trk in (once, twice):
        feed(trk, lambda t: (2.0, 1.0), 0.0, 1.0)
    again = det(1.0, (2.0, 1.0))                                  # the last frame's detection, redelivered
    twice.update([again], now=1.0)
    twice.update([det(1.0, (2.0, 1.0)), det(1.0, (2.0, 1.0))])    # and twice in one batch
    a, b = once.tracks_at(1.0), twice.tracks_at(1.0)
    assert len(b) == 1 and np.array_equal(a[0].xy, b[0].xy) and np.array_equal(a[0].cov, b[0].cov)
    assert a[0].z_d == b[0].z_d and twice.stats["redelivered"] == 3
    assert twice.stats["updates"] == once.stats["updates"] and twice.stats["births"] == 1
    # two copies in one batch with nobody tracked yet: one track, not two
    fresh = Tracker(CFG)
    fresh.update([det(0.0, (2.0, 1.0)), det(0.0, (2.0, 1.0))], now=0.0)
    assert fresh.stats["births"] == 1 and fresh.stats["redelivered"] == 1
    # a whole batch redelivered: the detection gated out the first time is not applied the second
    a2, b2 = Tracker(CFG), Tracker(CFG)
    for trk in (a2, b2):
        feed(trk, lambda t: (2.0, 1.0), 0.0, 1.0)
    batch = [det(1.0 + 1 / 15, (2.0, 1.0)),
             Detection(stamp=1.0 + 1 / 15, xy=np.array([2.02, 1.0]), cov=np.eye(2) * 0.05**2, cameras=("y",))]
    a2.update(batch, now=1.1)
    b2.update(batch, now=1.1)
    b2.update(batch, now=1.1)
    assert b2.tracks_at(1.1)[0].z_d == a2.tracks_at(1.1)[0].z_d and b2.stats["redelivered"] == 2
    assert b2.stats["gated_out"] == a2.stats["gated_out"] == 1
    # another camera's detection at the same stamp is a new measurement and is applied
    twice.update([Detection(stamp=1.0, xy=np.array([2.01, 1.0]), cov=np.eye(2) * 0.05**2, cameras=("y",))])
    assert twice.stats["updates"] == once.stats["updates"] + 1
    assert twice.tracks_at(1.0)[0].z_d < a[0].z_d


def test_same_inputs_give_the_same_tracks():
    def run():
        trk = Tracker(CFG)
        rng = np.random.default_rng(4)
        for k in range(60):
            t = k / 15
            dets = [det(t, np.array([3 - 0.5 * t, 1.0]) + rng.normal(0, 0.05, 2)),
                    det(t, np.array([-2.0, -1 + 0.3 * t]) + rng.normal(0, 0.05, 2))]
            trk.update(dets[::-1] if k % 2 else dets, now=t)
        return trk.tracks_at(4.0)
    r1, r2 = run(), run()
    assert [t.id for t in r1] == [t.id for t in r2] == [1, 2]
    for a, b in zip(r1, r2):
        assert np.array_equal(a.xy, b.xy) and np.array_equal(a.cov, b.cov)


# ----------------------------------------------------------------------
# lifecycle: fail-safe deletion
def test_a_coasting_track_that_could_be_near_the_arm_is_kept_for_20_s():
    trk = Tracker(CFG)
    t = feed(trk, lambda t: (1.2, 0.5), 0.0, 1.0)
    ids = {trk.tracks_at(t)[0].id}
    z_d = []
    for k in range(1, 20 * 15 + 1):                     # the cameras see nothing for 20 s
        trk.update([], now=t + k / 15)
        tracks = trk.tracks_at(t + k / 15)
        assert len(tracks) == 1
        ids.add(tracks[0].id)
        z_d.append(tracks[0].z_d)
    assert ids == {1}
    assert tracks[0].status == TrackStatus.COASTING
    assert z_d[-1] > z_d[15] > z_d[0]                   # uncertainty keeps growing


def test_a_coasting_track_far_from_the_arm_is_deleted_once_meaningless():
    trk = Tracker(CFG)
    t_last = feed(trk, lambda t: (3.0 + 1.2 * t, 1.0), 0.0, 1.0)   # walking away, 4.2 m out
    gone = None
    for k in range(1, 60):
        t = t_last + k / 15
        trk.update([], now=t)
        tr = trk.tracks_at(t)
        if tr:
            assert tr[0].status == TrackStatus.COASTING or t - t_last <= CFG.coast_after_s + 1e-9
            assert tr[0].z_d <= CFG.coast_max_zd_m or np.linalg.norm(tr[0].xy) - tr[0].z_d <= 1.55
        elif gone is None:
            gone = t - t_last
    assert gone is not None and 0.3 < gone < 2.0


def test_a_track_whose_3_sigma_region_leaves_the_room_is_deleted():
    trk = Tracker(CFG, room_size_m=(10, 10, 3))
    rng = np.random.default_rng(1)
    seen_outside = []
    for k in range(90):
        t = k / 15
        x = 3.5 + 0.8 * t                                 # leaves the room at x = 5 (t = 1.9 s)
        trk.update([det(t, (x + rng.normal(0, 0.03), 0.0), 0.03)], now=t)
        seen_outside.append((x, len(trk.tracks_at(t))))
    assert all(n == 1 for x, n in seen_outside if 3.6 < x < 4.9)
    assert all(n == 0 for x, n in seen_outside if x > 5.3)


# ----------------------------------------------------------------------
# honesty of one-camera tracks (the height prior's error is shared by all frames)
@pytest.mark.parametrize("height", [1.55, 1.95])
def test_one_camera_track_covariance_covers_a_person_of_unusual_height(height):
    cams = cameras("zones/one_camera.yaml")
    cfg = TrackingConfig(person_radius_m=0.22, head_radius_m=0.22, bearing_sigma_deg=0.7,
                         incidence_sigma_deg=0.7)
    loc, trk = Localiser(cams, cfg), Tracker(cfg)
    rng = np.random.default_rng(2)
    nees = []
    for k in range(150):                                  # 10 s standing 3 m out
        t = k / 15
        p = Person((3.0, 1.0), height, 0.22)
        trk.update(loc.locate(observe(cams, [p], t, rng, 0.7)), now=t)
        if k > 15:
            tr = trk.tracks_at(t)[0]
            e = tr.xy - p.xy
            nees.append(float(e @ np.linalg.solve(tr.cov[:2, :2], e)))
    # |h - h0| = 0.2 m is 1.3 sigma of the prior: the error stays inside 3 sigma
    # although 10 s of frames would let a naive filter shrink its covariance ~12x
    assert np.mean(np.array(nees) <= 9.0) > 0.95
    assert float(np.linalg.norm(tr.xy - p.xy)) > 0.2       # the error is real (a bias, not noise)


@pytest.mark.parametrize("crouch_to,width", [(1.5, False), (1.3, False), (1.1, True), (0.9, True)])
def test_a_person_measured_standing_who_crouches_where_one_camera_sees_them_stays_covered(crouch_to, width):
    """b (the height prior's error) is a state that two cameras measure partly and that drifts only
    slowly (2 cm per root second). A person measured standing who crouches where the right camera alone
    sees them reads farther away at once; the jump is more than the confident track's gate, so a new
    track is born with the prior's spread while the old one coasts where they were. The new track's
    3 sigma holds them from its confirmation on: at 1.3 m (2.25 sigma of the prior, 0.20 m) it does,
    with the former 0.15 m (3 sigma) it did not (NEES 11); at 1.1 m neither does (docs/tracking.md)
    from the height prior alone.  With the blobs' widths (``width``) the localiser's width bound caps
    the prior for the crouching person's detections, and the new track holds them at 1.1 m and 0.9 m."""
    cams = cameras("zones/lab.yaml")
    cfg = TrackingConfig(person_radius_m=0.22, head_radius_m=0.22, bearing_sigma_deg=0.7, incidence_sigma_deg=0.7)
    loc, trk = Localiser(cams, cfg), Tracker(cfg)
    rng = np.random.default_rng(5)
    xy = np.array([1.6, -1.2])
    for k in range(60):                                   # 4 s standing (1.90 m), both cameras
        trk.update(loc.locate(observe(cams, [Person(tuple(xy), 1.90, 0.22)], k / 15, rng, 0.7)), now=k / 15)
    assert math.sqrt(trk._tracks[0].kf.P[4, 4]) < 0.2 * cfg.height_sigma_m     # the two cameras measured it
    worst_any, worst_new, confirmed = 0.0, 0.0, 0
    for k in range(60, 120):                              # crouching, the right camera alone
        t = k / 15
        trk.update(loc.locate(observe(cams[1:], [Person(tuple(xy), crouch_to, 0.22)], t, rng, 0.7, width=width)),
                   now=t)
        nees = {tr.id: float((tr.xy - xy) @ np.linalg.solve(tr.cov[:2, :2], tr.xy - xy))
                for tr in trk.tracks_at(t) if tr.status != TrackStatus.TENTATIVE}
        worst_any = max(worst_any, min(nees.values()))
        new = [v for tid, v in nees.items() if tid != 1]
        if new:
            confirmed += 1
            worst_new = max(worst_new, new[0])
    assert trk.stats["births"] == 2 and confirmed >= 50     # the crouching person's own track, confirmed
    assert worst_new <= 9.0                               # and its 3 sigma holds them
    assert worst_any <= 9.0


@pytest.mark.parametrize("height", [0.9, 0.98])
@pytest.mark.parametrize("hypothesis", [True, False])
def test_a_short_person_two_cameras_see_far_out_is_tracked_where_they_are(height, hypothesis):
    """A short person (a child, someone crouching) 4.5 m from the base, both lab cameras seeing them, no
    widths (their tops are beyond the width bound's 80 degrees). Under the standing prior alone the
    cameras' rays and the prior disagree: the detections land far out (about 7 m for 0.98 m) and the
    track, which refers them to its own height through a gain linearised there, ends up 1.1-1.7 m nearer
    than the person with a covariance that holds them in a fifth to two fifths of the frames (in the
    simulator it drifted to the base: 0.47 m tall, 0.7 m from it after 12 s, the arm stopped for good).
    With the short-person hypothesis the detections land on the person and the track holds them inside
    3 sigma (measured over seeds 1-8: within 0.33-0.67 m, NEES <= 9 in 92-100 % of the frames; nearer or
    farther: up to 0.38 m beyond them in some frames, inside Z_d)."""
    cams = cameras("zones/lab.yaml")
    cfg = TrackingConfig(person_radius_m=0.22, bearing_sigma_deg=0.7, incidence_sigma_deg=0.7,
                         short_height_m=CFG.short_height_m if hypothesis else 0.0)
    xy = np.array([-3.0, -3.4])
    for seed in (5, 7):
        loc, trk = Localiser(cams, cfg), Tracker(cfg)
        rng = np.random.default_rng(seed)
        errs, nees = [], []
        for k in range(180):                              # 12 s standing
            t = k / 15
            trk.update(loc.locate(observe(cams, [Person(tuple(xy), height, 0.22)], t, rng, 0.7)), now=t)
            tr = [x for x in trk.tracks_at(t) if x.status != TrackStatus.TENTATIVE]
            if k >= 15 and tr:
                e = tr[0].xy - xy
                errs.append(float(np.linalg.norm(e)))
                nees.append(float(e @ np.linalg.solve(tr[0].cov[:2, :2], e)))
        if hypothesis:
            assert len(errs) >= 160 and max(errs[-60:]) < 0.75
            assert np.mean(np.array(nees) <= 9.0) > 0.9
            assert trk.stats["births"] == 1
        else:                                             # the failure the hypothesis cures
            assert max(errs[-60:]) > 1.0 and np.mean(np.array(nees) <= 9.0) < 0.5


# ----------------------------------------------------------------------
# evidence on the simulator (sim.World + sim.detections)
def crossing_humans():
    from sim.spec import HumanSpec
    return [HumanSpec("a", 1.75, 0.22, path=((0, -4, -1), (10, 4, 1.5), (20, -3, 3), (30, 3, -3))),
            HumanSpec("b", 1.62, 0.22, path=((0, 3, -4), (12, -2, 4), (30, 2.5, -2))),
            HumanSpec("c", 1.88, 0.22, path=((0, -3, 3), (15, 3, -2.5), (30, -3, -3)))]


def test_two_cameras_three_people_crossing_for_30_s():
    r = run_sim("zones/lab.yaml", crossing_humans(), 30.0, seed=0)
    print("two cameras:", r.score.line())
    assert r.score.objects > 2000
    assert r.score.recall >= 0.95
    assert r.score.id_switches <= 1
    assert r.score.rmse_m <= 0.15
    assert r.score.coverage_3sigma >= 0.95


def test_one_camera_three_people_crossing_for_30_s_with_honest_uncertainty():
    r = run_sim("zones/one_camera.yaml", crossing_humans(), 30.0, seed=0)
    print("one camera:", r.score.line())
    assert r.score.recall >= 0.9
    assert r.score.rmse_m <= 0.4
    assert r.score.coverage_3sigma >= 0.95


def test_person_hidden_behind_the_arm_for_a_second_coasts_and_keeps_its_id():
    from sim.spec import HumanSpec
    # one camera in front of the arm (x = 0.35); the arm's column hides |y| < ~0.5 at x = -2
    h = HumanSpec("p", 1.75, 0.22, path=((0, -2.0, -2.0), (2.0, -2.0, -2.0), (7.0, -2.0, 2.0)))
    r = run_sim("zones/one_camera.yaml", [h], 7.5, arm_task="idle", within_m=None)
    blind = [t for t, _, _, n in r.history if n == 0 and 2.5 < t < 7.0]
    # the longest run of cycles without any blob
    runs, cur, prev = [], [], None
    for t in blind:
        cur = cur + [t] if prev is not None and t - prev < 0.05 else [t]
        runs.append(cur)
        prev = t
    longest = max(runs, key=len)
    assert longest[-1] - longest[0] >= 0.9
    ids = set()
    coasted = False
    for t, truth, tracks, _ in r.history:
        if t < 2.5:
            continue
        conf = [tr for tr in tracks if tr.status != TrackStatus.TENTATIVE]
        assert len(conf) >= 1, f"no track at t={t:.2f}"
        ids.update(tr.id for tr in conf)
        if longest[0] + 0.3 < t < longest[-1]:
            coasted |= all(tr.status == TrackStatus.COASTING for tr in conf)
    assert coasted
    assert ids == {1}
    t, truth, tracks, _ = r.history[-1]
    assert np.linalg.norm(tracks[0].xy - truth["p"]) < 0.5


def test_person_walking_out_of_the_room_is_deleted():
    from sim.spec import HumanSpec
    h = HumanSpec("p", 1.75, 0.22, path=((0, 2.0, 0.5), (2.0, 2.0, 0.5), (6.0, 7.0, 0.5)))
    r = run_sim("zones/lab.yaml", [h], 9.0, within_m=None)
    t_exit = 2.0 + 3.0 / 1.25                                  # crosses x = 5 at 4.4 s
    inside = [(t, tracks) for t, truth, tracks, _ in r.history if 2.0 < t < t_exit - 0.2]
    assert all(len([x for x in tr if x.status != TrackStatus.TENTATIVE]) == 1 for _, tr in inside)
    gone = [t for t, _, tracks, _ in r.history if t > t_exit and not tracks]
    assert gone and gone[0] - t_exit < 2.5
    assert all(not tracks for t, _, tracks, _ in r.history if t > gone[0])
    print(f"deleted {gone[0] - t_exit:.2f} s after leaving the room")


def test_person_standing_next_to_the_arm_for_20_s_is_never_deleted():
    from sim.spec import HumanSpec
    h = HumanSpec("p", 1.75, 0.22, path=((0, 1.1, 0.6),))
    r = run_sim("zones/lab.yaml", [h], 22.0, within_m=None)
    ids = set()
    for t, truth, tracks, _ in r.history:
        if t < 1.5:
            continue
        conf = [tr for tr in tracks if tr.status != TrackStatus.TENTATIVE]
        assert len(conf) == 1, f"t={t:.2f}: {len(conf)} tracks"
        ids.add(conf[0].id)
        assert np.linalg.norm(conf[0].xy - truth["p"]) < 0.3
    assert ids == {1}


def test_top_down_plot_draws_tracks_with_their_3_sigma_ellipses(tmp_path):
    from safetyd.tracking_plot import ellipse_points, plot_top_down
    cov = np.array([[0.09, 0.0], [0.0, 0.01]])
    e = ellipse_points((1.0, 2.0), cov)
    assert np.allclose(np.max(e, axis=0), (1.0 + 0.9, 2.0 + 0.3), atol=1e-2)
    trk = Tracker(CFG)
    t = feed(trk, lambda t: (3.0 - t, 1.0), 0.0, 1.0)
    out = plot_top_down(tmp_path / "top.png", cameras=cameras("zones/lab.yaml"),
                        truth={"p": np.array([[3.0, 1.0], [2.0, 1.0]])}, tracks=[(t, trk.tracks_at(t))])
    assert out.stat().st_size > 10_000


def test_a_track_last_seen_far_from_the_arm_is_dropped_after_coast_max_s_whatever_its_z_d():
    # walking about 3 m out, then unseen: its Z_d never makes it "meaningless and unreachable"
    # in time, but negative evidence (the cameras cover the cell) drops it after coast_max_s
    trk = Tracker(CFG)
    t_last = feed(trk, lambda t: (2.9, 0.3 * t), 0.0, 1.0)
    alive = []
    for k in range(1, 8 * 15):
        t = t_last + k / 15
        trk.update([], now=t)
        alive.append((t - t_last, len(trk.tracks_at(t))))
    assert all(n == 1 for dt, n in alive if dt < CFG.coast_max_s - 0.1)
    assert all(n == 0 for dt, n in alive if dt > CFG.coast_max_s + 0.1)


# ----------------------------------------------------------------------
# negative evidence near the arm (safetyd.line_of_sight)
def _column(x, y, top=2.0, r=0.15):
    from safetyd.types import LinkState
    z = np.zeros(3)
    return LinkState("column", np.array([x, y, 0.0]), np.array([x, y, top]), r, z, z)


@pytest.fixture(scope="module")
def one_cam():
    from safetyd.camera.fisheye import FisheyeCamera
    from safetyd.config import load_zones
    return FisheyeCamera.from_config(load_zones("zones/one_camera.yaml").cameras[0])     # at (0.35, 0, 0.45)


def test_line_of_sight_is_blocked_by_links_and_people_and_gives_nothing_on_bad_input(one_cam):
    from safetyd.line_of_sight import LineOfSight
    los = LineOfSight([one_cam], body_heights_m=(1.05, 1.58))
    name = one_cam.name
    los.update([_column(0.95, 0.0)], [name])
    assert not los.sees((1.55, 0.0))            # the column stands on the sight line
    assert los.sees((0.35, 1.2))                # a quarter turn away it does not
    assert los.sees((1.55, 0.6))                # beside it, past 0.15 m + the margin
    assert not los.sees_disc((1.8, 0.6), 0.8)   # a disc reaching into the column's shadow
    assert los.sees_disc((0.35, 1.6), 0.5)      # one in the open
    los.update([], [name], people=[((0.35, 1.0), 0.25, 1.75)])
    assert not los.sees((0.35, 2.0))            # hidden behind a person seen there
    assert los.sees((0.35, 1.0))                # that person's own place is not hidden by them
    los.update([_column(0.95, 0.0)], [])        # no ready camera: no evidence at all
    assert not los.sees((0.35, 1.2)) and not los.sees_disc((0.35, 1.6), 0.1)
    bad = _column(0.95, 0.0)
    bad.b[2] = float("nan")
    los.update([bad], [name])                   # a non-finite link: no evidence either
    assert not los.sees((0.35, 1.2))


def test_the_marks_small_balls_hide_no_one_but_a_ball_the_size_of_a_head_does(one_cam):
    """The end-effector mark's 3 cm spheres are arm links for the distances (collision spheres), not
    occluders: with the 5 cm margin each would block like an 8 cm ball, and in a pixel campaign run the
    stopped arm kept a cell it shaded "possibly occupied" for good (c4-0012: STOP unseen_space from
    11.9 s to the end, nobody in the room).  A bigger ball still hides what is behind it."""
    from safetyd.line_of_sight import MIN_OCCLUDING_BALL_RADIUS_M, LineOfSight
    from safetyd.types import LinkState
    from safetyd.unseen_space import UnseenSpace
    los = LineOfSight([one_cam], body_heights_m=(1.05, 1.58))
    target = np.array([1.55, 0.0])
    cam = np.asarray(one_cam.position_B, float)
    # a ball on the sight line to the person's 1.05 m and 1.58 m points: at each, a third of the way
    on_line = [cam + (np.r_[target, h] - cam) / 3 for h in (1.05, 1.58)]
    def balls(r):
        return [LinkState(f"b{i}", p.copy(), p.copy(), r, np.zeros(3), np.zeros(3)) for i, p in enumerate(on_line)]
    los.update(balls(0.03), [one_cam.name])
    assert los.sees(tuple(target))
    los.update(balls(MIN_OCCLUDING_BALL_RADIUS_M + 0.06), [one_cam.name])
    assert not los.sees(tuple(target))
    # the unseen space alike, and the balls still have their stand-ins (they are the arm)
    us = UnseenSpace([one_cam], person_height_m=1.75, person_radius_m=0.25, speed_mps=2.0)
    small = us.seen_by_each(balls(0.03), [one_cam.name])
    big = us.seen_by_each(balls(0.1), [one_cam.name])
    k = int(np.argmin(np.hypot(*(us.watched_xy - target).T)))
    assert small[0, k] and not big[0, k]


def _walk_then_vanish(trk, clear):
    """Walked to 0.9 m from the arm's axis, then no detections for 10 s."""
    t = feed(trk, lambda t: (3.0 - 1.05 * t, 0.3), 0.0, 2.0)
    trk.set_line_of_sight(clear)
    alive = []
    for k in range(1, 151):
        trk.update([], now=t + k / 15.0)
        alive.append(bool(trk.tracks_at(t + k / 15.0)))
    return t, alive


def test_a_coasting_track_near_the_arm_goes_only_once_all_it_could_reach_was_seen_empty():
    asked = []

    def clear(xy, radius):
        asked.append((tuple(np.round(xy, 2)), radius))
        return True

    trk = Tracker(CFG)
    t, alive = _walk_then_vanish(trk, clear)
    assert alive[0]
    gone = (alive.index(False) + 1) / 15.0           # unseen > coast_after_s + coast_visible_s, seen all along
    assert CFG.coast_after_s + CFG.coast_visible_s <= gone <= CFG.coast_after_s + CFG.coast_visible_s + 0.1
    # asked about the place it was last seen, with a reach growing at coast_reach_speed_mps
    assert all(np.hypot(xy[0] - 0.9, xy[1] - 0.3) < 0.15 for xy, _ in asked)
    growth = (asked[-1][1] - asked[0][1]) / ((len(asked) - 1) / 15.0)
    assert growth == pytest.approx(CFG.coast_reach_speed_mps, rel=1e-6)


@pytest.mark.parametrize("pattern", ["never", "once"])
def test_a_coasting_track_near_the_arm_is_kept_once_any_place_it_could_reach_went_unseen(pattern):
    calls = [0]

    def clear(xy, radius):
        calls[0] += 1
        return pattern == "once" and calls[0] != 3    # seen, seen, one unseen moment, then seen again
    trk = Tracker(CFG)
    _, alive = _walk_then_vanish(trk, clear)
    assert all(alive)                                 # fail-safe: kept until seen again


def test_with_unseen_space_a_coasting_track_whose_reach_went_unseen_is_handed_over_after_coast_max_s():
    """Campaign F4: an orphan last seen near the arm whose reach went unseen once held STOP while its Z_d
    grew over the whole cell. With the unseen space on, the tracker deletes it after coast_max_s and hands
    its reach (where it was last seen, Z_d then + coast_reach_speed_mps x the time unseen) to the unseen
    space, which keeps only the unseen places of it (tests/test_unseen_space.py)."""
    trk = Tracker(CFG)
    trk.hand_over_to_unseen = True
    t, alive = _walk_then_vanish(trk, lambda xy, radius: False)
    gone = (alive.index(False) + 1) / 15.0
    assert CFG.coast_max_s < gone <= CFG.coast_max_s + 0.1
    (xy, reach), = trk.pop_handed_over()
    assert np.hypot(xy[0] - 0.9, xy[1] - 0.3) < 0.15
    assert reach == pytest.approx(0.2 + CFG.coast_reach_speed_mps * gone, abs=0.25)   # Z_d at the last hit ~0.2 m
    assert trk.pop_handed_over() == [] and trk.stats["handed_over"] == 1 and all(not a for a in alive[int(gone * 15):])


def _coast_until_gone(trk, t, clear=None, hz=15.0, max_s=10.0):
    if clear is not None:
        trk.set_line_of_sight(clear)
    for k in range(1, int(max_s * hz) + 1):
        trk.update([], now=t + k / hz)
        if not trk.tracks_at(t + k / hz):
            return k / hz
    return None


@pytest.mark.parametrize("hand_over", [True, False])
def test_a_track_last_seen_near_the_arm_walking_away_fast_is_handed_over_not_dropped(hand_over):
    """A review found the Z_d rule (meaningless and cannot reach the arm within 3 sigma) running before
    the near-arm rules: a person last seen near the arm walking away fast was deleted once the filter
    said they could not come back, while the hand-over's reach (coast_reach_speed_mps in any direction)
    still covered the arm. With the unseen space on, the near-arm rules decide such a track."""
    trk = Tracker(CFG)
    trk.hand_over_to_unseen = hand_over
    t = feed(trk, lambda t: (1.0 + 2.0 * t, 0.0), 0.0, 0.6)          # near the arm, leaving at 2 m/s
    gone = _coast_until_gone(trk, t, clear=lambda xy, radius: False)  # then nowhere in view
    assert gone is not None
    if hand_over:
        assert CFG.coast_max_s < gone <= CFG.coast_max_s + 0.1
        (xy, reach), = trk.pop_handed_over()
        assert np.hypot(xy[0], xy[1]) - reach < trk.arm_reach_m           # the reach covers the arm
        assert trk.stats["deleted"] == 0 and trk.stats["handed_over"] == 1
    else:                                                           # no unseen space: the Z_d rule as before
        assert gone < CFG.coast_max_s and trk.stats["deleted"] == 1 and trk.pop_handed_over() == []


@pytest.mark.parametrize("heading", ["in", "out"])
def test_a_track_last_seen_away_from_the_arm_heading_in_is_handed_over_after_coast_max_s(heading):
    """The review's other deletion finding: a track last seen a little beyond "near the arm" was dropped
    after coast_max_s whatever its heading, so someone walking in whom no camera saw again was forgotten
    while their prediction was already past the arm. With the unseen space on, such a track's predicted
    3-sigma region, where it reaches the arm, is handed over instead; one heading away is dropped."""
    trk = Tracker(CFG)
    trk.hand_over_to_unseen = True
    v = -1.0 if heading == "in" else 1.0
    t = feed(trk, lambda t: (4.0 + v * t if heading == "in" else 2.6 + v * t, 0.0), 0.0, 1.4)
    last, z_last = trk.tracks_at(t)[0].xy, trk._tracks[0].z_last
    assert np.hypot(*last) > trk.arm_reach_m + CFG.person_radius_m + CFG.coast_keep_near_m   # not "near"
    gone = _coast_until_gone(trk, t)
    handed = trk.pop_handed_over()
    if heading == "in":
        assert CFG.coast_max_s - 1e-9 <= gone <= CFG.coast_max_s + 0.1, gone
        (xy, reach), = handed                                        # the reach, as every hand-over
        assert np.allclose(xy, last, atol=0.01)
        assert reach == pytest.approx(z_last + CFG.coast_reach_speed_mps * gone, abs=0.01)
        assert np.hypot(*xy) - reach < trk.arm_reach_m
        assert trk.stats["handed_over_far"] == 1 and trk.stats["deleted"] == 0
    else:                                      # (dropped by the Z_d rule once it cannot come back, or at coast_max_s)
        assert gone <= CFG.coast_max_s + 0.1
        assert handed == [] and trk.stats["deleted"] == 1 and trk.stats["handed_over_far"] == 0


def test_the_far_hand_over_needs_the_unseen_space_and_a_region_that_reaches_the_arm():
    # without the unseen space nothing is handed over (the daemon would FAULT on a hand-over with
    # nowhere to go): the track walking in is dropped after coast_max_s, as before
    off = Tracker(CFG)
    t = feed(off, lambda t: (4.0 - t, 0.0), 0.0, 1.4)
    assert _coast_until_gone(off, t) == pytest.approx(CFG.coast_max_s, abs=0.1)
    assert off.pop_handed_over() == [] and off.stats["deleted"] == 1
    # a slow filter (small Z_d) heading away in a large room: still alive at coast_max_s, its region
    # does not reach the arm, dropped; the same filter heading in is handed over
    cfg = TrackingConfig(max_accel_mps2=0.3)
    for v, handed in ((1.0, 0), (-1.0, 1)):
        trk = Tracker(cfg, room_size_m=(30, 30, 3))
        trk.hand_over_to_unseen = True
        t = feed(trk, lambda t, v=v: ((2.7 if v > 0 else 4.2) + v * t, 0.0), 0.0, 1.4)
        gone = _coast_until_gone(trk, t)
        assert gone == pytest.approx(cfg.coast_max_s, abs=0.1)
        assert len(trk.pop_handed_over()) == handed == trk.stats["handed_over_far"]
        assert trk.stats["deleted"] == 1 - handed


def test_a_track_last_seen_near_the_arm_whose_filter_runs_out_of_the_room_is_handed_over():
    """The room rule (3 sigma wholly beyond a wall) deleted a track last seen near the arm whose filter
    ran off at 4 m/s, though the person could have turned back; with the unseen space on it is handed
    over like the other near-arm rules."""
    for hand_over in (True, False):
        trk = Tracker(CFG, room_size_m=(6, 6, 3))
        trk.hand_over_to_unseen = hand_over
        t = feed(trk, lambda t: (0.8 + 4.0 * t, 0.0), 0.0, 0.4)
        tr = trk._tracks[0]
        assert trk._near_arm(tr)
        gone = _coast_until_gone(trk, t, clear=lambda xy, r: False)
        assert gone is not None and gone < 1.0                       # the filter leaves the 6 m room fast
        handed = trk.pop_handed_over()
        if hand_over:                       # where they were last seen, grown at walking speed from then on
            (xy, reach), = handed
            assert xy == tr.last_xy and reach == pytest.approx(tr.z_last + CFG.coast_reach_speed_mps * gone, abs=1e-6)
            assert trk.stats["handed_over"] == 1 and trk.stats["deleted"] == 0
        else:
            assert handed == [] and trk.stats["deleted"] == 1


def test_a_track_seen_clear_is_dropped_not_handed_over_and_none_is_without_unseen_space():
    trk = Tracker(CFG)
    trk.hand_over_to_unseen = True
    _walk_then_vanish(trk, lambda xy, radius: True)                 # dropped on the cameras' evidence
    assert trk.pop_handed_over() == [] and trk.stats["handed_over"] == 0
    trk = Tracker(CFG)                                             # the default: kept until seen again
    _, alive = _walk_then_vanish(trk, lambda xy, radius: False)
    assert all(alive) and trk.pop_handed_over() == []


def test_closed_form_gate_and_z_d_match_the_matrix_formulas():
    """The gate (d^2, ln det S) and Z_d are computed in closed form for speed;
    they must agree with the textbook y^T S^-1 y, ln det S and eigvalsh."""
    from safetyd.tracking import _gate, _z_d
    rng = np.random.default_rng(3)
    for _ in range(200):
        A = rng.normal(size=(5, 5))
        P = A @ A.T + 1e-6 * np.eye(5)
        x = rng.normal(size=5)
        n = int(rng.integers(1, 6))
        H2 = np.zeros((n, 2, 5))
        H2[:, 0, 0] = H2[:, 1, 1] = 1.0
        H2[:, :, 4] = rng.normal(size=(n, 2))
        L = rng.normal(size=(n, 2, 2))
        R2 = L @ L.transpose(0, 2, 1) + 1e-8 * np.eye(2)
        z2 = rng.normal(size=(n, 2)) * 3.0
        d2, log_det = _gate(x, P, z2, H2, R2)
        for j in range(n):
            S = H2[j] @ P @ H2[j].T + R2[j]
            y = z2[j] - H2[j] @ x
            assert d2[j] == pytest.approx(float(y @ np.linalg.inv(S) @ y), rel=1e-9)
            assert log_det[j] == pytest.approx(math.log(np.linalg.det(S)), rel=1e-9, abs=1e-12)
        Pxy = P[:2, :2] * 10.0 ** rng.uniform(-6, 2)
        assert _z_d(Pxy) == pytest.approx(3.0 * math.sqrt(np.linalg.eigvalsh(Pxy)[-1]), rel=1e-12)
    assert _z_d(np.zeros((2, 2))) == 0.0
    assert _z_d(np.diag([4.0, 1.0])) == 6.0


def test_a_repeated_prediction_is_reused_until_the_filter_changes():
    tr = Tracker(TrackingConfig())
    tr.update([Detection(stamp=0.0, xy=np.array([2.0, 0.0]), cov=0.01 * np.eye(2), cameras=("left",))])
    t = tr._tracks[0]
    x1, P1 = tr._predicted(t, 0.5)
    x2, P2 = tr._predicted(t, 0.5)
    assert x2 is x1 and P2 is P1                              # the same cycle: reused
    tr.update([Detection(stamp=0.4, xy=np.array([2.1, 0.0]), cov=0.01 * np.eye(2), cameras=("left",))])
    x3, _ = tr._predicted(t, 0.5)
    assert x3 is not x1 and abs(x3[0] - x1[0]) > 0.05        # a new update: predicted afresh


def test_sees_disc_answers_as_sees_and_inside_arm_asked_of_each_sample():
    """sees_disc tests all its samples at once; it must agree with the
    per-sample definition (every sample inside the arm or seen) everywhere,
    including discs at the edge of the view, around people and the arm."""
    from safetyd.camera.fisheye import FisheyeCamera
    from safetyd.config import load_zones
    from safetyd.line_of_sight import _RINGS, LineOfSight
    cams = [FisheyeCamera.from_config(c) for c in load_zones("zones/lab.yaml").cameras]
    los = LineOfSight(cams, body_heights_m=(1.05, 1.58))
    rng = np.random.default_rng(5)
    answers = []
    for _ in range(300):
        links = [_column(*rng.uniform(-1.0, 1.0, 2), top=rng.uniform(0.5, 2.0), r=rng.uniform(0.05, 0.3))
                 for _ in range(int(rng.integers(0, 4)))]
        people = [(tuple(rng.uniform(-3, 3, 2)), 0.25, 1.75) for _ in range(int(rng.integers(0, 4)))]
        ready = [c.name for c in cams if rng.random() < 0.8]
        los.update(links, ready, people)
        c, radius = rng.uniform(-4, 4, 2), rng.uniform(0.0, 1.5)
        samples = [(c[0] + f * radius * math.cos(2 * math.pi * k / n), c[1] + f * radius * math.sin(2 * math.pi * k / n))
                   for f, n in _RINGS for k in range(n)]
        reference = bool(ready) and all(los.inside_arm(p) or los.sees(p) for p in samples)
        assert los.sees_disc(c, radius) == reference
        answers.append(reference)
    assert 0.2 < np.mean(answers) < 0.8           # both answers are exercised


@pytest.mark.parametrize("hand_over", [False, True])
def test_a_coasting_track_picked_up_far_from_the_arm_hands_its_person_over(hand_over):
    """A person hidden next to the arm: their coasting track's gate grows to take in anyone, and someone
    walking in 3.5 m away is assigned to it. Where the hidden person could be is handed to the unseen
    space before the track moves away (a review found them then tracked by nobody); without an unseen
    space (hand_over off) nothing changes."""
    trk = Tracker(TrackingConfig())
    trk.hand_over_to_unseen = hand_over
    t = feed(trk, lambda t: (1.2, 0.0), 0.0, 2.0)
    trk.set_line_of_sight(lambda xy, r: False)                # now hidden behind the column
    for k in range(1, 31):
        trk.update([], now=t + k / 15)
    t += 2.0
    assert [tr.status for tr in trk.tracks_at(t)] == [TrackStatus.COASTING]
    for k in range(1, 16):                                     # someone else, seen, 3.5 m from the hidden one
        tk = t + k / 15
        trk.update([det(tk, (-2.5, 2.5))], now=tk)
    handed = trk.pop_handed_over()
    if not hand_over:
        assert handed == [] and trk.stats["handed_over_on_pickup"] == 0
        return
    assert len(handed) == 1 and trk.stats["handed_over_on_pickup"] == 1
    (x, y), reach = handed[0]
    assert (x, y) == pytest.approx((1.2, 0.0), abs=0.05)
    assert reach == pytest.approx(trk.cfg.coast_reach_speed_mps * (2.0 + 1 / 15), abs=0.3)   # + Z_d at the last hit


def test_a_person_seen_again_where_they_were_hidden_is_not_handed_over():
    trk = Tracker(TrackingConfig())
    trk.hand_over_to_unseen = True
    t = feed(trk, lambda t: (1.2, 0.0), 0.0, 2.0)
    trk.set_line_of_sight(lambda xy, r: False)
    for k in range(1, 16):
        trk.update([], now=t + k / 15)
    t += 1.0
    feed(trk, lambda t: (1.25, 0.1), t + 1 / 15, t + 1.0)      # out from behind the column, a step away
    assert trk.pop_handed_over() == [] and len(trk.tracks_at(t + 1.0)) == 1


# ----------------------------------------------------------------------
# detections with another height prior's mean (the localiser's width bound)
def _biased(t, p, h_true, h0, B, R_noise):
    """The noise-free LocatedDetection of a person at p whose prior mean was h0:
    (x, y, h) = (p, h_true) + B (h0 - h_true)."""
    from safetyd.localisation import LocatedDetection
    b = h0 - h_true
    xyh = np.array([p[0], p[1], h_true]) + B * b
    return LocatedDetection(stamp=t, xy=xyh[:2], cov=R_noise[:2, :2] + np.outer(B[:2], B[:2]) * 0.04,
                            cameras=("front",), height_m=float(xyh[2]), h0=h0, R_noise=R_noise, B=B)


@pytest.mark.parametrize("h0_later", [1.75, 1.2, 2.1])
def test_a_detection_is_referred_to_its_track_s_own_prior_mean(h0_later):
    # a track born from a detection with the prior mean 1.75 m, then fed the same person's detections made
    # with another mean: referred to the track's h0, they are the same measurements, so the same track
    B = np.array([0.8, 0.3, 0.1])
    R_noise = np.diag([0.02, 0.02, 0.01]) ** 2
    walk = lambda t: (3.0 - 0.5 * t, 1.0 + 0.2 * t)  # noqa: E731
    runs = {}
    for h0 in (1.75, h0_later):
        trk = Tracker(CFG)
        for k in range(31):
            t = k / 15.0
            trk.update([_biased(t, walk(t), 1.45, 1.75 if k == 0 else h0, B, R_noise)], now=t)
        (tr,) = trk.tracks_at(2.0)
        runs[h0] = tr
    a, b = runs[1.75], runs[h0_later]
    assert a.id == b.id == 1
    assert np.allclose(a.xy, b.xy, atol=1e-9) and np.allclose(a.cov, b.cov, atol=1e-12)
    assert a.height_m == pytest.approx(b.height_m, abs=1e-9)


def test_a_track_born_from_a_capped_detection_keeps_its_prior_mean():
    B = np.array([0.8, 0.3, 1.0])          # one camera: the height is the prior's, b is not observed
    R_noise = np.diag([0.02, 0.02, 0.01]) ** 2
    trk = Tracker(CFG)
    for k in range(4):
        trk.update([_biased(k / 15.0, (1.2, 0.4), 1.0, 1.25, B, R_noise)], now=k / 15.0)
    (tr,) = trk.tracks_at(0.2)
    # born with h0 1.25: its position is the capped detection's; the height it reports (the capsule that
    # proximity and the zones use) is not lowered by the width bound: the blob may be a standing person's
    assert np.hypot(*(tr.xy - (np.array([1.2, 0.4]) + B[:2] * 0.25))) < 0.02
    assert tr.height_m == pytest.approx(CFG.person_height_m, abs=1e-9)


def test_a_one_camera_track_re_bases_on_a_capped_detection_and_only_downward():
    # born uncapped (b never measured: one camera), then the width bound caps the prior at 1.2 m: the track
    # moves to where a track born with that mean would be, nearer the camera, and a later uncapped
    # detection does not move it back
    B = np.array([1.6, 0.2, 1.0])
    R_noise = np.diag([0.02, 0.02, 0.01]) ** 2
    p, h_true = (1.0, 0.2), 1.0
    trk = Tracker(CFG)
    for k in range(10):
        trk.update([_biased(k / 15.0, p, h_true, 1.75, B, R_noise)], now=k / 15.0)
    far = trk.tracks_at(0.6)[0].xy.copy()
    assert np.hypot(*(far - (np.array(p) + B[:2] * 0.75))) < 0.02           # read 1.2 m too far out
    for k in range(10, 20):
        trk.update([_biased(k / 15.0, p, h_true, 1.2, B, R_noise)], now=k / 15.0)
    (tr,) = trk.tracks_at(1.27)
    assert trk.stats["rebased"] == 1 and tr.id == 1
    assert np.hypot(*(tr.xy - (np.array(p) + B[:2] * 0.2))) < 0.02           # as if born with h0 1.2
    assert tr.height_m == pytest.approx(CFG.person_height_m, abs=1e-9)      # the capsule is not shortened
    for k in range(20, 30):
        trk.update([_biased(k / 15.0, p, h_true, 1.75, B, R_noise)], now=k / 15.0)
    assert trk.stats["rebased"] == 1
    assert np.hypot(*(trk.tracks_at(2.0)[0].xy - (np.array(p) + B[:2] * 0.2))) < 0.02


def test_one_or_two_widened_blobs_in_a_row_do_not_re_base_a_standing_person():
    # a ghost joined to a standing person's blob for a frame or two (capped means of 1.0 and 1.1 m) must
    # not move their track for good: re-basing needs REBASE_DETECTIONS in a row
    B = np.array([1.5, 0.4, 1.0])
    R_noise = np.diag([0.02, 0.02, 0.01]) ** 2
    p = (2.0, 0.5)
    trk = Tracker(CFG)
    for k in range(40):
        h0 = 1.0 if k in (20, 21) else 1.1 if k == 30 else 1.75
        trk.update([_biased(k / 15.0, p, 1.75, h0, B, R_noise)], now=k / 15.0)
    (tr,) = trk.tracks_at(39 / 15.0)
    assert trk.stats["rebased"] == 0
    assert np.hypot(*(tr.xy - p)) < 0.02


def test_the_height_added_back_gives_way_to_a_measured_height():
    # born capped at 1.2 m (the capsule reported at the standing prior), then two cameras measure the height
    # (B_h far from 1): the reported height follows the measurement, not prior + what the cap took off
    R_noise = np.diag([0.02, 0.02, 0.01]) ** 2
    trk = Tracker(CFG)
    for k in range(3):
        trk.update([_biased(k / 15.0, (1.2, 0.4), 1.0, 1.2, np.array([0.8, 0.3, 1.0]), R_noise)], now=k / 15.0)
    assert trk.tracks_at(0.2)[0].height_m == pytest.approx(CFG.person_height_m, abs=1e-6)
    for k in range(3, 60):
        trk.update([_biased(k / 15.0, (1.2, 0.4), 1.0, 1.2, np.array([0.1, 0.05, 0.1]), R_noise)], now=k / 15.0)
    assert abs(trk.tracks_at(4.0)[0].height_m - 1.0) < 0.1


def test_only_a_capped_detection_re_bases_a_track():
    # a track whose height estimate is above the prior's mean (b partly measured, still mostly prior) fed
    # uncapped detections: nothing says the person is shorter, so no re-base (camera-noise once was: a
    # standing person's track pulled from 1.86 m to the prior, nearer, and the arm stayed in SLOW)
    B = np.array([1.5, 0.4, 1.0])
    R_noise = np.diag([0.02, 0.02, 0.01]) ** 2
    trk = Tracker(CFG)
    trk.update([_biased(0.0, (2.0, 0.5), 1.75, 1.75, B, R_noise)], now=0.0)
    trk._tracks[0].kf.x[4, 0] = -0.15                     # height estimate 1.90 m, P_bb still the prior's
    for k in range(1, 10):
        trk.update([_biased(k / 15.0, (2.0, 0.5), 1.75, 1.75, B, R_noise)], now=k / 15.0)
    assert trk.stats["rebased"] == 0


def test_a_track_whose_height_two_cameras_measured_is_not_re_based():
    # b measured (the height row, B_h far from 1): the cap does not override a measured height
    B = np.array([0.4, 0.1, 0.2])
    R_noise = np.diag([0.02, 0.02, 0.01]) ** 2
    trk = Tracker(CFG)
    for k in range(30):
        trk.update([_biased(k / 15.0, (2.0, 1.0), 1.7, 1.75, B, R_noise)], now=k / 15.0)
    assert trk._tracks[0].kf.P[4, 4] < REBASE_MIN_VAR_SHARE * CFG.height_sigma_m ** 2
    before = trk.tracks_at(2.0)[0].xy.copy()
    for k in range(31, 37):            # capped twice as many times in a row as a re-base needs
        trk.update([_biased(k / 15.0, (2.0, 1.0), 1.7, 1.2, B, R_noise)], now=k / 15.0)
    assert trk.stats["rebased"] == 0
    assert np.hypot(*(trk.tracks_at(36 / 15.0)[0].xy - before)) < 0.02
