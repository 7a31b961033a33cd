"""REORIENT driven by the mark's theta in the fisheye images (safetyd.servo.reorient):
the command the daemon sends, and the turn it gives on the simulated arm (sim/arm.py
executing Command.joint1_velocity)."""

import math

import numpy as np
import pytest

from safetyd.config import load_zones
from safetyd.geometry import wrap_angle
from safetyd.pose_check import JointHistory
from safetyd.servo.reorient import ReorientServo
from safetyd.types import Command, CommandMode, Frame

sim_world = pytest.importorskip("sim.world")
from sim.spec import FaultSpec, WorldSpec  # noqa: E402

ZONES = load_zones("zones/lab.yaml")
CAP = math.radians(30.0)                  # interaction.max_joint_speed_dps
CYCLE = 1.0 / 30                          # the daemon's cycle; frames every other cycle (15 fps)


def make_world(q_deg, faults=()):
    w = sim_world.World(WorldSpec(zones=ZONES, arm_task=[(0.0, tuple(q_deg))], faults=tuple(faults),
                                  sensor_noise_sigma=2.0, face_px=192))
    w.step_to(0.05)
    return w


def servo_for(w):
    return ReorientServo(list(w.cameras.values()), w.model)


def reorient(t, azimuth, scale=1.0, cap=CAP):
    return Command(t, CommandMode.REORIENT, scale, reorient_azimuth=azimuth, max_joint_speed=cap)


def see_now(w, servo, history, seq=0):
    q = w.joint_state().positions
    history.add(w.t, q)
    servo.see([Frame(camera=c, seq=seq, stamp=w.t, image=w.render(c)) for c in w.cameras], history)
    return q


def test_other_commands_pass_unchanged_and_the_velocity_respects_both_caps():
    w = make_world((0, 30, 0, 60, 0, 45, 0))
    servo = servo_for(w)
    q = w.joint_state().positions
    move = Command(0.0, CommandMode.MOVE, 1.0)
    assert servo.command(move, 0.0, q) is move
    # far from the goal (110 deg away): the cap binds, toward the goal (positive)
    c = servo.command(reorient(0.0, math.radians(110)), 0.0, q)
    assert c.joint1_velocity == pytest.approx(CAP) and servo.last_source == "model"
    assert c.reorient_azimuth == pytest.approx(math.radians(110)) and c.max_joint_speed == CAP
    # the SSM scale caps it too: scale x joint 1's limit
    c = servo.command(reorient(0.0, math.radians(-110), scale=0.2, cap=10.0), 0.0, q)
    assert c.joint1_velocity == pytest.approx(-0.2 * w.model.max_velocity[0])
    # at the goal: no motion
    az = w.ground_truth().tool_azimuth
    assert abs(servo.command(reorient(0.0, az), 0.0, q).joint1_velocity) < math.radians(0.2)
    w.close()


def test_from_frames_the_goal_ignores_a_joint_1_encoder_bias_the_model_does_not():
    w = make_world((70, 30, 0, 60, 0, 45, 0), faults=[FaultSpec(t=0.0, kind="encoder_bias", joint=1, value_deg=5.0)])
    truth = w.ground_truth().tool_azimuth
    servo = servo_for(w)
    q = see_now(w, servo, JointHistory())
    # the arm already faces the person: the images say so, although the encoder is 5 deg off
    c = servo.command(reorient(w.t, truth, cap=10.0), w.t, q)
    assert servo.last_source == "frames"
    assert abs(math.degrees(c.joint1_velocity / servo.gain)) < 0.5
    # the encoder-pose prediction (no frames) is off by the bias
    model = servo_for(w).command(reorient(w.t, truth, cap=10.0), w.t, q)
    assert abs(math.degrees(model.joint1_velocity / servo.gain)) == pytest.approx(5.0, abs=0.5)
    w.close()


def test_image_based_turn_on_the_arm_converges_within_3deg_never_above_the_cap():
    w = make_world((0, 30, 0, 60, 0, 45, 0))
    servo = servo_for(w)
    history = JointHistory()
    psi = math.radians(110.0)
    sent, measured, sources = [], [], set()
    for k in range(int(7.0 / CYCLE)):
        q = w.joint_state().positions
        history.add(w.t, q)
        if k % 2 == 0:                                    # 15 fps
            see_now(w, servo, history, seq=k)
        c = servo.command(reorient(w.t, psi), w.t, q)
        sources.add(servo.last_source)
        sent.append(abs(c.joint1_velocity))
        w.apply(c)
        t_next = w.t + CYCLE
        while w.t < t_next - 1e-9:
            w.step_to(min(t_next, w.t + 0.01))
            measured.append(abs(w.ground_truth().qdot[0]))
    err = abs(math.degrees(wrap_angle(w.ground_truth().tool_azimuth - psi)))
    assert err < 3.0, err
    assert sources == {"frames"}                         # the mark was seen in every frame set
    assert max(sent) == pytest.approx(CAP)               # the cap was active ...
    assert max(measured) <= CAP * (1 + 1e-4)             # ... and respected (pybullet's motor: < 0.01 %)
    w.close()
