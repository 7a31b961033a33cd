"""Visual pose of the end-effector over random arm poses (rendered frames, both
cameras, the pose check's path: mark by colour, occlusion correction, estimate)."""

import math

import numpy as np
import pytest

from safetyd import geometry
from safetyd.config import load_zones
from safetyd.servo.mark import MarkDetector, observe_weighted, predict_mark_px
from safetyd.servo.occlusion import MarkOcclusion
from safetyd.servo.pose_estimate import estimate_tool_pose, pose_disagreement

sim_world = pytest.importorskip("sim.world")
from sim.spec import WorldSpec  # noqa: E402

ZONES = load_zones("zones/lab.yaml")
N_POSES = 36


def random_poses(n, seed=5):
    """Joint 1 anywhere, the others over the range where the tool stays above the cameras."""
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-180, 180), rng.uniform(0, 40), rng.uniform(-40, 40), rng.uniform(30, 100),
             rng.uniform(-40, 40), rng.uniform(20, 90), rng.uniform(-90, 90)) for _ in range(n)]


@pytest.fixture(scope="module")
def results():
    out = []
    det = MarkDetector()
    for qd in random_poses(N_POSES):
        w = sim_world.World(WorldSpec(zones=ZONES, arm_task=[(0.0, tuple(qd))], sensor_noise_sigma=2.0, face_px=192))
        w.step_to(0.05)
        q = w.joint_state().positions
        X_true = w.model.tool_pose(q)
        occ = MarkOcclusion(w.model)
        mp = w.model.mark_points(q)
        cams = list(w.cameras.values())
        imgs = [w.render(c.name) for c in cams]
        blobs = [len(det.find(img, predict_mark_px(c, mp))) for c, img in zip(cams, imgs)]
        ow = [observe_weighted(c, img, mp, det, occlusion=occ.predict(c, q)) for c, img in zip(cams, imgs)]
        X, res, ok = estimate_tool_pose(cams, [o for o, _ in ow], X_true @ geometry.pose_rpy(
            [0.03, -0.02, 0.02], [0.05, -0.04, 0.08]), weights=[wt for _, wt in ow])
        dp, da = pose_disagreement(X, X_true)
        far = max(float(np.linalg.norm(X_true[:3, 3] - c.position_B)) for c in cams)
        out.append(dict(q=qd, blobs=min(blobs), far=far, ok=ok, dp=dp, da=math.degrees(da), rms=res))
        w.close()
    return out


def test_within_1cm_and_3deg_with_the_mark_in_both_cameras(results):
    seen = [r for r in results if r["blobs"] >= 2]
    assert len(seen) >= 0.6 * N_POSES
    for r in seen:
        assert r["ok"], r
        assert r["dp"] <= 0.01, r
        assert r["da"] <= 3.0, r


def test_within_2deg_with_the_tool_within_1_1m_of_both_cameras(results):
    # the orientation error grows with the distance: ~0.15 px per point on a 14 cm mark;
    # from 1.1 to 1.5 m the worst seen is 2.6 deg (docs/servoing.md section 4)
    near = [r for r in results if r["blobs"] >= 2 and r["far"] <= 1.1]
    assert len(near) >= 8
    for r in near:
        assert r["da"] <= 2.0, r


def test_typical_errors(results):
    both = [r for r in results if r["blobs"] >= 2]
    da = np.array([r["da"] for r in both])
    assert np.median(da) < 1.0 and np.percentile(da, 90) < 1.7
