"""People: upright bodies moved kinematically along piecewise-linear paths.

A person of height h and radius r is drawn as legs (a capsule in a darker
shade of the clothing colour), a torso (a capsule in the clothing colour) and
a head (a skin-coloured sphere), total height h, all inside the ground
truth's capsule (``body_parts``).  The bodies are visual only
(no collision with the arm), and exist only in a world that renders (the
``detections`` fidelity never creates them).  A person outside the room is
parked far away and not rendered.

Ground truth uses one upright capsule per person: segment from
(x, y, r) to (x, y, h - r), radius r, i.e. the body from floor to head top.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as p

from sim.spec import HumanSpec

PARK_POSITION = (0.0, 0.0, -500.0)


def path_state(path, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Position (2,) and velocity (2,) on a piecewise-linear path
    [(t, x, y), ...] at time t; clamped (velocity 0) outside its span."""
    P = np.asarray(path, dtype=float).reshape(-1, 3)
    return _path_state(P[:, 0], P[:, 1:], t)


def _path_state(ts: np.ndarray, xy: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    if len(ts) == 1 or t <= ts[0]:
        return xy[0].copy(), np.zeros(2)
    if t >= ts[-1]:
        return xy[-1].copy(), np.zeros(2)
    i = int(np.searchsorted(ts, t, side="right") - 1)
    dt = ts[i + 1] - ts[i]
    v = (xy[i + 1] - xy[i]) / dt
    return xy[i] + v * (t - ts[i]), v


@dataclass
class PersonBody:
    """A person's kinematic state; ``body_id`` is its pybullet body once the
    world has a render scene (None before: nothing is drawn)."""

    spec: HumanSpec
    body_id: int | None
    head_radius: float
    xy: np.ndarray
    v: np.ndarray
    in_room: bool = True
    ts: np.ndarray | None = None        # path times (k,)
    path_xy: np.ndarray | None = None   # path points (k, 2)


def _shade(rgb, k: float) -> list[float]:
    return [min(1.0, c / 255.0 * k) for c in rgb] + [1.0]


def _check(spec: HumanSpec) -> tuple[float, float, float]:
    """(height, radius, head radius); refuses a person shorter than twice its radius."""
    h, r = float(spec.height_m), float(spec.radius_m)
    if not (h > 2 * r > 0):
        raise ValueError(f"human {spec.id}: height_m {h} must exceed twice radius_m {r}")
    return h, r, min(0.115, 0.6 * r, h / 8)


@dataclass(frozen=True)
class BodyParts:
    """The rendered body of a person of height h, radius r, standing at the origin: legs and torso
    are capsules on the z axis ('length' the cylinder part, centred at *_z), the head a sphere."""

    r_legs: float
    legs_len: float
    legs_z: float
    r_torso: float
    torso_len: float
    torso_z: float
    r_head: float
    head_z: float


MIN_CAPSULE_LEN = 1e-3


def body_parts(spec: HumanSpec) -> BodyParts:
    """The body's shapes, all inside the ground truth's capsule (segment (0, 0, r)-(0, 0, h - r),
    radius r; tests/test_sim_people.py checks it over the generator's and the scenario validator's
    ranges).  A capsule of radius rt <= r on the axis, segment z0-z1, is inside iff rt <= z0 and
    z1 <= h - rt.

    The torso, radius r, spans z_split - 0.05 up to the head's bottom (the neck) when that span holds
    it (people of about 1.2 m and more at r 0.22), else is a minimal-length capsule from the same
    bottom, which overlaps the head.  For short wide people that capsule stood up to 8 cm above the
    head top, outside the truth capsule (a review found it): there, and only there, its radius is
    shrunk until its top meets h (every body that was inside renders exactly as before)."""
    h, r, r_head = _check(spec)
    neck = h - 2 * r_head
    r_legs = 0.8 * r
    z_split = 0.48 * h
    # capsule visual: 'length' is the cylinder part, along the shape's z
    legs_len = max(z_split - 2 * r_legs, MIN_CAPSULE_LEN)
    torso_len = max(neck - z_split + 0.05 - 2 * r, MIN_CAPSULE_LEN)
    r_torso = r
    if z_split - 0.05 + 2 * r + torso_len > h:       # its top above the head top: outside the truth
        r_torso = (h - z_split + 0.05 - torso_len) / 2    # > 0: z_split = 0.48 h
    torso_z = z_split - 0.05 + r_torso + torso_len / 2
    return BodyParts(r_legs, legs_len, r_legs + legs_len / 2, r_torso, torso_len, torso_z, r_head, h - r_head)


def create_person_body(client: int, spec: HumanSpec, index: int) -> int:
    """The person's visual multibody in ``client`` (parked), its unique id."""
    b = body_parts(spec)
    skin = [(224, 172, 138), (198, 134, 96), (141, 85, 54), (236, 192, 160)][index % 4]
    vis_legs = p.createVisualShape(p.GEOM_CAPSULE, radius=b.r_legs, length=b.legs_len,
                                   visualFramePosition=[0, 0, b.legs_z],
                                   rgbaColor=_shade(spec.rgb, 0.55), physicsClientId=client)
    vis_torso = p.createVisualShape(p.GEOM_CAPSULE, radius=b.r_torso, length=b.torso_len,
                                    rgbaColor=_shade(spec.rgb, 1.0), physicsClientId=client)
    vis_head = p.createVisualShape(p.GEOM_SPHERE, radius=b.r_head, rgbaColor=_shade(skin, 1.0),
                                   physicsClientId=client)
    return p.createMultiBody(
        baseMass=0, baseVisualShapeIndex=vis_legs, basePosition=list(PARK_POSITION),
        linkMasses=[0, 0], linkCollisionShapeIndices=[-1, -1], linkVisualShapeIndices=[vis_torso, vis_head],
        linkPositions=[[0, 0, b.torso_z], [0, 0, b.head_z]], linkOrientations=[[0, 0, 0, 1]] * 2,
        linkInertialFramePositions=[[0, 0, 0]] * 2, linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2,
        linkParentIndices=[0, 0], linkJointTypes=[p.JOINT_FIXED] * 2, linkJointAxis=[[0, 0, 1]] * 2,
        physicsClientId=client)


def _person(spec: HumanSpec) -> PersonBody:
    _, _, r_head = _check(spec)
    P = np.asarray(spec.path, dtype=float).reshape(-1, 3) if spec.path else None
    return PersonBody(spec, None, r_head, np.zeros(2), np.zeros(2),
                      ts=None if P is None else P[:, 0].copy(), path_xy=None if P is None else P[:, 1:].copy())


class People:
    """All people of a world; ``update(t)`` moves them to time t.

    Kinematic: positions come from the paths.  Their pybullet bodies exist
    only once ``attach(client)`` has been called (the world's render scene),
    and follow with ``sync_bodies()``, which the world calls before rendering.
    """

    def __init__(self, client: int | None, specs, room_size_m):
        self.room = tuple(float(v) for v in room_size_m)
        self.bodies = [_person(s) for s in specs]
        self.client = None
        self.by_body: dict[int, PersonBody] = {}
        self._t: float | None = None         # time of the last update
        if client is not None:
            self.attach(client)

    def attach(self, client: int) -> None:
        """Create every person's pybullet body in ``client`` (in spec order)."""
        self.client = client
        for i, b in enumerate(self.bodies):
            b.body_id = create_person_body(client, b.spec, i)
        self.by_body = {b.body_id: b for b in self.bodies}
        self.sync_bodies()

    def inside_room(self, xy) -> bool:
        sx, sy, _ = self.room
        return abs(xy[0]) < sx / 2 and abs(xy[1]) < sy / 2

    def update(self, t: float) -> None:
        if t == self._t:
            return                  # the world updates at every frame time and after every step_to
        self._t = t
        for b in self.bodies:
            b.xy, b.v = _path_state(b.ts, b.path_xy, t) if b.ts is not None else (np.zeros(2), np.zeros(2))
            b.in_room = self.inside_room(b.xy)

    def sync_bodies(self) -> None:
        """Move the pybullet bodies to the people's current positions."""
        if self.client is None:
            return
        for b in self.bodies:
            # face the walking direction (cosmetic: bodies are rotationally symmetric but the head shading is not)
            yaw = math.atan2(b.v[1], b.v[0]) if np.hypot(*b.v) > 1e-6 else 0.0
            pos = [float(b.xy[0]), float(b.xy[1]), 0.0] if b.in_room else list(PARK_POSITION)
            p.resetBasePositionAndOrientation(b.body_id, pos, p.getQuaternionFromEuler([0, 0, yaw]),
                                              physicsClientId=self.client)
