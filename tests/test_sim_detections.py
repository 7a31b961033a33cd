"""The detections fidelity: noisy ground-truth blobs with occlusion and health."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from safetyd.config import load_zones
from safetyd.geometry import wrap_angle
from safetyd.types import Command, CommandMode
from sim.hardware import SimHardware
from sim.spec import DetectionNoise, FaultSpec, HumanSpec, LightEvent, WorldSpec
from sim.world import World

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def lab():
    return load_zones(ROOT / "zones" / "lab.yaml")


def _run(lab, t_end, humans=(), lighting=(), faults=(), task="idle", noise=DetectionNoise()):
    w = World(WorldSpec(zones=lab, humans=humans, lighting=lighting, faults=faults, arm_task=task,
                        face_px=64, detection_noise=noise, seed=5))
    hw = SimHardware(w, detections=True)
    outs = []
    t = 0.0
    while t < t_end - 1e-9:
        t += 1 / 30
        w.apply(Command(t, CommandMode.MOVE, 1.0))
        w.step_to(t)
        assert hw.read_frames() == []               # nothing is rendered in this fidelity
        outs += hw.read_perception()
    return w, outs


def test_bearings_are_within_noise_of_the_truth(lab):
    person = HumanSpec("h", path=((0.0, -1.5, 2.0), (6.0, 1.5, 2.0)))
    w, outs = _run(lab, 6.0, humans=(person,))
    errs, misses, n = [], 0, 0
    for o in outs:
        if not o.health.ready:
            continue
        n += 1
        if not o.blobs:
            misses += 1
            continue
        (b,) = o.blobs
        # the truth at the blob's stamp (the frame it describes)
        t = o.health.stamp
        x, y = -1.5 + 0.5 * t, 2.0
        cam = w.cameras[o.health.camera]
        th, _ = cam.bearing_base(np.array([[x, y, 0.45]]))
        errs.append(wrap_angle(b.azimuth - th[0]))
        assert b.pattern_id == (101 if o.health.camera == "left" else 201)
        assert b.incidence_top < b.incidence_bottom <= cam.max_incidence + 1e-12
    errs = np.degrees(errs)
    assert len(errs) > 100
    assert abs(np.mean(errs)) < 0.25
    assert 0.4 < np.std(errs) < 1.0
    assert 0.0 < misses / n < 0.12


def test_outputs_arrive_one_frame_late_and_health_starts_unready(lab):
    w, outs = _run(lab, 1.6)
    left = [o for o in outs if o.health.camera == "left"]
    seqs = [o.health.seq for o in left]
    assert seqs == list(range(len(seqs)))
    assert len(seqs) == round(1.6 * 15)               # frame 24 (t = 1.6) is still in flight
    assert all(not o.health.ready for o in left if o.health.stamp < 0.999)
    assert all(o.health.ready for o in left if o.health.stamp >= 1.0)


def test_a_person_behind_the_arm_is_hidden_from_one_camera(lab):
    # on the x axis beyond the arm's column: hidden from 'left' (x=-0.35) but not from 'right'
    hidden = HumanSpec("h", path=((0.0, 2.2, 0.0),))
    w, outs = _run(lab, 2.0, humans=(hidden,), noise=DetectionNoise(miss_probability=0.0))
    ready = [o for o in outs if o.health.ready]
    assert ready
    assert all(not o.blobs for o in ready if o.health.camera == "left")
    assert all(len(o.blobs) == 1 for o in ready if o.health.camera == "right")
    # and in the open, both see it
    w2, outs2 = _run(lab, 2.0, humans=(HumanSpec("h", path=((0.0, 2.2, 1.5),)),),
                     noise=DetectionNoise(miss_probability=0.0))
    assert all(len(o.blobs) == 1 for o in outs2 if o.health.ready)


def test_half_widths_are_within_a_pixel_of_the_body_s_span_and_unknown_when_partly_hidden(lab):
    # a person walking across the room in the open: half width asin(r / rho) + noise of WIDTH_SIGMA_PX
    from sim.detections import WIDTH_SIGMA_PX
    person = HumanSpec("h", radius_m=0.25, path=((0.0, -1.5, 2.0), (6.0, 1.5, 2.0)))
    w, outs = _run(lab, 6.0, humans=(person,), noise=DetectionNoise(miss_probability=0.0))
    z = []
    for o in outs:
        if not o.health.ready:
            continue
        (b,) = o.blobs
        t = o.health.stamp
        cam = w.cameras[o.health.camera]
        rho = math.hypot(-1.5 + 0.5 * t - cam.position_B[0], 2.0 - cam.position_B[1])
        r_px = 2 * cam.radius_px / math.pi * 0.5 * (b.incidence_top + b.incidence_bottom)
        z.append((b.half_width - math.asin(0.25 / rho)) / (WIDTH_SIGMA_PX / r_px))
    z = np.array(z)
    assert len(z) > 100 and np.all(np.isfinite(z))
    assert abs(z.mean()) < 0.25 and 0.7 < z.std() < 1.3          # a standard normal, give or take the noise
    # partly hidden behind the arm's column (left camera) or in the open (right): no width, or a width
    _, outs2 = _run(lab, 2.0, humans=(HumanSpec("h", path=((0.0, 2.2, 0.75),)),),
                    noise=DetectionNoise(miss_probability=0.0))
    ready = [o for o in outs2 if o.health.ready and o.blobs]
    left = [b.half_width for o in ready if o.health.camera == "left" for b in o.blobs]
    right = [b.half_width for o in ready if o.health.camera == "right" for b in o.blobs]
    assert left and all(math.isnan(v) for v in left)
    assert right and all(math.isfinite(v) for v in right)


def test_light_step_rebuilds_and_blackout_is_dark(lab):
    w, outs = _run(lab, 3.7, lighting=(LightEvent(1.5, 0.3),),
                   faults=(FaultSpec(2.6, "blackout", camera="right", duration_s=0.2),))
    left = {round(o.health.stamp, 3): o.health for o in outs if o.health.camera == "left"}
    right = {round(o.health.stamp, 3): o.health for o in outs if o.health.camera == "right"}
    assert left[1.467].ready
    assert left[1.533].rebuilding and not left[1.533].ready
    assert left[2.067].ready and not left[2.067].rebuilding
    assert right[2.667].dark and not right[2.667].ready
    assert not right[2.533].dark and right[2.533].ready
    assert right[3.6].ready and not right[3.6].dark              # rebuilt 0.5 s after the light came back


def test_noise_fault_is_a_rebuilding_camera_as_in_the_pixel_pipeline(lab):
    """tests/test_perception_noise_fault.py measures it on rendered frames."""
    person = HumanSpec("h", path=((0.0, -2.5, -1.0), (4.0, -2.5, 1.0)))      # in the open for the left camera
    w, outs = _run(lab, 3.5, humans=(person,), faults=(FaultSpec(1.5, "noise", camera="left", duration_s=1.0),))
    left = [o for o in outs if o.health.camera == "left"]
    right = [o for o in outs if o.health.camera == "right"]
    during = [o for o in left if 1.55 <= o.health.stamp < 2.5]
    assert during and all(o.health.rebuilding and not o.health.ready and not o.blobs for o in during)
    after = [o for o in left if o.health.stamp >= 3.05]            # rebuild_s = 0.5 s after the fault ends
    assert after and all(o.health.ready for o in after) and sum(len(o.blobs) for o in after) >= len(after) - 1
    assert all(o.health.ready for o in right if o.health.stamp > 1.2)   # the other camera is not affected


def test_dropout_gives_no_outputs_and_freeze_repeats_the_last(lab):
    person = HumanSpec("h", path=((0.0, -1.5, 2.0), (4.0, 1.5, 2.0)))
    w, outs = _run(lab, 3.0, humans=(person,),
                   faults=(FaultSpec(1.5, "dropout", camera="left", duration_s=0.5),
                           FaultSpec(1.5, "freeze", camera="right", duration_s=0.5)))
    left = [o for o in outs if o.health.camera == "left"]
    right = [o for o in outs if o.health.camera == "right"]
    assert not any(1.5 <= o.health.stamp < 2.0 for o in left)
    frozen = [o for o in right if o.health.seq == 22]       # the last frame before t = 1.5 (1.467)
    assert len(frozen) == 1 + 7                             # then frame times 1.533 ... 1.933
    assert all(o == frozen[0] for o in frozen)
    assert any(o.health.seq > 22 for o in right)


def test_vectorised_segment_distances_match_the_scalar_solution():
    from sim.ground_truth import segment_distance, segment_distances

    rng = np.random.default_rng(1)
    P0, P1 = rng.normal(size=(40, 3)), rng.normal(size=(40, 3))
    Q0, Q1 = rng.normal(size=(8, 3)), rng.normal(size=(8, 3))
    Q1[2] = Q0[2]                                  # a sphere
    P1[5] = P0[5]                                  # a point
    Q1[4] = Q0[4] + (P1[3] - P0[3])                # parallel to one segment
    D = segment_distances(P0, P1, Q0, Q1)
    R = np.array([[segment_distance(P0[i], P1[i], Q0[j], Q1[j]) for j in range(8)] for i in range(40)])
    assert np.allclose(D, R, atol=1e-12)
    # and against dense sampling (the scalar solution itself is right)
    u = np.linspace(0, 1, 801)[:, None]
    i, j = 7, 6
    A, B = P0[i] + u * (P1[i] - P0[i]), Q0[j] + u * (Q1[j] - Q0[j])
    assert D[i, j] == pytest.approx(np.linalg.norm(A[:, None] - B[None], axis=-1).min(), abs=2e-3)


def test_one_pass_over_all_cameras_and_people_is_the_per_person_computation(lab):
    """sim.detections tests every sight line of every camera and person in one
    segment-distance pass: visibility and the head-top incidence are exactly what
    one pass per camera and person (against the arm and the *other* people) gives."""
    from sim.detections import SimDetections
    from sim.ground_truth import segment_distances

    rng = np.random.default_rng(7)
    humans = tuple(HumanSpec(f"h{i}", path=((0.0, *rng.uniform(-1.6, 1.6, 2)), (3.0, *rng.uniform(-1.6, 1.6, 2))))
                   for i in range(4))
    w = World(WorldSpec(zones=lab, humans=humans, arm_task="sweep", face_px=64, seed=3))
    det = SimDetections(w)
    lenses = [det._lens[n] for n in w.camera_names]
    checked = hidden = 0
    for t in np.arange(0.1, 3.0, 0.1):
        w.step_to(float(t))
        occ = det._occluders(w.ground_truth())
        people, (arm_a, arm_b, arm_r), (ppl_a, ppl_b, ppl_r) = occ
        if not people:
            continue
        sights = det._sights(lenses, occ)
        for lens, sight in zip(lenses, sights):
            for n, (_, p) in enumerate(people):
                others = [m for m in range(len(people)) if m != n]
                pts = det.body_points(lens.position_B[None, :], [p])[0, 0]
                _, alpha = lens.bearing_base(pts)
                c = np.broadcast_to(lens.position_B, pts.shape)
                d = segment_distances(c, pts, np.concatenate([arm_a, ppl_a[others]]),
                                      np.concatenate([arm_b, ppl_b[others]]))
                blocked = np.any(d < np.concatenate([arm_r, ppl_r[others]])[None, :], axis=1)
                in_view = alpha <= lens.max_incidence
                assert sight.vis[n] == float(np.mean(in_view & ~blocked))
                top = np.array([[p.xy[0], p.xy[1], p.height_m]])
                if np.any(segment_distances(lens.position_B[None, :], top, arm_a, arm_b) < arm_r[None, :]):
                    seen = in_view & ~np.any(segment_distances(c, pts, arm_a, arm_b) < arm_r[None, :], axis=1)
                    assert sight.top_seen(n) == (float(alpha[seen].min()) if seen.any() else None)
                    hidden += 1
                else:
                    assert sight.top_seen(n) is None
                checked += 1
    assert checked > 100 and hidden > 0
