"""Proximity: FCL distances against analytic segment-segment distances, and the known FCL traps."""

from __future__ import annotations

import math

import fcl
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from helpers_supervisor import person, pole_link
from safetyd import geometry, proximity
from safetyd.arm_model import ArmModel
from safetyd.types import LinkState


def segment_distance(p1, q1, p2, q2):
    """Closest points of segments p1-q1 and p2-q2 (Ericson, Real-Time Collision Detection 5.1.9)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    if a <= 1e-12 and e <= 1e-12:
        return float(np.linalg.norm(r)), p1, p2
    if a <= 1e-12:
        s, t = 0.0, np.clip(f / e, 0, 1)
    else:
        c = d1 @ r
        if e <= 1e-12:
            t, s = 0.0, np.clip(-c / a, 0, 1)
        else:
            b = d1 @ d2
            den = a * e - b * b
            s = np.clip((b * f - c * e) / den, 0, 1) if den > 1e-12 else 0.0
            t = (b * s + f) / e
            if t < 0:
                t, s = 0.0, np.clip(-c / a, 0, 1)
            elif t > 1:
                t, s = 1.0, np.clip((b - c) / a, 0, 1)
    c1, c2 = p1 + s * d1, p2 + t * d2
    return float(np.linalg.norm(c1 - c2)), c1, c2


def link(a, b, r=0.06, va=(0, 0, 0), vb=(0, 0, 0), name="l"):
    return LinkState(name, np.asarray(a, float), np.asarray(b, float), r, np.asarray(va, float), np.asarray(vb, float))


def test_distance_matches_analytic_segment_distance_for_random_capsules():
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(300):
        a, b = rng.uniform(-1, 1, 3) + [0, 0, 1], rng.uniform(-1, 1, 3) + [0, 0, 1]
        r = rng.uniform(0.02, 0.12)
        t = person(*rng.uniform(-2.5, 2.5, 2), z_d=rng.uniform(0, 0.2))
        res = proximity.compute([link(a, b, r)], [t])
        pa, pb = proximity.person_segment(t)
        ref, _, _ = segment_distance(a, b, pa, pb)
        expect = max(ref - r - (t.radius_m + t.z_d), 0.0)
        assert res.distance[0] == pytest.approx(expect, abs=1e-6)
        if expect > 1e-3:
            checked += 1
            # nearest points: on each capsule's surface, and |p_person - p_link| = d
            assert np.linalg.norm(res.point_on_person[0] - res.point_on_link[0]) == pytest.approx(expect, abs=1e-6)
            assert segment_distance(a, b, res.point_on_link[0], res.point_on_link[0])[0] == pytest.approx(r, abs=1e-6)
            assert segment_distance(pa, pb, res.point_on_person[0], res.point_on_person[0])[0] == \
                pytest.approx(t.radius_m + t.z_d, abs=1e-6)
    assert checked > 150


def test_every_link_person_pair_is_reported_in_person_major_order():
    links = [link([0, 0, 0.5], [0, 0, 1.0], name="a"), link([0, 0, 1.0], [0.5, 0, 1.0], name="b")]
    tracks = [person(2.0, tid=7), person(-3.0, tid=9)]
    res = proximity.compute(links, tracks)
    pairs = res.pairs()
    assert [(p.track_id, p.link) for p in pairs] == [(7, "a"), (7, "b"), (9, "a"), (9, "b")]
    # person 7 at x=2: link b reaches x=0.5 -> d = 2 - 0.5 - 0.06 - (0.25 + 0.05)
    assert pairs[1].distance == pytest.approx(2.0 - 0.5 - 0.06 - 0.30, abs=1e-9)
    assert pairs[2].distance == pytest.approx(3.0 - 0.06 - 0.30, abs=1e-9)


def test_person_capsule_stands_on_the_floor_up_to_its_height_and_is_inflated_by_z_d():
    t = person(0.0, z_d=0.07)            # height 1.8, radius 0.25
    over_head = link([-0.5, 0, 1.8 + 0.3], [0.5, 0, 1.8 + 0.3], r=0.05)
    res = proximity.compute([over_head], [t])
    # top of the inflated body: axis top 1.8 - 0.25 plus radius 0.25 + z_d
    assert res.distance[0] == pytest.approx(0.3 - 0.07 - 0.05, abs=1e-9)
    res0 = proximity.compute([over_head], [person(0.0, z_d=0.0)])
    assert res0.distance[0] - res.distance[0] == pytest.approx(0.07, abs=1e-9)


def test_arm_model_capsules_give_the_analytic_distance_to_a_person_in_front():
    arm = ArmModel.load("pa10")
    links = arm.link_states(np.zeros(arm.n), np.zeros(arm.n))
    t = person(1.2, 0.3)
    res = proximity.compute(links, [t])
    pa, pb = proximity.person_segment(t)
    for k, l in enumerate(links):
        ref = max(segment_distance(l.a, l.b, pa, pb)[0] - l.radius - t.radius_m - t.z_d, 0.0)
        assert res.distance[k] == pytest.approx(ref, abs=1e-6), l.name
    assert len(res) == len(arm.capsules) - sum(c.link == arm.root for c in arm.capsules)


# ---------------------------------------------------------------- FCL traps
def test_trap_reused_distance_result_keeps_its_old_minimum_but_compute_does_not():
    req = fcl.DistanceRequest(enable_nearest_points=True)
    a = proximity.link_object(np.array([0, 0, 0.0]), np.array([0, 0, 0.5]), 0.1)
    b = proximity.link_object(np.array([1, 0, 0.0]), np.array([1, 0, 0.5]), 0.1)
    res = fcl.DistanceResult()
    fcl.distance(a, b, req, res)
    assert res.min_distance == pytest.approx(0.8)
    b.setTranslation(np.array([3.0, 0, 0.25]))
    fcl.distance(a, b, req, res)
    assert res.min_distance == pytest.approx(0.8)          # the trap: stale, keeps the old minimum
    # our compute: same objects' worth of inputs moved between calls -> fresh answers
    near = proximity.compute([link([0, 0, 0.5], [0, 0, 1.0], r=0.1)], [person(1.0)])
    far = proximity.compute([link([0, 0, 0.5], [0, 0, 1.0], r=0.1)], [person(3.0)])
    assert near.distance[0] == pytest.approx(1.0 - 0.1 - 0.3)
    assert far.distance[0] == pytest.approx(3.0 - 0.1 - 0.3)


def test_trap_collision_manager_not_updated_misses_contact_but_broadphase_helper_does_not():
    a = proximity.link_object(np.array([0, 0, 0.0]), np.array([0, 0, 0.5]), 0.1)
    b = proximity.link_object(np.array([5, 0, 0.0]), np.array([5, 0, 0.5]), 0.1)
    m1, m2 = fcl.DynamicAABBTreeCollisionManager(), fcl.DynamicAABBTreeCollisionManager()
    m1.registerObjects([a]), m2.registerObjects([b])
    m1.setup(), m2.setup()
    b.setTranslation(np.array([0.05, 0, 0.25]))             # now overlapping a
    stale = fcl.CollisionData()
    m1.collide(m2, stale, fcl.defaultCollisionCallback)
    assert not stale.result.is_collision                    # the trap: AABBs still at the old place
    m2.update()
    fresh = fcl.CollisionData()
    m1.collide(m2, fresh, fcl.defaultCollisionCallback)
    assert fresh.result.is_collision
    # the helper rebuilds and update()s its managers on every call
    l = [link([0, 0, 0.5], [0, 0, 1.0], r=0.1)]
    assert proximity.broadphase_min_distance(l, [person(5.0)]) == pytest.approx(5.0 - 0.4)
    assert proximity.broadphase_min_distance(l, [person(0.2)]) == 0.0


def test_broadphase_minimum_equals_the_smallest_pair_distance():
    rng = np.random.default_rng(5)
    arm = ArmModel.load("pa10")
    links = arm.link_states(rng.uniform(-1, 1, arm.n), np.zeros(arm.n))
    tracks = [person(*rng.uniform(-3, 3, 2), tid=i) for i in range(6)]
    tracks = [t for t in tracks if np.hypot(*t.xy) > 1.3]
    assert tracks
    res = proximity.compute(links, tracks)
    assert proximity.broadphase_min_distance(links, tracks) == pytest.approx(res.distance.min(), abs=1e-6)


def test_trap_fcl_quaternion_order_is_wxyz_not_pybullets_xyzw():
    # a quarter turn about x tips the capsule's axis from +z to -y; read as (w, x, y, z),
    # the same four numbers are a quarter turn about z, which leaves the axis on +z
    R = Rotation.from_euler("x", 90, degrees=True)
    q_xyzw = R.as_quat()                                     # pybullet / scipy order: (0.707, 0, 0, 0.707)
    p = np.array([0.2, -0.1, 1.0])
    cap = fcl.Capsule(0.05, 1.6)
    # a small sphere 0.1 m beyond the capsule's +z tip, where the correct orientation puts it
    tip = p + R.as_matrix() @ [0, 0, 0.8 + 0.05 + 0.1 + 0.05]
    target = fcl.CollisionObject(fcl.Sphere(0.05), fcl.Transform(tip))
    req = fcl.DistanceRequest()

    def dist(tf):
        return fcl.distance(fcl.CollisionObject(cap, tf), target, req, fcl.DistanceResult())

    by_matrix = dist(fcl.Transform(R.as_matrix(), p))
    assert by_matrix == pytest.approx(0.1, abs=1e-9)
    assert dist(proximity.transform_from_xyzw(q_xyzw, p)) == pytest.approx(by_matrix, abs=1e-9)
    assert dist(fcl.Transform(geometry.quat_xyzw_to_wxyz(q_xyzw), p)) == pytest.approx(by_matrix, abs=1e-9)
    assert dist(fcl.Transform(q_xyzw, p)) > 0.5   # the trap: xyzw read as wxyz


def test_link_orientation_quaternion_maps_z_onto_the_link_axis():
    rng = np.random.default_rng(11)
    for u in [*rng.normal(size=(50, 3)), [0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0]]:
        u = np.asarray(u) / np.linalg.norm(u)
        q_wxyz = proximity.quat_wxyz_z_to(*u)
        R = geometry.quat_xyzw_to_matrix(geometry.quat_wxyz_to_xyzw(q_wxyz))
        assert R @ [0, 0, 1] == pytest.approx(u, abs=1e-9)
        assert proximity.rotation_z_to(u) @ [0, 0, 1] == pytest.approx(u, abs=1e-9)


def test_trap_overlap_returns_negative_from_fcl_and_counts_as_zero():
    a = proximity.link_object(np.array([0, 0, 0.5]), np.array([0, 0, 1.5]), 0.1)
    raw = fcl.distance(a, proximity.person_object(person(0.1)), fcl.DistanceRequest(), fcl.DistanceResult())
    assert raw < 0.0                                         # -1 or minus the penetration depth
    res = proximity.compute([link([0, 0, 0.5], [0, 0, 1.5], r=0.1)], [person(0.1)])
    assert res.distance[0] == 0.0
    assert proximity.clean_distance(-1.0) == 0.0
    assert proximity.clean_distance(float("nan")) == 0.0
    assert proximity.clean_distance(0.25) == 0.25


# ---------------------------------------------------------------- closing speed
def test_link_moving_toward_the_person_closes_at_its_speed_and_away_is_negative():
    t = person(2.0)
    toward = proximity.compute([pole_link(+0.7)], [t])
    away = proximity.compute([pole_link(-0.7)], [t])
    sideways = proximity.compute([pole_link(0.0)], [t])
    assert toward.speed_toward[0] == pytest.approx(0.7)
    assert away.speed_toward[0] == pytest.approx(-0.7)
    assert sideways.speed_toward[0] == pytest.approx(0.0)


def test_closing_speed_is_the_fastest_end_of_a_rotating_link():
    # link along +y, pivoting about its near end a; its far end b swings toward the person at +x
    l = link([1.0, 0, 1.0], [1.0, 1.0, 1.0], va=(0, 0, 0), vb=(0.9, 0, 0))
    res = proximity.compute([l], [person(2.0, 0.0)])
    # nearest point is at the a end (speed 0) but b closes at 0.9 along the same direction
    assert res.point_on_link[0][1] == pytest.approx(0.0, abs=1e-6)
    assert res.speed_toward[0] == pytest.approx(0.9, abs=1e-6)


def test_contact_uses_the_horizontal_direction_to_the_person():
    l = link([0, 0, 0.5], [0, 0, 1.5], r=0.1, va=(0.5, 0.2, 0), vb=(0.5, 0.2, 0))
    res = proximity.compute([l], [person(0.3, 0.0)])
    assert res.distance[0] == 0.0
    assert res.speed_toward[0] == pytest.approx(0.5, abs=1e-9)
    # degenerate (person axis through the link axis): the full speed counts
    res = proximity.compute([l], [person(0.0, 0.0)])
    assert res.speed_toward[0] == pytest.approx(math.hypot(0.5, 0.2), abs=1e-9)


def test_no_people_or_no_links_gives_no_pairs():
    assert len(proximity.compute([pole_link()], [])) == 0
    assert len(proximity.compute([], [person(1.0)])) == 0
    assert proximity.compute([pole_link()], []).pairs()[:] == ()
