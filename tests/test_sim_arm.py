"""Arm control: tasks, speed scale, protective stop, reorient, dead-man, caps."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from safetyd.arm_model import ArmModel
from safetyd.config import load_zones
from safetyd.types import Command, CommandMode
from sim.arm import ArmController, SweepTask, WaypointTask, make_task, reorient_target_q1, tool_azimuth
from sim.spec import WorldSpec
from sim.world import World

ZONES = Path(__file__).resolve().parents[1] / "zones" / "one_camera.yaml"
CYCLE = 1.0 / 30


@pytest.fixture(scope="module")
def zones():
    return load_zones(ZONES)


def _world(zones, task="sweep", **kw) -> World:
    return World(WorldSpec(zones=zones, arm_task=task, face_px=96, **kw))


def _drive(world: World, t_end: float, command=lambda t: Command(t, CommandMode.MOVE, 1.0), record=None):
    """Run the daemon's 30 Hz loop until t_end sending command(t) (None: send nothing)."""
    t = world.t
    while t < t_end - 1e-9:
        t = min(t_end, t + CYCLE)
        c = command(t)
        if c is not None:
            world.apply(c)
        world.step_to(t)
        if record is not None:
            record.append((world.t, world.ground_truth()))


def test_sweep_moves_at_full_speed_within_joint_limits(zones):
    w = _world(zones)
    rec = []
    _drive(w, 4.0, record=rec)
    speeds = np.array([g.max_link_speed for _, g in rec])
    qd = np.array([g.qdot for _, g in rec])
    assert speeds.max() > 0.4                       # it really sweeps
    assert np.all(np.abs(qd) <= w.model.max_velocity * 1.02 + 1e-3)
    w.close()


def test_hold_brakes_within_the_stopping_time(zones):
    w = _world(zones)
    _drive(w, 1.0)                                  # joint 1 near its top speed
    assert w.ground_truth().max_link_speed > 0.5
    t_hold = w.t
    rec = []
    _drive(w, t_hold + 1.0, command=lambda t: Command.hold(t), record=rec)
    T_s = zones.robot.stopping_time_s
    stopped = [t for t, g in rec if g.max_link_speed < 0.01]
    assert stopped, "never stopped"
    t_stop = stopped[0] - t_hold
    assert t_stop <= 1.2 * T_s + 2 * CYCLE, t_stop
    assert t_stop >= 0.5 * T_s                      # controlled braking, not an instant halt
    # and it holds
    assert max(g.max_link_speed for t, g in rec if t >= t_hold + 1.2 * T_s + 2 * CYCLE) < 0.01
    w.close()


@pytest.mark.parametrize("field", ["speed_scale", "max_joint_speed", "stamp"])
def test_a_command_with_a_nan_in_it_is_refused_and_the_arm_brakes_as_for_a_hold(zones, field):
    """A real controller refuses a malformed command; the simulated one used to integrate a NaN speed
    scale into NaN joints and then crash its trajectory lookup (review finding)."""
    w = _world(zones)
    _drive(w, 1.0)
    assert w.ground_truth().max_link_speed > 0.5
    t_bad = w.t
    kw = {"speed_scale": 1.0, "max_joint_speed": None, "stamp": None}
    kw[field] = float("nan")

    def bad(t):
        return Command(t if kw["stamp"] is None else kw["stamp"], CommandMode.MOVE, kw["speed_scale"],
                       max_joint_speed=kw["max_joint_speed"])
    rec = []
    _drive(w, t_bad + 1.0, command=bad, record=rec)
    assert all(np.isfinite(g.q).all() for _, g in rec)
    assert w.controller.command.mode == CommandMode.HOLD
    T_s = zones.robot.stopping_time_s
    assert max(g.max_link_speed for t, g in rec if t >= t_bad + 1.2 * T_s + 2 * CYCLE) < 0.01
    w.close()


def test_dead_man_stops_the_arm_when_commands_stop(zones):
    w = _world(zones, dead_man_s=0.25)
    _drive(w, 1.0)                                  # joint 1 near its top speed
    assert w.ground_truth().max_link_speed > 0.5
    t_last = w.t
    rec = []
    _drive(w, t_last + 1.5, command=lambda t: None, record=rec)
    stopped = [t for t, g in rec if g.max_link_speed < 0.01]
    assert stopped
    expected = 0.25 + zones.robot.stopping_time_s
    assert stopped[0] - t_last <= expected * 1.15 + 2 * CYCLE, stopped[0] - t_last
    # still moving before the dead-man time ran out
    assert max(g.max_link_speed for t, g in rec if t <= t_last + 0.2) > 0.2
    w.close()


def test_speed_scale_slows_the_task_along_the_same_path(zones):
    T_s = zones.robot.stopping_time_s
    full, half = _world(zones), _world(zones)
    _drive(full, 2.0)
    # the scale ramps from 0 at 1/T_s: phase s = c t - c^2 T_s / 2 at scale c
    assert full.controller.phase == pytest.approx(2.0 - T_s / 2, abs=0.01)
    t_half = (full.controller.phase + 0.25 * T_s / 2) / 0.5
    _drive(half, t_half, command=lambda t: Command(t, CommandMode.MOVE, 0.5))
    assert half.controller.phase == pytest.approx(full.controller.phase, abs=0.02)
    # same place on the same path, at half the speed
    assert np.allclose(half.ground_truth().q, full.ground_truth().q, atol=math.radians(1))
    assert half.ground_truth().qdot[0] == pytest.approx(0.5 * full.ground_truth().qdot[0], rel=0.05)
    zero = _world(zones)
    _drive(zero, 1.0, command=lambda t: Command(t, CommandMode.MOVE, 0.0))
    assert zero.controller.phase == 0.0
    assert zero.ground_truth().max_link_speed < 1e-3
    for w in (full, half, zero):
        w.close()


def test_joint_speed_is_capped_in_the_motor_commands(zones):
    # a waypoint list asking joint 1 for 90 deg in 0.2 s (7.9 rad/s, the limit is 1 rad/s)
    home = [0, 30, 0, 60, 0, 45, 0]
    task = [(0.0, home), (0.5, home), (0.7, [90, 30, 0, 60, 0, 45, 0]), (3.0, [90, 30, 0, 60, 0, 45, 0])]
    w = _world(zones, task=task)
    rec = []
    _drive(w, 3.0, record=rec)
    qd1 = np.array([abs(g.qdot[0]) for _, g in rec])
    assert qd1.max() == pytest.approx(1.0, abs=0.03)      # at the cap, never above
    assert w.ground_truth().q[0] == pytest.approx(math.radians(90), abs=math.radians(1.5))
    w.close()


def test_reorient_turns_the_tool_to_face_the_azimuth_at_the_capped_speed(zones):
    w = _world(zones, task="idle")
    _drive(w, 0.5)
    target = math.radians(120)
    cap = math.radians(30)
    rec = []
    _drive(w, 6.0, command=lambda t: Command(t, CommandMode.REORIENT, 1.0, reorient_azimuth=target,
                                             max_joint_speed=cap), record=rec)
    qd1 = np.array([abs(g.qdot[0]) for _, g in rec])
    assert qd1.max() <= cap * 1.02
    assert qd1.max() >= cap * 0.95
    err = math.degrees(abs(math.remainder(w.ground_truth().tool_azimuth - target, 2 * math.pi)))
    assert err < 1.0
    # back to MOVE: the task resumes (idle: home pose)
    _drive(w, 12.0)
    assert w.ground_truth().q[0] == pytest.approx(0.0, abs=math.radians(1.0))
    w.close()


def test_reorient_target_respects_the_joint_range():
    m = ArmModel.load("pa10")
    q = np.radians([0, 30, 0, 60, 0, 45, 0])
    q1 = reorient_target_q1(m, q, math.radians(179.0))
    assert m.lower[0] <= q1 <= m.upper[0]
    q1b = reorient_target_q1(m, q, math.radians(-179.0))
    assert m.lower[0] <= q1b <= m.upper[0]
    qq = q.copy()
    qq[0] = reorient_target_q1(m, q, math.radians(60))
    assert math.degrees(tool_azimuth(m, qq)) == pytest.approx(60, abs=1e-6)


def test_tasks_are_functions_of_their_phase():
    sweep = SweepTask(np.radians([0, 30, 0, 60, 0, 45, 0]))
    h = 1e-6
    for s in (0.0, 1.3, 4.0):
        fd = (sweep.q(s + h) - sweep.q(s - h)) / (2 * h)
        assert np.allclose(fd, sweep.qdot(s), atol=1e-6)
    wp = WaypointTask([(1.0, np.zeros(7)), (3.0, np.ones(7))])
    assert np.allclose(wp.q(0.0), 0) and np.allclose(wp.q(5.0), 1)
    assert np.allclose(wp.q(2.0), 0.5) and np.allclose(wp.qdot(2.0), 0.5)
    pp = make_task("pick_place")
    assert np.allclose(pp.q(0.2), pp.q(11.2))                # cyclic
    with pytest.raises(ValueError):
        make_task("dance")


def test_nominal_velocities_are_the_task_at_full_speed(zones):
    w = _world(zones)
    _drive(w, 2.0, command=lambda t: Command(t, CommandMode.MOVE, 0.5))
    js = w.joint_state()
    assert js.nominal_velocities is not None
    # at scale 0.5 the true joint 1 speed is about half the nominal one
    assert abs(js.velocities[0]) == pytest.approx(0.5 * abs(js.nominal_velocities[0]), rel=0.1)
    w.close()


def test_controller_alone_is_deterministic():
    m = ArmModel.load("pa10")
    runs = []
    for _ in range(2):
        c = ArmController(m, make_task("sweep"), 0.3, 0.25)
        q = c.initial_q()
        out = []
        for k in range(200):
            t = k / 240
            c.receive(Command(t, CommandMode.MOVE, 1.0), t)
            o = c.step(q, t, 1 / 240)
            q = q + o.v_cmd / 240
            out.append(o.v_cmd)
        runs.append(np.array(out))
    assert np.array_equal(runs[0], runs[1])


def test_float_clip_and_sign_are_numpys():
    """The controller's per-joint clip, minimum, maximum and sign give numpy's values, signed zeros
    included: the clip
    ufunc with array bounds (the vector formulas) and np.clip of scalars (the scale, joint 1's turn)."""
    from numpy._core.umath import clip as clip_ufunc

    from sim.arm import _clip, _clip_scalar, _maximum, _minimum, _sign

    vals = [-2.0, -1.0, -0.5, -0.0, 0.0, 0.5, 1.0, 2.0, 1e-300, -1e-300]
    for x in vals:
        assert np.array(_sign(x)).tobytes() == np.sign(np.array(x)).tobytes()
        for y in vals:
            assert np.array(_minimum(x, y)).tobytes() == np.minimum(np.full(7, x), np.full(7, y))[0].tobytes()
            assert np.array(_maximum(x, y)).tobytes() == np.maximum(np.full(7, x), np.full(7, y))[0].tobytes()
        for lo in vals:
            for hi in vals:
                if lo <= hi:
                    arr = clip_ufunc(np.array([x]), np.array([lo]), np.array([hi]))[0]
                    assert np.array(_clip(x, lo, hi)).tobytes() == arr.tobytes(), (x, lo, hi)
                    assert np.array(_clip_scalar(x, lo, hi)).tobytes() == np.array(np.clip(x, lo, hi)).tobytes()
