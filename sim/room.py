"""The room in pybullet: floor, walls, a textured ceiling with light
fittings, and the arm on its mobile base at the origin.

Everything is visual only: no collision shapes, and no dynamics (the arm is
kinematic, moved by sim.world; pybullet only renders).  The ceiling carries a texture of
panels in varying greys, darker beams and bright light fittings, so that the
upward-looking cameras see structure rather than a uniform void.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass

import cv2
import numpy as np
import pybullet as p

from safetyd.arm_model import urdf_path

TEXTURE_PX = 1024
PANEL_M = 0.6
BEAM_EVERY = 4          # a beam every BEAM_EVERY panels (x direction)


PARK_Z_M = -1000.0      # where the static room waits while dynamic bodies are rendered


@dataclass
class Room:
    """The static bodies of the room in one pybullet client.

    The renderer draws the static room once per camera (``capture_background``)
    and then parks it far below the floor, so that each frame only rasterises
    the arm and the people (TinyRenderer's cost is per covered pixel)."""

    client: int
    static_ids: tuple[int, ...]
    size_m: tuple[float, float, float]
    parked: bool = False

    def park(self) -> None:
        for b in self.static_ids:
            pos, orn = p.getBasePositionAndOrientation(b, physicsClientId=self.client)
            p.resetBasePositionAndOrientation(b, [pos[0], pos[1], pos[2] + PARK_Z_M], orn,
                                              physicsClientId=self.client)
        self.parked = True

    def unpark(self) -> None:
        for b in self.static_ids:
            pos, orn = p.getBasePositionAndOrientation(b, physicsClientId=self.client)
            p.resetBasePositionAndOrientation(b, [pos[0], pos[1], pos[2] - PARK_Z_M], orn,
                                              physicsClientId=self.client)
        self.parked = False


def ceiling_texture(size_xy: tuple[float, float], seed: int = 12345) -> np.ndarray:
    """(TEXTURE_PX, TEXTURE_PX, 3) uint8 RGB ceiling texture: panels of
    varying grey with dark seams, beams, and light fittings.  Texture u runs
    along +x and v along +y of the base frame."""
    rng = np.random.default_rng(seed)
    n = TEXTURE_PX
    sx, sy = size_xy
    x = (np.arange(n) + 0.5) / n * sx - sx / 2          # metres, per column
    y = (np.arange(n) + 0.5) / n * sy - sy / 2          # metres, per row
    ix = np.floor((x + sx / 2) / PANEL_M).astype(int)
    iy = np.floor((y + sy / 2) / PANEL_M).astype(int)
    greys = rng.uniform(170, 225, size=(iy.max() + 1, ix.max() + 1))
    img = greys[iy[:, None], ix[None, :]]
    # fine speckle (acoustic tiles)
    img = img + rng.normal(0.0, 6.0, size=(n, n))
    # seams between panels
    fx = (x + sx / 2) / PANEL_M % 1.0
    fy = (y + sy / 2) / PANEL_M % 1.0
    seam = (np.minimum(fx, 1 - fx)[None, :] < 0.025) | (np.minimum(fy, 1 - fy)[:, None] < 0.025)
    img[seam] = 110
    # beams: dark stripes along y every BEAM_EVERY panels in x
    beam = ((ix % BEAM_EVERY) == 0) & (fx < 0.25)
    img[:, beam] = 70
    img = np.clip(img, 0, 255).astype(np.uint8)
    rgb = np.repeat(img[:, :, None], 3, axis=2)
    rgb[:, :, 2] = np.clip(rgb[:, :, 2].astype(int) + 6, 0, 255)    # slightly cool grey
    # light fittings: bright rectangles on a regular grid
    for cxm in np.arange(-sx / 2 + 1.5, sx / 2 - 1.0, 2.4):
        for cym in np.arange(-sy / 2 + 1.2, sy / 2 - 1.0, 1.8):
            c0 = int((cxm - 0.6 + sx / 2) / sx * n)
            c1 = int((cxm + 0.6 + sx / 2) / sx * n)
            r0 = int((cym - 0.15 + sy / 2) / sy * n)
            r1 = int((cym + 0.15 + sy / 2) / sy * n)
            rgb[r0:r1, c0:c1] = (250, 250, 240)
            rgb[r0:r1, c0:c0 + 2] = 90
            rgb[r0:r1, c1 - 2:c1] = 90
    return rgb


def _box(client: int, half, pos, rgba) -> int:
    vs = p.createVisualShape(p.GEOM_BOX, halfExtents=list(half), rgbaColor=list(rgba), physicsClientId=client)
    return p.createMultiBody(baseMass=0, baseVisualShapeIndex=vs, basePosition=list(pos), physicsClientId=client)


def _textured_quad_down(client: int, size_xy, z: float, texture_rgb: np.ndarray) -> int:
    """A horizontal rectangle at height z facing down (-z), textured."""
    sx, sy = size_xy
    hx, hy = sx / 2, sy / 2
    vertices = [[-hx, -hy, 0], [hx, -hy, 0], [hx, hy, 0], [-hx, hy, 0]]
    uvs = [[0, 0], [1, 0], [1, 1], [0, 1]]
    normals = [[0, 0, -1]] * 4
    # clockwise seen from above = counter-clockwise seen from below
    indices = [0, 2, 1, 0, 3, 2]
    vs = p.createVisualShape(p.GEOM_MESH, vertices=vertices, indices=indices, uvs=uvs, normals=normals,
                             rgbaColor=[1, 1, 1, 1], physicsClientId=client)
    body = p.createMultiBody(baseMass=0, baseVisualShapeIndex=vs, basePosition=[0, 0, z], physicsClientId=client)
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "ceiling.png")
        cv2.imwrite(path, texture_rgb[:, :, ::-1])
        tex = p.loadTexture(path, physicsClientId=client)
    p.changeVisualShape(body, -1, textureUniqueId=tex, physicsClientId=client)
    return body


def load_arm(client: int, arm_model: str = "pa10") -> int:
    """The mobile base and arm, base at the origin (fixed)."""
    return p.loadURDF(str(urdf_path(arm_model)), basePosition=[0, 0, 0], useFixedBase=True,
                      physicsClientId=client)


def build_room(client: int, size_m=(10.0, 10.0, 3.0)) -> Room:
    """Add the static room (floor, walls, furniture, ceiling) to a client."""
    sx, sy, sz = (float(v) for v in size_m)
    ids = []
    ids.append(_box(client, (sx / 2, sy / 2, 0.01), (0, 0, -0.01), (0.45, 0.43, 0.40, 1)))
    # walls in three bands (skirting, wall, upper wall) + a door
    t = 0.05
    bands = ((0.0, 0.15, (0.35, 0.33, 0.30, 1)), (0.15, 2.2, (0.80, 0.78, 0.72, 1)),
             (2.2, sz, (0.88, 0.87, 0.84, 1)))
    for z0, z1, rgba in bands:
        hz, zc = (z1 - z0) / 2, (z0 + z1) / 2
        ids.append(_box(client, (sx / 2, t, hz), (0, sy / 2 + t, zc), rgba))
        ids.append(_box(client, (sx / 2, t, hz), (0, -sy / 2 - t, zc), rgba))
        ids.append(_box(client, (t, sy / 2, hz), (sx / 2 + t, 0, zc), rgba))
        ids.append(_box(client, (t, sy / 2, hz), (-sx / 2 - t, 0, zc), rgba))
    ids.append(_box(client, (0.02, 0.5, 1.05), (sx / 2 - 0.02, 1.5, 1.05), (0.45, 0.30, 0.20, 1)))
    # a cabinet and a table along the walls, so the view's rim has some structure
    ids.append(_box(client, (0.3, 0.6, 0.9), (-sx / 2 + 0.3, -2.0, 0.9), (0.30, 0.40, 0.55, 1)))
    ids.append(_box(client, (0.8, 0.4, 0.02), (2.0, -sy / 2 + 0.4, 0.75), (0.55, 0.45, 0.35, 1)))
    ids.append(_textured_quad_down(client, (sx, sy), sz, ceiling_texture((sx, sy))))
    return Room(client, tuple(ids), (sx, sy, sz))
