"""The supervisor's state machine: priorities, hysteresis, dwell, restart policies, reset, REORIENT, faults."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from helpers_supervisor import PERSON_R, Z_D, cfg_from, inputs, person, pole_link, x_for_separation
from safetyd import ssm
from safetyd.arm_model import ArmModel
from safetyd.supervisor import Supervisor, SupervisorInputs
from safetyd.types import CameraHealth, CommandMode, JointState, Reason, State, TrackStatus

ARM = ArmModel.load("pa10")
# zones/lab.yaml without its fixed zones; pole link at rest, v_h 1.6, T_r 0.1, Z_d 0.05:
K = 1.6 * 0.10 + 0.10 + 0.05 + 0.02          # S_p(0) = 0.33
SP1 = K + 1.6 * 0.30 + 0.20                  # S_p(1) = 1.01
W = SP1 + 1.0                                # warning distance 2.01
H = 0.10                                     # hysteresis


class Driver:
    """Steps one supervisor through time; people given by their separation S from the pole."""

    def __init__(self, **sections):
        sections.setdefault("zones", [])
        self.cfg = cfg_from(**sections)
        self.sup = Supervisor(self.cfg, ARM)
        self.t = 0.0
        self.st = self.sup.initial_state(0.0)
        self.events = []

    def step(self, S=None, dt=0.05, tracks=None, **kw):
        self.t += dt
        if tracks is None:
            tracks = () if S is None else (person(x_for_separation(S)),)
        d = self.sup.step(self.st, inputs(self.cfg, self.t, tracks, **kw))
        self.st = d.state
        self.events += d.events
        return d

    def hold(self, seconds, S=None, dt=0.05, **kw):
        d = None
        for _ in range(int(round(seconds / dt))):
            d = self.step(S, dt, **kw)
        return d


def started(**sections) -> Driver:
    r = Driver(**sections)
    d = r.step()
    assert d.state.state == State.RUN
    return r


# ---------------------------------------------------------------- startup
def test_startup_holds_until_every_required_camera_is_ready_then_runs():
    r = Driver()
    d = r.step(cams={"left": CameraHealth("left", 0.05, 1, False, rebuilding=True)})
    assert d.state.state == State.STARTUP and d.command.mode == CommandMode.HOLD and d.command.speed_scale == 0
    d = r.step(stamps={"right": None})                  # a camera never seen yet: still starting, not a fault
    assert d.state.state == State.STARTUP
    d = r.step()
    assert d.state.state == State.RUN and d.command.mode == CommandMode.MOVE and d.command.speed_scale == 1.0
    assert [(e.from_state, e.to_state, e.reason) for e in d.events] == [("STARTUP", "RUN", "clear")]


def test_startup_is_left_only_after_the_inputs_settle_for_startup_settle_s():
    r = Driver(health={"startup_settle_s": 0.5})
    states = [r.step(dt=0.05).state.state for _ in range(12)]     # every input healthy from the first cycle
    assert states[:10] == [State.STARTUP] * 10                      # 0.05 .. 0.50 s: still settling
    assert states[11] == State.RUN
    r = Driver(health={"startup_settle_s": 0.5})
    for _ in range(6):
        r.step(dt=0.05)
    d = r.step(cams={"left": CameraHealth("left", 0.35, 350, False, rebuilding=True)})  # a camera drops back
    assert d.state.state == State.STARTUP
    assert [r.step(dt=0.05).state.state for _ in range(9)] == [State.STARTUP] * 9     # the settle restarts


def test_startup_with_invalid_input_faults_and_with_a_close_person_stops():
    r = Driver()
    assert r.step(tracks=(person(float("nan")),)).state.state == State.FAULT
    r = Driver()
    d = r.step(S=0.2)
    assert d.state.state == State.STOP and d.reason == Reason.PROTECTIVE_DISTANCE


# ---------------------------------------------------------------- SSM levels
def test_warning_distance_slows_to_the_ssm_scale_and_protective_distance_stops():
    r = started()
    assert r.step(S=W + 0.05).state.state == State.RUN
    d = r.step(S=W - 0.05)
    assert d.state.state == State.SLOW and d.reason == Reason.WARNING_DISTANCE
    assert d.speed_scale == 1.0                          # beyond S_p(1) SSM still allows full speed
    d = r.step(S=0.7)
    expect = float(ssm.max_speed_scale(r.sup.params, np.array([0.7]), np.array([1.6]), np.array([0.0]), 0.1,
                                       np.array([0.05]))[0])
    assert d.state.state == State.SLOW and d.command.speed_scale == pytest.approx(expect) and 0 < expect < 1
    assert d.protective_distance_m == pytest.approx(0.7)          # running exactly at the limit
    assert d.separation_m == pytest.approx(0.7) and d.warning_distance_m == pytest.approx(W)
    d = r.step(S=K - 0.01)
    assert d.state.state == State.STOP and d.reason == Reason.PROTECTIVE_DISTANCE
    assert d.command.mode == CommandMode.HOLD and d.command.speed_scale == 0.0
    assert d.protective_distance_m == pytest.approx(K)


def test_escalation_is_immediate_from_run_to_stop():
    r = started()
    d = r.step(S=0.1)
    assert d.state.state == State.STOP
    assert [(e.from_state, e.to_state) for e in d.events] == [("RUN", "STOP")]
    ev = d.events[0]
    assert ev.person == 1 and ev.link == "pole" and ev.terms["S"] == pytest.approx(0.1)
    assert ev.terms["S_p"] == pytest.approx(K) and set(ev.terms) >= {"v_h", "v_r", "T_r", "T_s", "S_s", "C", "Z_d", "Z_r"}


def test_latency_raises_the_protective_distance():
    r = started()
    d0 = r.step(S=0.36)
    assert d0.state.state == State.SLOW
    r = started()
    d1 = r.step(S=0.36, latency_s=0.05)                  # K grows by 1.6 * 0.05 = 0.08 > 0.03 of margin
    assert d1.state.state == State.STOP


def test_motion_away_from_the_person_is_limited_less_than_motion_toward():
    r = started()
    away = r.step(S=0.8, links=(pole_link(-0.9),))
    toward = r.step(S=0.8, links=(pole_link(+0.9),))
    still = r.step(S=0.8, links=(pole_link(0.0),))
    assert away.speed_scale == pytest.approx(still.speed_scale)
    assert toward.speed_scale < still.speed_scale
    assert away.terms["v_r"] == 0.0


def test_unknown_task_plan_assumes_the_worst_case_approach_speed():
    r = started()
    known = r.step(S=0.8, links=(pole_link(0.0),))
    unknown = r.step(S=0.8, links=(pole_link(0.0),), nominal=None)
    assert unknown.speed_scale < known.speed_scale
    assert unknown.terms["v_r"] == pytest.approx(unknown.speed_scale * 1.0)   # max_tcp_speed_mps 1.0


# ---------------------------------------------------------------- hysteresis and dwell
def test_leaving_stop_needs_separation_above_threshold_plus_hysteresis_held_for_the_dwell():
    r = started()
    assert r.step(S=0.2).state.state == State.STOP
    d = r.hold(3.0, S=K + H * 0.5)                         # inside the hysteresis band: stays
    assert d.state.state == State.STOP
    d = r.hold(0.9, S=K + H + 0.2)                         # released but not yet for the dwell
    assert d.state.state == State.STOP and "releasing" in d.detail
    d = r.hold(0.15, S=K + H + 0.2)
    assert d.state.state == State.SLOW
    assert r.events[-1].from_state == "STOP" and r.events[-1].to_state == "SLOW"


def test_dwell_restarts_when_the_person_comes_back_into_the_band():
    r = started()
    r.step(S=0.2)
    r.hold(0.8, S=1.5)
    r.step(S=K + 0.05)                                     # back inside the band: the timer restarts
    d = r.hold(0.8, S=1.5)
    assert d.state.state == State.STOP
    d = r.hold(0.3, S=1.5)
    assert d.state.state == State.SLOW


def test_slow_to_run_needs_the_warning_distance_plus_hysteresis_and_the_dwell():
    r = started()
    assert r.step(S=W - 0.1).state.state == State.SLOW
    assert r.hold(2.0, S=W + H * 0.5).state.state == State.SLOW
    assert r.hold(0.5, S=W + H + 0.1).state.state == State.SLOW
    assert r.hold(0.6, S=W + H + 0.1).state.state == State.RUN


# ---------------------------------------------------------------- restart policies and reset
def test_after_stop_manual_waits_for_a_reset_after_the_dwell():
    r = started(restart={"after_stop": "manual"})
    r.step(S=0.2)
    d = r.hold(2.0, S=3.0)
    assert d.state.state == State.STOP and "waiting for reset" in d.detail
    d = r.step(S=3.0, reset=True)
    assert d.state.state == State.RUN
    assert any(e.kind == "reset" and e.reason == "reset" and e.to_state == "RUN" for e in d.events)


def test_manual_reset_is_refused_before_the_dwell_and_with_a_person_within_protective_distance():
    r = started(restart={"after_stop": "manual"})
    r.step(S=0.2)
    d = r.step(S=0.2, reset=True)
    assert d.state.state == State.STOP and [e.reason for e in d.events] == ["reset_refused"]
    d = r.step(S=3.0, reset=True)                          # dwell not elapsed
    assert d.state.state == State.STOP and d.events[-1].reason == "reset_refused"
    r.hold(1.2, S=1.5)
    d = r.step(S=1.5, reset=True)                          # reset leads to SLOW: the person is within warning
    assert d.state.state == State.SLOW


def test_blind_perception_stops_and_releases_by_itself_even_under_manual_restart():
    r = started(restart={"after_stop": "manual"})
    rebuilding = {c: CameraHealth(c, 0.0, 0, False, rebuilding=True) for c in ("left", "right")}

    def cams(t):
        return {c: dataclasses.replace(h, stamp=t, seq=int(t * 1000)) for c, h in rebuilding.items()}

    d = r.step(cams=cams(r.t + 0.05))
    assert d.state.state == State.STOP and d.reason == Reason.BLIND
    for _ in range(10):
        d = r.step(cams=cams(r.t + 0.05))
    assert d.state.state == State.STOP
    d = r.hold(1.1)                                        # models ready again: released after the dwell
    assert d.state.state == State.RUN
    reasons = [(e.from_state, e.to_state, e.reason) for e in r.events]
    assert ("RUN", "STOP", "blind_perception") in reasons and ("STOP", "RUN", "clear") in reasons


def test_a_person_close_during_blindness_still_needs_the_manual_reset():
    r = started(restart={"after_stop": "manual"})
    blind = {c: CameraHealth(c, 0.0, 0, False, rebuilding=True) for c in ("left", "right")}
    for _ in range(3):
        t = r.t + 0.05
        r.step(S=0.2, cams={c: dataclasses.replace(h, stamp=t, seq=int(t * 1000)) for c, h in blind.items()})
    d = r.hold(2.0, S=3.0)
    assert d.state.state == State.STOP and "waiting for reset" in d.detail


# ---------------------------------------------------------------- faults
def test_fault_latches_and_is_left_only_by_a_reset_with_healthy_inputs():
    r = started()
    d = r.step(stamps={"left": r.t - 0.5})
    assert d.state.state == State.FAULT and d.reason == Reason.STALE_CAMERA
    assert d.events[0].kind == "fault" and d.command.mode == CommandMode.HOLD
    d = r.step(stamps={"left": r.t - 0.5}, reset=True)            # still stale: refused
    assert d.state.state == State.FAULT and d.events[-1].reason == "reset_refused"
    d = r.hold(2.0)                                               # healthy again: still latched
    assert d.state.state == State.FAULT
    d = r.step(reset=True)
    assert d.state.state == State.RUN and d.state.fault is None


def test_fault_reset_refused_within_protective_distance_and_leads_to_slow_in_warning():
    r = started()
    r.step(S=1.2, overrun=True)
    d = r.step(S=0.3, reset=True)
    assert d.state.state == State.FAULT and d.events[-1].reason == "reset_refused"
    d = r.step(S=1.2, reset=True)
    assert d.state.state == State.SLOW


@pytest.mark.parametrize("kw, reason", [
    ({"overrun": True}, Reason.CYCLE_OVERRUN),
    ({"pose_error_m": 0.2}, Reason.POSE_MISMATCH),
    ({"joints": None}, Reason.STALE_ENCODER),
    ({"internal_error": "tracking: boom"}, Reason.INTERNAL_ERROR),
    ({"latency_s": float("nan")}, Reason.INVALID_INPUT),
])
def test_each_fault_kind_latches_fault_from_slow(kw, reason):
    r = started()
    r.step(S=1.0)
    d = r.step(S=1.0, **kw)
    assert d.state.state == State.FAULT and d.reason == reason and d.command.speed_scale == 0.0


def test_frozen_and_dark_cameras_fault():
    r = started()
    d = r.step(cams={"left": CameraHealth("left", r.t + 0.05, 99999, True, frozen=True)})
    assert d.reason == Reason.FROZEN_CAMERA
    r = started()
    d = r.step(cams={"right": CameraHealth("right", r.t + 0.05, 99999, False, dark=True)})
    assert d.reason == Reason.DARK_CAMERA


def test_a_pose_mismatch_stands_until_a_newer_check_agrees():
    """Most cycles carry no pose check: a cycle without one is not "the pose is fine". A reset after a
    pose-mismatch FAULT is refused until a newer check agrees (review finding: it was accepted on the
    next cycle without an estimate, and the arm ran at full speed on the biased encoder)."""
    r = started()
    d = r.step(pose_error_m=0.10)
    assert d.state.state == State.FAULT and d.reason == Reason.POSE_MISMATCH
    for _ in range(3):
        d = r.step(reset=True)                                   # no estimate this cycle
        assert d.state.state == State.FAULT and d.command.mode == CommandMode.HOLD
        assert d.events[-1].reason == "reset_refused" and "pose differ by 0.100 m" in d.events[-1].detail
    d = r.step(pose_error_m=0.004, reset=True)                   # a newer check agrees: the reset is taken
    assert d.state.state == State.RUN and d.state.fault is None
    assert r.step().state.state == State.RUN                     # and no estimate is fine again


def test_a_pose_mismatch_seen_while_starting_latches_fault_with_its_own_reason():
    """Inputs that are not fresh yet, and dark or frozen cameras (whose frames never enter the initial
    model), only hold STARTUP; a pose mismatch is the hardware disagreeing with itself and latches
    FAULT however early it is seen: once it clears, the arm does not start without a reset (review
    finding: it started by itself). The reason is the mismatch, not the stale camera that sorts first."""
    r = Driver(health={"startup_settle_s": 0.5})
    d = r.step(pose_error_m=0.5, stamps={"right": None})
    assert d.state.state == State.FAULT and d.reason == Reason.POSE_MISMATCH
    assert [(e.kind, e.to_state, e.reason) for e in d.events] == [("fault", "FAULT", "pose_mismatch")]
    d = r.hold(2.0, pose_error_m=0.003)                           # every input healthy again
    assert d.state.state == State.FAULT and d.command.speed_scale == 0.0
    assert not [e for e in r.events if e.kind == "fault" and e.reason == "stale_camera"]   # in the latch's text
    assert r.step(reset=True).state.state == State.RUN
    for kw in ({"cams": {"left": CameraHealth("left", 0.05, 50, True, frozen=True)}},
               {"cams": {"right": CameraHealth("right", 0.05, 50, False, dark=True)}},
               {"stamps": {"right": None}, "overrun": True}):
        r = Driver(health={"startup_settle_s": 0.5})
        assert r.step(**kw).state.state == State.STARTUP, kw
        assert r.hold(0.6).state.state == State.RUN, kw            # cleared: started after the settle


def test_every_other_fault_while_latched_is_logged_once():
    r = started()
    r.step(overrun=True)
    d = r.step(joints=None, pose_error_m=0.2)                    # two new kinds in one cycle
    assert sorted(e.reason for e in d.events if e.kind == "fault") == ["pose_mismatch", "stale_encoder"]
    d = r.step(joints=None, pose_error_m=0.2)
    assert not [e for e in d.events if e.kind == "fault"]        # once per latch, not once per cycle


def test_step_never_raises_and_holds_on_garbage():
    r = started()
    good = inputs(r.cfg, 1.0)
    for bad in [dataclasses.replace(good, tracks=None), dataclasses.replace(good, links=("x",)),
                dataclasses.replace(good, camera_health=None), dataclasses.replace(good, now="soon"),
                dataclasses.replace(good, tracks=(object(),))]:
        d = r.sup.step(r.st, bad)
        assert d.state.state == State.FAULT
        assert d.command.mode == CommandMode.HOLD and d.command.speed_scale == 0.0
        assert d.reason in (Reason.INTERNAL_ERROR, Reason.INVALID_INPUT)
    d = r.sup.step(None, good)
    assert d.state.state == State.FAULT and d.reason == Reason.INTERNAL_ERROR


# ---------------------------------------------------------------- zones
def test_protective_zone_stops_and_warning_zone_caps_the_speed():
    zones = [{"name": "cell", "kind": "protective", "shape": "cylinder", "center_m": [0, 0], "radius_m": 0.5},
             {"name": "door", "kind": "warning", "shape": "box", "min_m": [2.5, -1, 0], "max_m": [3.5, 1, 2],
              "speed_scale": 0.4}]
    r = started(zones=zones)
    d = r.step(tracks=(person(3.0),))                 # separation 2.65 > W, but inside the door zone
    assert d.state.state == State.SLOW and d.reason == Reason.WARNING_ZONE and d.speed_scale == pytest.approx(0.4)
    d = r.step(tracks=(person(0.75),))                # disc 0.3 touches the cell (0.5): 0.75 <= 0.8
    assert d.state.state == State.STOP and d.reason == Reason.PROTECTIVE_ZONE
    assert d.events[0].person == 1 and "cell" in d.events[0].detail


def test_the_slow_reason_is_the_binding_limit_a_zone_cap_below_the_ssm_scale_or_the_warning_distance():
    """Inside the warning distance SLOW's SSM scale may be 1: a warning zone's cap below it is what slows
    the arm, and the reason says so (it said warning_distance whenever both applied: approach-back)."""
    zones = [{"name": "door", "kind": "warning", "shape": "box", "min_m": [1.5, -1, 0], "max_m": [3.5, 1, 2],
              "speed_scale": 0.4}]
    r = started(zones=zones)
    d = r.step(tracks=(person(2.2),))                 # inside the warning distance and the door zone
    assert d.state.state == State.SLOW and d.speed_scale == pytest.approx(0.4)
    assert d.reason == Reason.WARNING_ZONE
    d = started().step(tracks=(person(2.2),))         # no zone: the SSM alone allows more, in SLOW
    assert d.state.state == State.SLOW and d.reason == Reason.WARNING_DISTANCE and d.speed_scale > 0.4
    # in both release bands (S just beyond W, the disc just out of the zone): held in SLOW, at full scale,
    # and no zone caps anything, so the reason is the warning distance (a review found warning_zone)
    x_band = x_for_separation(W + 0.05)
    r_ = PERSON_R + Z_D
    band = started(zones=[{"name": "door", "kind": "warning", "shape": "box", "min_m": [x_band - 1, r_ + 0.05, 0],
                           "max_m": [x_band + 1, 3, 2], "speed_scale": 0.4}])
    d = band.step(tracks=(person(x_band, 0.2),))      # in the zone
    assert d.state.state == State.SLOW and d.reason == Reason.WARNING_ZONE and d.speed_scale == pytest.approx(0.4)
    d = band.step(tracks=(person(x_band, 0.0),))      # 0.05 m out of it
    assert d.state.state == State.SLOW and d.reason == Reason.WARNING_DISTANCE and d.speed_scale == 1.0
    loose = started(zones=[dict(zones[0], speed_scale=1.0)])
    d = loose.step(tracks=(person(2.2),))             # a cap of 1 binds nothing: the warning distance does
    assert d.state.state == State.SLOW and d.reason == Reason.WARNING_DISTANCE


# ---------------------------------------------------------------- REORIENT
def test_reorient_faces_the_nearest_confirmed_person_with_the_capped_turn_speed():
    r = started(interaction={"enabled": True, "range_m": 3.0, "max_joint_speed_dps": 30})
    far = person(2.0, 2.0, tid=2)                     # 2.83 m from the base
    near = person(0.0, -2.2, tid=3)
    d = r.step(tracks=(far, near))
    assert d.state.state == State.REORIENT and d.reason == Reason.INTERACTION
    assert d.command.mode == CommandMode.REORIENT
    assert d.command.reorient_azimuth == pytest.approx(-math.pi / 2)
    assert d.command.max_joint_speed <= math.radians(30) + 1e-12
    # SSM with a worst-case approach speed caps the turn too
    assert d.command.speed_scale <= 1.0
    d = r.step(tracks=(person(0.0, -0.9, tid=3),))    # closer: SSM limits the turn below the 30 deg/s cap
    assert d.state.state == State.REORIENT
    assert d.command.speed_scale < 1.0
    assert d.command.max_joint_speed == pytest.approx(d.command.speed_scale * 1.0 / 1.3)   # reach 1.2 + 0.1


def test_reorient_ignores_tentative_tracks_and_gives_way_to_stop():
    r = started(interaction={"enabled": True})
    d = r.step(tracks=(person(2.0, status=TrackStatus.TENTATIVE),))
    assert d.state.state == State.SLOW
    d = r.step(tracks=(person(2.0),))
    assert d.state.state == State.REORIENT
    d = r.step(tracks=(person(x_for_separation(0.2)),))
    assert d.state.state == State.STOP


def test_interaction_disabled_never_reorients():
    r = started()
    assert r.step(tracks=(person(2.0),)).state.state == State.SLOW


def test_a_reload_that_disables_interaction_while_reorienting_holds_instead_of_turning_at_full_speed():
    """Review finding: the turn's speed comes from a worst-case SSM pass computed only with interaction
    enabled; a reload that turned it off while the state stayed REORIENT (a person inside STOP's release
    band) sent a REORIENT command at scale 1.0 and the full 30 deg/s cap, next to that person."""
    from safetyd.types import LinkState

    z = np.zeros(3)
    fore = LinkState("fore", np.array([0.6, 0.0, 1.0]), np.array([1.5, 0.0, 1.0]), 0.10, z, z.copy())
    on = cfg_from("zones/lab_interaction.yaml")
    off = cfg_from("zones/lab_interaction.yaml", interaction={"enabled": False, "range_m": 3.0,
                                                              "max_joint_speed_dps": 30})
    sup_on, sup_off = Supervisor(on), Supervisor(off)
    st, t = sup_on.initial_state(0.0), 0.0
    for _ in range(5):
        d = sup_on.step(st, inputs(on, t, (person(2.6, 0.0),), links=(fore,)))
        st, t = d.state, t + 1 / 30
    assert st.state == State.REORIENT
    x = 1.5 + 0.10 + 0.25 + 0.38               # separation 0.38 m: inside STOP's release band, not beyond
    d = sup_on.step(st, inputs(on, t, (person(x, 0.0),), links=(fore,)))
    assert d.state.state == State.REORIENT and d.command.mode == CommandMode.REORIENT
    assert d.command.speed_scale < 0.2                         # the worst-case pass slows the turn (0.084)
    d = sup_off.step(st, inputs(off, t, (person(x, 0.0),), links=(fore,)))
    assert d.state.state == State.REORIENT                     # the band holds the state...
    assert d.command.mode == CommandMode.HOLD and d.speed_scale == 0.0      # ...but nothing turns (was 1.0)


def test_unverified_encoders_stop_the_arm_until_an_estimate_agrees_again():
    r = started()
    d = r.step(pose_error_m=0.01)                         # the cameras confirm the encoders
    assert d.state.state == State.RUN
    d = r.hold(2.1)                                       # then no estimate for longer than 2 s
    assert d.state.state == State.STOP and d.reason == Reason.POSE_UNVERIFIED and d.command.mode == CommandMode.HOLD
    assert not d.state.needs_reset
    d = r.step(pose_error_m=0.01)                         # an estimate that agrees: released after the dwell
    d = r.hold(1.2)
    assert d.state.state == State.RUN


# ---------------------------------------------------------------- purity
def test_step_is_pure_and_the_supervisor_immutable():
    r = started()
    inp = inputs(r.cfg, 1.0, (person(1.2),))
    a = r.sup.step(r.st, inp)
    b = r.sup.step(r.st, inp)
    assert a.state == b.state and a.command == b.command and a.events == b.events
    assert a.speed_scale == b.speed_scale and a.terms == b.terms
    with pytest.raises(AttributeError):
        r.sup.cfg = None
    assert len(a.pairs) == 1 and a.pairs[0].link == "pole"


def test_a_second_fault_while_latched_is_logged_once_not_every_cycle():
    r = started()
    d = r.step(stamps={"left": r.t - 0.95})                 # left's newest frame is 1 s old: FAULT
    assert d.state.state == State.FAULT and d.reason.value == "stale_camera"
    n0 = len(r.events)
    for k in range(20):                                     # and right is frozen on top, its age growing
        r.step(stamps={"left": r.t - 0.95}, cams={"right": CameraHealth("right", r.t + 0.05, 5, True, frozen=True)})
    extra = [e for e in r.events[n0:] if e.kind == "fault"]
    assert len(extra) == 1 and extra[0].reason == "frozen_camera"
