"""Servoing on the simulated PA10 (sim/): the mark found by colour in rendered
fisheye frames, the visual pose estimate and the encoder cross-check, facing a
person, and the image-based law driving the arm through its Jacobian."""

import math

import numpy as np
import pytest

from safetyd import geometry
from safetyd.config import load_zones
from safetyd.geometry import wrap_angle
from safetyd.servo import control, stacking
from safetyd.servo.facing import facing_velocity
from safetyd.servo.mark import MarkDetector, observe, observe_weighted, predict_mark_px
from safetyd.servo.occlusion import MarkOcclusion
from safetyd.servo.pose_estimate import default_points_tool, estimate_tool_pose, pose_disagreement
from safetyd.servo.twist import body_to_base

sim_world = pytest.importorskip("sim.world")
from sim.arm import ControlOutput  # noqa: E402
from sim.spec import FaultSpec, WorldSpec  # noqa: E402

ZONES = load_zones("zones/lab.yaml")
FACE_PX = 192          # cube-face resolution of the renderer (sim default 160): the mark needs it
# poses (deg) where both cameras see the mark
POSES = {"side": (90, 30, 0, 60, 0, 45, 0), "raised": (90, 10, 0, 40, 0, 50, 0), "diag": (45, 35, 0, 50, 0, 70, 0),
         "back": (120, 25, -20, 80, 10, 70, -30), "twisted": (-60, 20, 30, 70, -20, 60, 40),
         "low": (90, 20, 0, 90, 0, 60, 0)}


class VelocityDrive:
    """Stands in for the world's arm controller: sends the joint velocities we set."""

    def __init__(self, n):
        self.v = np.zeros(n)

    def receive(self, *a):
        pass

    def step(self, q, t, dt):
        return ControlOutput(self.v.copy(), self.v.copy(), np.asarray(q, dtype=float))


def make_world(q_deg, faults=(), drive=False):
    w = sim_world.World(WorldSpec(zones=ZONES, arm_task=[(0.0, tuple(q_deg))], faults=tuple(faults),
                                  sensor_noise_sigma=2.0, face_px=FACE_PX))
    if drive:
        w.controller = VelocityDrive(w.model.n)
    w.step_to(0.05)
    return w


def observe_all(w, q):
    mp = w.model.mark_points(q)
    return [observe(c, w.render(c.name), mp) for c in w.cameras.values()]


def estimate(w, q, X0):
    """Visual tool pose from the current frames (weighted observations corrected for the
    arm's occlusion of the mark, as the pose check does), starting at X0."""
    mp = w.model.mark_points(q)
    occ = MarkOcclusion(w.model)
    ow = [observe_weighted(c, w.render(c.name), mp, occlusion=occ.predict(c, q)) for c in w.cameras.values()]
    X, res, ok = estimate_tool_pose(list(w.cameras.values()), [o for o, _ in ow], X0,
                                    weights=[wt for _, wt in ow])
    return X, res, ok, [len(o) for o, _ in ow]


def test_mark_points_found_by_colour_near_their_projection():
    w = make_world(POSES["side"])
    q = w.joint_state().positions
    mp = w.model.mark_points(q)
    for cam in w.cameras.values():
        pred = predict_mark_px(cam, mp)
        blobs = MarkDetector().find(w.render(cam.name), pred)
        assert len(blobs) >= 4
        errs = sorted(np.linalg.norm(b.px - pred[n]) for n, b in blobs.items())
        assert errs[0] < 0.3 and errs[2] < 0.8   # whole spheres: sub-pixel; mark0 is half inside the tool (1-2 px)
        # without a prediction the largest blob of each colour is the mark's too
        free = MarkDetector().find(w.render(cam.name))
        for n, b in blobs.items():
            assert np.linalg.norm(free[n].px - b.px) < 1e-3
    w.close()


@pytest.fixture(scope="module")
def estimates():
    out = {}
    for name, qd in POSES.items():
        w = make_world(qd)
        q = w.joint_state().positions
        X_true = w.model.tool_pose(q)
        # start away from the truth: 3 cm, ~6 deg
        X, res, ok, seen = estimate(w, q, X_true @ geometry.pose_rpy([0.03, -0.02, 0.02], [0.05, -0.04, 0.08]))
        out[name] = (pose_disagreement(X, X_true), res, ok, seen)
        w.close()
    return out


def test_visual_pose_within_1cm_and_2deg_with_the_mark_in_two_cameras(estimates):
    for name, ((dp, da), res, ok, seen) in estimates.items():
        assert ok and min(seen) >= 2, (name, seen, res)
        assert dp <= 0.01, (name, dp)
        assert math.degrees(da) <= 2.0, (name, math.degrees(da))


def test_too_few_points_is_not_ok():
    w = make_world((0, 30, 0, 60, 0, 45, 0))            # home: the arm hides the mark from the left camera
    q = w.joint_state().positions
    obs = observe_all(w, q)
    assert len(obs[0]) == 0 and len(obs[1]) >= 3
    three = [{}, dict(list(obs[1].items())[:3])]
    X, res, ok = estimate_tool_pose(list(w.cameras.values()), three, w.model.tool_pose(q))
    assert not ok
    X, res, ok = estimate_tool_pose(list(w.cameras.values()), [{}, {}], w.model.tool_pose(q))
    assert not ok and res == float("inf")
    w.close()


def test_five_degree_encoder_bias_on_joint_1_stands_out_of_the_noise(estimates):
    noise_dp = max(e[0][0] for e in estimates.values())
    noise_da = max(e[0][1] for e in estimates.values())
    for name in ("side", "diag"):
        w = make_world(POSES[name], faults=[FaultSpec(t=0.0, kind="encoder_bias", joint=1, value_deg=5.0)])
        q_enc = w.joint_state().positions
        X_enc = w.model.tool_pose(q_enc)
        X, res, ok, _ = estimate(w, q_enc, X_enc)
        assert ok
        dp, da = pose_disagreement(X, X_enc)
        assert dp > 0.05 and dp > 8 * noise_dp, (dp, noise_dp)
        # the angle separates less well (5 deg bias vs up to ~2 deg of estimator error): position is the test
        assert math.degrees(da) > 3.0, (math.degrees(da), math.degrees(noise_da))
        # and the visual pose is the true one
        X_true = w.model.tool_pose(w.ground_truth().q)
        assert pose_disagreement(X, X_true)[0] < 0.01
        w.close()


def test_facing_a_person_converges_within_3deg_at_capped_speed():
    w = make_world((0, 30, 0, 60, 0, 45, 0), drive=True)
    cams = list(w.cameras.values())
    psi_p = math.radians(110.0)
    cap = math.radians(30.0)                     # interaction.max_joint_speed_dps
    dt = 0.1
    commanded, measured = [], []
    for _ in range(70):
        q = w.joint_state().positions
        fc = facing_velocity(cams, observe_all(w, q), psi_p, w.model, q, cap)
        w.controller.v = np.r_[fc.qdot1, np.zeros(w.model.n - 1)]
        commanded.append(abs(fc.qdot1))
        for _ in range(4):
            w.step_to(w.t + dt / 4)
            measured.append(abs(w.ground_truth().qdot[0]))
    err = abs(wrap_angle(w.ground_truth().tool_azimuth - psi_p))
    assert math.degrees(err) < 3.0
    assert max(commanded) <= cap
    assert max(commanded) == pytest.approx(cap)  # the cap was active
    assert max(measured) <= cap * (1 + 1e-4)     # the kinematic arm moves at the commanded velocity (0.01 % slack)
    w.close()


def test_facing_goal_ignores_a_joint_1_encoder_bias():
    w = make_world((70, 30, 0, 60, 0, 45, 0), faults=[FaultSpec(t=0.0, kind="encoder_bias", joint=1, value_deg=5.0)])
    q_enc = w.joint_state().positions
    truth = w.ground_truth().tool_azimuth
    fc = facing_velocity(list(w.cameras.values()), observe_all(w, q_enc), truth, w.model, q_enc, 1.0)
    # the arm already faces the person: the images say so although the encoder is 5 deg off
    assert fc.ok and abs(math.degrees(fc.azimuth_error)) < 0.5
    w.close()


@pytest.mark.parametrize("kind", ["uv", "rtheta"])
def test_image_based_law_drives_the_pa10_to_the_goal_within_joint_limits(kind):
    P_T = default_points_tool()
    names = list(P_T)
    w = make_world((70, 25, 0, 70, 0, 50, 0))            # show the goal
    cams = list(w.cameras.values())
    q = w.joint_state().positions
    X_goal = w.model.tool_pose(q)
    goal = stacking.stack_observed(cams, X_goal, P_T, observe_all(w, q), kind, names)
    w.close()
    w = make_world((100, 35, -15, 55, 10, 60, 20), drive=True)
    vmax = 0.1 * w.model.max_velocity                     # tight limits, so that they bind
    dp0 = pose_disagreement(w.model.tool_pose(w.ground_truth().q), X_goal)[0]
    scales, ratio = [], 0.0
    for _ in range(55):
        q = w.joint_state().positions
        X = w.model.tool_pose(q)
        st = stacking.stack_observed(cams, X, P_T, observe_all(w, q), kind, names)
        e = control.feature_error(np.nan_to_num(st.s), np.nan_to_num(goal.s), st.is_angle)
        V = control.control_law(st.J, e, 2.0, st.valid & goal.valid)
        qd, scale = control.joint_velocities(w.model.jacobian(q, "tool"), body_to_base(X, V), vmax)
        scales.append(scale)
        w.controller.v = qd
        for _ in range(2):
            w.step_to(w.t + 0.05)
            ratio = max(ratio, float(np.max(np.abs(w.ground_truth().qdot) / vmax)))
    dp, da = pose_disagreement(w.model.tool_pose(w.ground_truth().q), X_goal)
    assert dp0 > 0.25
    assert dp < 0.005 and math.degrees(da) < 1.0, (dp, math.degrees(da))
    assert min(scales) < 0.5                              # the limits were binding ...
    assert ratio <= 1.0 + 1e-3                            # ... and respected
    w.close()
