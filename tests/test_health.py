"""Input health: blind perception, stale/frozen/dark cameras, encoder, pose cross-check, invalid inputs."""

from __future__ import annotations

import numpy as np
import pytest

from helpers_supervisor import cfg_from, inputs, person
from safetyd import health
from safetyd.arm_model import ArmModel
from safetyd.health import HealthMemory
from safetyd.types import CameraHealth, JointState, Reason

CFG = cfg_from()                       # two required cameras, min_cameras 1, frame_timeout 0.2, freeze 0.5
ARM = ArmModel.load("pa10")


def verdict(inp, memory=HealthMemory(), last_now=None, cfg=CFG):
    return health.assess(cfg, inp, memory, last_now, ARM)


def reasons(v) -> list[Reason]:
    return [f.reason for f in v.faults]


def test_healthy_inputs_have_no_fault_and_are_not_blind():
    v = verdict(inputs(CFG, 5.0, [person(2.0)]))
    assert v.healthy and not v.blind and v.all_ready
    assert v.ready_cameras == ("left", "right")


def test_stale_frame_is_a_stale_camera_fault():
    v = verdict(inputs(CFG, 5.0, stamps={"left": 5.0 - 0.25}))
    assert reasons(v) == [Reason.STALE_CAMERA]
    assert "left" in v.faults[0].detail and v.ready_cameras == ("right",)
    assert verdict(inputs(CFG, 5.0, stamps={"left": 5.0 - 0.19})).healthy


def test_stale_perception_report_with_fresh_frames_is_stale():
    v = verdict(inputs(CFG, 5.0, cams={"right": CameraHealth("right", 4.7, 10, True)}))
    assert reasons(v) == [Reason.STALE_CAMERA]


def test_never_seen_camera_is_stale():
    assert reasons(verdict(inputs(CFG, 1.0, cams={"left": None}))) == [Reason.STALE_CAMERA]
    assert reasons(verdict(inputs(CFG, 1.0, stamps={"right": None}))) == [Reason.STALE_CAMERA]


def test_frozen_flag_from_perception_is_a_frozen_fault():
    v = verdict(inputs(CFG, 5.0, cams={"left": CameraHealth("left", 5.0, 9, True, frozen=True)}))
    assert reasons(v) == [Reason.FROZEN_CAMERA]


def test_sequence_not_advancing_for_freeze_s_is_frozen_even_with_fresh_stamps():
    cfg = cfg_from(health={"frame_timeout_s": 1.0, "freeze_s": 0.5})
    first = verdict(inputs(cfg, 1.0, seq=40), cfg=cfg)
    same = inputs(cfg, 1.6, cams={c: CameraHealth(c, 1.0, 40, True) for c in ("left", "right")},
                  stamps={"left": 1.0, "right": 1.0})
    v = verdict(same, first.memory, 1.0, cfg)
    assert reasons(v) == [Reason.FROZEN_CAMERA, Reason.FROZEN_CAMERA]
    # within freeze_s the same sequence number is fine (perception slower than the supervisor)
    ok = inputs(cfg, 1.3, cams={c: CameraHealth(c, 1.0, 40, True) for c in ("left", "right")},
                stamps={"left": 1.0, "right": 1.0})
    assert verdict(ok, first.memory, 1.0, cfg).healthy


def test_new_stamp_with_same_sequence_number_or_sequence_going_back_is_frozen():
    first = verdict(inputs(CFG, 1.0, seq=40))
    restamped = inputs(CFG, 1.05, cams={"left": CameraHealth("left", 1.05, 40, True)})
    assert Reason.FROZEN_CAMERA in reasons(verdict(restamped, first.memory, 1.0))
    back = inputs(CFG, 1.05, cams={"left": CameraHealth("left", 1.05, 39, True)})
    assert Reason.FROZEN_CAMERA in reasons(verdict(back, first.memory, 1.0))
    forward = inputs(CFG, 1.05, seq=41)
    assert verdict(forward, first.memory, 1.0).healthy


def test_dark_camera_is_a_dark_fault():
    v = verdict(inputs(CFG, 5.0, cams={"right": CameraHealth("right", 5.0, 3, False, dark=True)}))
    assert reasons(v) == [Reason.DARK_CAMERA]


def test_blind_when_fewer_than_min_cameras_have_a_ready_model():
    one = verdict(inputs(CFG, 5.0, cams={"left": CameraHealth("left", 5.0, 3, False, rebuilding=True)}))
    assert one.healthy and not one.blind and not one.all_ready
    both = verdict(inputs(CFG, 5.0, cams={c: CameraHealth(c, 5.0, 3, False, rebuilding=True)
                                          for c in ("left", "right")}))
    assert both.healthy and both.blind                 # rebuilding is not a fault
    cfg2 = cfg_from(health={"min_cameras": 2})
    v2 = verdict(inputs(cfg2, 5.0, cams={"left": CameraHealth("left", 5.0, 3, False, rebuilding=True)}), cfg=cfg2)
    assert v2.blind


def test_optional_camera_problems_are_not_faults_but_it_does_not_count_as_ready():
    cfg = cfg_from(cameras=[{**c, "required": False} if c["name"] == "right" else c
                            for c in [dict(name="left", position_m=[-0.35, 0, 0.45]),
                                      dict(name="right", position_m=[0.35, 0, 0.45])]])
    v = verdict(inputs(cfg, 5.0, stamps={"right": 1.0}), cfg=cfg)
    assert v.healthy and v.ready_cameras == ("left",) and v.all_ready


def test_encoder_missing_old_or_nan_or_out_of_range():
    q = np.zeros(7)
    assert reasons(verdict(inputs(CFG, 5.0, joints=None))) == [Reason.STALE_ENCODER]
    assert reasons(verdict(inputs(CFG, 5.0, joints=JointState(4.8, q, q)))) == [Reason.STALE_ENCODER]
    nan = q.copy()
    nan[2] = np.nan
    assert reasons(verdict(inputs(CFG, 5.0, joints=JointState(5.0, nan, q)))) == [Reason.INVALID_INPUT]
    beyond = q.copy()
    beyond[0] = ARM.upper[0] + 0.1
    assert reasons(verdict(inputs(CFG, 5.0, joints=JointState(5.0, beyond, q)))) == [Reason.INVALID_INPUT]
    fast = q.copy()
    fast[1] = ARM.max_velocity[1] * 2.0
    assert reasons(verdict(inputs(CFG, 5.0, joints=JointState(5.0, q, fast)))) == [Reason.INVALID_INPUT]
    assert reasons(verdict(inputs(CFG, 5.0, joints=JointState(5.0, np.zeros(3), np.zeros(3))))) == \
        [Reason.INVALID_INPUT]


def test_pose_mismatch_above_max_pose_error():
    assert verdict(inputs(CFG, 5.0, pose_error_m=0.049)).healthy
    assert verdict(inputs(CFG, 5.0, pose_error_m=None)).healthy
    assert reasons(verdict(inputs(CFG, 5.0, pose_error_m=0.051))) == [Reason.POSE_MISMATCH]
    assert reasons(verdict(inputs(CFG, 5.0, pose_error_m=float("nan")))) == [Reason.INVALID_INPUT]


def test_a_pose_estimate_older_than_max_pose_check_age_leaves_the_encoders_unverified():
    """A gross encoder error moves the mark out of the window it is looked for in: no estimate, never a
    mismatch.  Once the cameras have confirmed the encoders, an estimate older than
    health.max_pose_check_age_s (2 s) is reported (the supervisor stops: not a fault)."""
    v0 = verdict(inputs(CFG, 1.0, pose_error_m=0.01))               # confirmed at t = 1.0
    assert v0.healthy and v0.pose_unverified_s is None
    mem = v0.memory
    assert verdict(inputs(CFG, 1.0 + 1.99), mem).pose_unverified_s is None
    late = verdict(inputs(CFG, 3.5), mem)
    assert late.healthy and late.pose_unverified_s == pytest.approx(2.5)
    assert verdict(inputs(CFG, 3.5, pose_error_m=0.02), mem).pose_unverified_s is None      # confirmed again
    assert verdict(inputs(CFG, 99.0)).pose_unverified_s is None       # no pose check (detections: no frames)
    off = cfg_from(health={**CFG.health.model_dump(), "max_pose_check_age_s": 0})
    assert verdict(inputs(off, 3.5), mem, cfg=off).pose_unverified_s is None


def test_encoders_never_confirmed_since_the_first_frames_are_unverified():
    """An encoder offset present from power-on: the pose check has had frames since t = 0.5 and no
    estimate yet.  After health.max_pose_check_age_s of that the encoders are unverified, as after an
    estimate that old; the first estimate ends it."""
    assert verdict(inputs(CFG, 2.49, pose_checks_since=0.5)).pose_unverified_s is None
    late = verdict(inputs(CFG, 2.6, pose_checks_since=0.5))
    assert late.healthy and late.pose_unverified_s == pytest.approx(2.1)
    confirmed = verdict(inputs(CFG, 2.6, pose_error_m=0.01, pose_checks_since=0.5))
    assert confirmed.pose_unverified_s is None
    # from then on the estimate's age counts, not the first frames'
    assert verdict(inputs(CFG, 4.5, pose_checks_since=0.5), confirmed.memory).pose_unverified_s is None
    assert verdict(inputs(CFG, 4.7, pose_checks_since=0.5), confirmed.memory).pose_unverified_s == pytest.approx(2.1)


def test_nan_and_out_of_range_inputs_are_invalid():
    bad_track = person(float("nan"))
    assert reasons(verdict(inputs(CFG, 5.0, [bad_track]))) == [Reason.INVALID_INPUT]
    assert reasons(verdict(inputs(CFG, 5.0, [person(2.0, z_d=-0.1)]))) == [Reason.INVALID_INPUT]
    assert reasons(verdict(inputs(CFG, 5.0, latency_s=-0.01))) == [Reason.INVALID_INPUT]
    assert reasons(verdict(inputs(CFG, 5.0, links=()))) == [Reason.INVALID_INPUT]
    assert reasons(verdict(inputs(CFG, 5.0), last_now=6.0)) == [Reason.INVALID_INPUT]   # time went backwards
    future = inputs(CFG, 5.0, stamps={"left": 5.5})
    assert Reason.INVALID_INPUT in reasons(verdict(future))
    v = verdict(inputs(CFG, float("nan")))
    assert reasons(v) == [Reason.INVALID_INPUT] and v.blind


def test_cycle_overrun_and_internal_error_are_faults_and_internal_error_comes_first():
    assert reasons(verdict(inputs(CFG, 5.0, overrun=True))) == [Reason.CYCLE_OVERRUN]
    v = verdict(inputs(CFG, 5.0, overrun=True, internal_error="tracker raised", stamps={"left": 1.0}))
    assert reasons(v) == [Reason.INTERNAL_ERROR, Reason.CYCLE_OVERRUN, Reason.STALE_CAMERA]
    assert v.first.detail == "tracker raised"

