"""Visual pose of the end-effector over random arm poses (rendered frames, both
cameras, the pose check's path: mark by colour, occlusion correction, estimate).

The frames are antialiased (``WorldSpec.supersample`` = 2: 2 x 2 samples per
face pixel, averaged, as a sensor integrates over a pixel); point-sampled
frames put a 0.12 px rms aliasing floor under the sphere centroids, which is
2 deg at 1.2-1.4 m (docs/servoing.md section 4)."""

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
SUPERSAMPLE = 2


def random_poses(n, seed=5):
    """Joint 1 anywhere, the others over the range where the tool stays above the cameras."""
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-180, 180), rng.uniform(0, 40), rng.uniform(-40, 40), rng.uniform(30, 100),
             rng.uniform(-40, 40), rng.uniform(20, 90), rng.uniform(-90, 90)) for _ in range(n)]


def evaluate(poses, face_px=192, supersample=SUPERSAMPLE):
    """[{q, blobs (fewest found in a camera), far (m, tool to the farther camera), ok, dp (m), da (deg)}]."""
    out = []
    det = MarkDetector()
    for qd in poses:
        w = sim_world.World(WorldSpec(zones=ZONES, arm_task=[(0.0, tuple(qd))], sensor_noise_sigma=2.0,
                                      face_px=face_px, supersample=supersample))
        w.step_to(0.05)
        q = w.joint_state().positions
        X_true = w.model.tool_pose(q)
        occ = MarkOcclusion(w.model)
        mp = w.model.mark_points(q)
        cams = list(w.cameras.values())
        imgs = [w.render(c.name) for c in cams]
        blobs = [len(det.find(img, predict_mark_px(c, mp))) for c, img in zip(cams, imgs)]
        ow = [observe_weighted(c, img, mp, det, occlusion=occ.predict(c, q)) for c, img in zip(cams, imgs)]
        # start 3 cm and ~6 deg off
        X, res, ok = estimate_tool_pose(cams, [o for o, _ in ow], X_true @ geometry.pose_rpy(
            [0.03, -0.02, 0.02], [0.05, -0.04, 0.08]), weights=[wt for _, wt in ow])
        dp, da = pose_disagreement(X, X_true)
        far = max(float(np.linalg.norm(X_true[:3, 3] - c.position_B)) for c in cams)
        out.append(dict(q=qd, blobs=min(blobs), far=far, ok=ok, dp=dp, da=math.degrees(da), rms=res))
        w.close()
    return out


@pytest.fixture(scope="module")
def results():
    return evaluate(random_poses(N_POSES))


def test_within_1cm_and_2deg_with_the_mark_in_both_cameras(results):
    seen = [r for r in results if r["blobs"] >= 2]
    assert len(seen) >= 0.6 * N_POSES
    # the whole range: the error grows with the distance, and these poses reach 1.2-1.45 m
    assert sum(r["far"] > 1.2 for r in seen) >= 5
    for r in seen:
        assert r["ok"], r
        assert r["dp"] <= 0.01, r
        assert r["da"] <= 2.0, r


def test_typical_errors(results):
    both = [r for r in results if r["blobs"] >= 2]
    da = np.array([r["da"] for r in both])
    assert np.median(da) < 0.7 and np.percentile(da, 90) < 1.2


def pose_check_cost(poses, face_px=192, reps=7, supersample=SUPERSAMPLE):
    """CPU time (s) of one thread per camera of ``safetyd.pose_check.PoseCheck.error_m``
    on each pose's rendered frames (best of ``reps``), mean over the poses."""
    import time

    import cv2

    from safetyd.pose_check import JointHistory, PoseCheck
    from safetyd.types import Frame
    cv2.setNumThreads(1)
    total, pc = 0.0, None
    for qd in poses:
        w = sim_world.World(WorldSpec(zones=ZONES, arm_task=[(0.0, tuple(qd))], sensor_noise_sigma=2.0,
                                      face_px=face_px, supersample=supersample))
        w.step_to(0.05)
        q = w.joint_state().positions
        frames = [Frame(camera=c, seq=0, stamp=0.0, image=w.render(c)) for c in w.cameras]
        pc = pc or PoseCheck(list(w.cameras.values()), w.model, confirm=1)
        history = JointHistory()
        history.add(0.0, q)
        pc.error_m(frames, history)
        best = math.inf
        for _ in range(reps):
            t = time.process_time()
            pc.error_m(frames, history)
            best = min(best, time.process_time() - t)
        total += best / len(frames)
        w.close()
    return total / len(poses)


if __name__ == "__main__":          # the figures of docs/servoing.md section 4 (random poses)
    import argparse
    import os
    for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(v, "1")
    ap = argparse.ArgumentParser()
    ap.add_argument("--poses", type=int, default=N_POSES)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--face-px", type=int, default=192)
    ap.add_argument("--supersample", type=int, default=SUPERSAMPLE, help="1: point-sampled frames")
    ap.add_argument("--cost", action="store_true", help="print the pose check's CPU time per camera instead")
    a = ap.parse_args()
    if a.cost:
        ms = 1e3 * pose_check_cost(random_poses(a.poses, a.seed), a.face_px, supersample=a.supersample)
        print(f"pose check: {ms:.2f} ms CPU per camera ({a.poses} poses, seed {a.seed}, {a.face_px} px faces, "
              f"supersample {a.supersample}, "
              f"one thread, best of 7 per pose)")
        raise SystemExit
    rs = [r for r in evaluate(random_poses(a.poses, a.seed), a.face_px, a.supersample) if r["blobs"] >= 2]
    da = np.array([r["da"] for r in rs])
    near = [r["da"] for r in rs if r["far"] <= 1.1]
    print(f"{a.poses} poses (seed {a.seed}, {a.face_px} px faces, supersample {a.supersample}), {len(rs)} with >= 2 mark points in both cameras, "
          f"{sum(r['ok'] for r in rs)} ok: position max {1e3 * max(r['dp'] for r in rs):.1f} mm; orientation "
          f"median {np.median(da):.2f}, p90 {np.percentile(da, 90):.2f}, max {da.max():.2f} deg; tool within 1.1 m "
          f"of both cameras ({len(near)}): max {max(near, default=float('nan')):.2f} deg")
