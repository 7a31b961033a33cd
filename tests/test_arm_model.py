"""The daemon's arm model agrees with pybullet and with finite differences."""

import math

import numpy as np
import pybullet as p
import pytest

from safetyd.arm_model import MARK_LINKS, ArmModel


@pytest.fixture(scope="module")
def arm():
    return ArmModel.load("pa10")


def test_pa10_chain_from_its_dh_lengths(arm):
    assert arm.n == 7
    # straight up: base top 0.40 + d1 0.317 + d3 0.45 + d5 0.48 + d7 0.07 + tool 0.14
    assert arm.tool_pose(np.zeros(7))[2, 3] == pytest.approx(0.40 + 0.317 + 0.45 + 0.48 + 0.07 + 0.14)
    assert math.degrees(arm.upper[0]) == pytest.approx(177)
    assert np.all(arm.max_velocity > 0)


def test_forward_kinematics_matches_pybullet(arm):
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(arm.path, useFixedBase=True, physicsClientId=cid)
        rng = np.random.default_rng(0)
        for _ in range(20):
            q = rng.uniform(arm.lower, arm.upper)
            for i in range(7):
                p.resetJointState(body, i, q[i], physicsClientId=cid)
            poses = arm.link_poses(q)
            for li in range(p.getNumJoints(body, physicsClientId=cid)):
                name = p.getJointInfo(body, li, physicsClientId=cid)[12].decode()
                st = p.getLinkState(body, li, computeForwardKinematics=True, physicsClientId=cid)
                assert np.allclose(st[4], poses[name][:3, 3], atol=1e-6), name
    finally:
        p.disconnect(cid)


def test_jacobian_and_link_velocities_match_finite_differences(arm):
    rng = np.random.default_rng(1)
    q = rng.uniform(arm.lower, arm.upper) * 0.5
    qd = rng.uniform(-1, 1, 7)
    eps = 1e-6
    states = arm.link_states(q, qd)
    ahead = arm.link_states(q + eps * qd, qd)
    behind = arm.link_states(q - eps * qd, qd)
    for s, a, b in zip(states, ahead, behind):
        assert np.allclose((a.a - b.a) / (2 * eps), s.va, atol=1e-6)
        assert np.allclose((a.b - b.b) / (2 * eps), s.vb, atol=1e-6)
    J = arm.jacobian(q, "tool")
    num = np.column_stack([(arm.tool_pose(q + eps * e)[:3, 3] - arm.tool_pose(q - eps * e)[:3, 3]) / (2 * eps)
                           for e in np.eye(7)])
    assert np.max(np.abs(num - J[:3])) < 1e-8


def test_mark_has_five_points_on_the_tool(arm):
    pts = arm.mark_points(np.zeros(7))
    assert set(pts) == set(MARK_LINKS)
    tool = arm.tool_pose(np.zeros(7))[:3, 3]
    assert all(0.02 < np.linalg.norm(v - tool) < 0.15 for v in pts.values())


def test_the_marks_spheres_are_part_of_the_arm_the_distances_see(arm):
    """The mark's five spheres (radius 3 cm) stand up to 5.5 cm out of the wrist's capsule; they had
    visual shapes only, so a person touching them was, for FCL and for the ground truth, 4-5 cm away
    (review finding).  Each is now a collision sphere: a zero-length capsule of the arm."""
    q = np.radians([20, 30, -10, 60, 15, 40, 30])
    states = {s.name: s for s in arm.link_states(q, np.zeros(7))}
    marks = arm.mark_points(q)
    for name in MARK_LINKS:
        s = states[name]
        assert np.allclose(s.a, marks[name]) and np.allclose(s.b, marks[name]) and s.radius == 0.03
    # mark1 reaches past every other capsule: the point 3 cm beyond its centre, away from the tool axis
    tool = arm.tool_pose(q)
    out = marks["mark1"] + 0.03 * tool[:3, 0]
    def dist(s, p):
        ab = s.b - s.a
        t = 0.0 if not ab.any() else float(np.clip((p - s.a) @ ab / (ab @ ab), 0, 1))
        return float(np.linalg.norm(p - (s.a + t * ab))) - s.radius
    others = min(dist(s, out) for n, s in states.items() if n not in MARK_LINKS)
    assert others > 0.04 and abs(dist(states["mark1"], out)) < 1e-9



def test_links_come_in_chain_order_whatever_the_files_order_of_links(arm, tmp_path):
    """The order of <link> elements in a URDF means nothing; ``link_states`` lists the chain from the
    base out, side branches (the mark's balls) after the link they hang from: the arm mask widens the
    last link that is not a ball, the tool's (review: with w2 written first, w1 was widened)."""
    import re
    from importlib import resources
    pa10 = (resources.files("safetyd") / "models" / "pa10.urdf").read_text()
    blocks = {m.group(1): m.group(0) for m in re.finditer(r'  <link name="(\w+)">.*?</link>\n', pa10, re.S)}
    moved = pa10.replace(blocks["w2"], "").replace(blocks["mark2"], "")
    first = re.search(r'  <link name="\w+">', moved).start()
    moved = moved[:first] + blocks["mark2"] + blocks["w2"] + moved[first:]
    path = tmp_path / "reordered.urdf"
    path.write_text(moved)
    q = np.radians([30.0, 30.0, 0.0, 60.0, 0.0, 45.0, 0.0])
    want = [(l.name, l.a.tolist(), l.b.tolist(), l.radius) for l in arm.link_states(q, np.zeros(7))]
    got = [(l.name, l.a.tolist(), l.b.tolist(), l.radius) for l in ArmModel.load(str(path)).link_states(q, np.zeros(7))]
    assert [n for n, *_ in want] == ["s1", "s2", "s3", "e1", "e2", "w1", "w2", *MARK_LINKS]
    assert got == want
