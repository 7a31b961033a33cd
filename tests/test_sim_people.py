"""The rendered person lies inside the ground truth's capsule (sim.people, sim.ground_truth).

A review found the torso of short wide people (0.9 m, r 0.3) standing 8 cm above the head top: the
cameras saw a body the truth did not have.  Checked here on what pybullet was given (its visual
shapes and link frames), over the campaign generator's and the scenario validator's ranges.
"""

import numpy as np
import pybullet as p
import pytest

from safetyd.scoring import segment_distance
from sim.people import body_parts, create_person_body
from sim.spec import HumanSpec

FLOAT32_M = 1e-6          # pybullet keeps shapes and frames in single precision


def _spec(h, r):
    return HumanSpec(id="p", height_m=float(h), radius_m=float(r), rgb=(200, 50, 50), path=((0.0, 0.0, 0.0),))


def _rendered_parts(client, spec):
    """[(name, segment a, segment b, radius)] of the body pybullet draws, standing at the origin."""
    body = create_person_body(client, spec, 0)
    p.resetBasePositionAndOrientation(body, [0, 0, 0], [0, 0, 0, 1], physicsClientId=client)
    out = []
    for v in p.getVisualShapeData(body, physicsClientId=client):
        link, geom, dims, frame = v[1], v[2], v[3], v[5]
        z = frame[2] if link == -1 else p.getLinkState(body, link, physicsClientId=client)[4][2] + frame[2]
        if geom == p.GEOM_CAPSULE:
            length, radius = dims[0], dims[1]
        else:
            assert geom == p.GEOM_SPHERE
            length, radius = 0.0, dims[0]
        out.append(({-1: "legs", 0: "torso", 1: "head"}[link], np.array([0, 0, z - length / 2]),
                    np.array([0, 0, z + length / 2]), radius))
    p.removeBody(body, physicsClientId=client)
    return out


def _protrusion(h, r, parts) -> float:
    """Largest distance by which any part sticks out of the truth capsule (segment (0,0,r)-(0,0,h-r), r):
    a ball of radius rad about c is inside iff dist(c, segment) + rad <= r; along a part's segment the
    distance is convex, so its end points are the worst."""
    A, B = np.array([0.0, 0.0, r]), np.array([0.0, 0.0, h - r])
    return max(segment_distance(c, c, A, B) + rad - r for _, a, b, rad in parts for c in (a, b))


@pytest.fixture(scope="module")
def client():
    c = p.connect(p.DIRECT)
    yield c
    p.disconnect(c)


# the campaign generator: heights 1.5-1.95 m, short people 0.9-1.4 m, radii 0.18-0.27 m (and the
# review's 0.30); the validator: 0.3 < h <= 2.5, 0.05 < r <= 0.6, h > 2 r (sim.people._check)
GENERATOR = [(h, r) for h in np.linspace(0.9, 1.95, 12) for r in np.linspace(0.18, 0.30, 7)]
VALIDATOR = [(h, r) for h in np.linspace(0.301, 2.5, 15) for r in np.linspace(0.051, 0.6, 12) if h > 2 * r * 1.0001]


@pytest.mark.parametrize("ranges", [GENERATOR, VALIDATOR], ids=["generator", "validator"])
def test_every_rendered_part_lies_inside_the_truth_capsule(client, ranges):
    worst = max((_protrusion(h, r, _rendered_parts(client, _spec(h, r))), h, r) for h, r in ranges)
    assert worst[0] <= FLOAT32_M, f"protrudes {worst[0]:.4f} m at h={worst[1]:.3f} r={worst[2]:.3f}"


def test_short_wide_person_fits_and_keeps_its_height(client):
    # the review's worst case: the torso top was 8.3 cm above the head top
    parts = _rendered_parts(client, _spec(0.9, 0.3))
    _, a, b, rad = next(x for x in parts if x[0] == "torso")
    assert b[2] + rad == pytest.approx(0.9, abs=FLOAT32_M)       # shrunk just enough: its top meets h
    assert rad < 0.3
    assert _protrusion(0.9, 0.3, parts) <= FLOAT32_M


def _old_shapes(h, r):
    """The body as sim.people built it before the fix (legs, torso, head: radius, length, centre z)."""
    r_head = min(0.115, 0.6 * r, h / 8)
    neck, r_legs, z_split = h - 2 * r_head, 0.8 * r, 0.48 * h
    legs_len = max(z_split - 2 * r_legs, 1e-3)
    torso_len = max(neck - z_split + 0.05 - 2 * r, 1e-3)
    return (r_legs, legs_len, r_legs + legs_len / 2, r, torso_len, z_split - 0.05 + r + torso_len / 2,
            r_head, h - r_head)


@pytest.mark.parametrize("h", [1.0, 1.2, 1.5, 1.6, 1.75, 1.8, 1.95])
@pytest.mark.parametrize("r", [0.18, 0.2, 0.22, 0.252, 0.27])
def test_bodies_that_fitted_render_exactly_as_before(h, r):
    """Every body that was already inside (all the library's people: 1.0 m children at 0.2-0.22 m
    among them) gets bit-identical shapes, so pixel scenarios see the same images."""
    b = body_parts(_spec(h, r))
    old = _old_shapes(h, r)
    assert old[5] + old[4] / 2 + r <= h          # it was inside
    assert (b.r_legs, b.legs_len, b.legs_z, b.r_torso, b.torso_len, b.torso_z, b.r_head, b.head_z) == old
