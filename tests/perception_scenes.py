"""Rendered sequences shared by the perception tests and bench/perception.py.

Each scene is a short scripted run of sim.World with the one-camera zone
file (camera "front" at x = +0.35 m looking up; the arm's base is at its
azimuth pi): frames, the true person masks, the arm's true link capsules and
the light level of every frame.  The daemon would compute the links from its
encoders with ArmModel.link_states; without encoder faults that is the same.

Rendering is the slow part (about 20 ms a frame), so tests render each scene
once per module.  Set SAFETYD_SCENE_CACHE=DIR to keep rendered scenes on disk
between runs (development only).
"""

from __future__ import annotations

import os
import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from safetyd.config import load_zones
from safetyd.types import Command, CommandMode, Frame, LinkState

ROOT = Path(__file__).resolve().parents[1]
ZONES = ROOT / "zones" / "one_camera.yaml"
FPS = 15.0

RED = (180, 40, 40)
BLUE = (40, 70, 190)
GREEN = (40, 160, 60)
DARK_BLUE = (40, 60, 170)
ORANGE = (200, 120, 30)


@dataclass
class Scene:
    name: str
    frames: list[Frame]
    masks: list[np.ndarray]            # (H, W) bool, true person pixels
    links: list[list[LinkState]]
    light: list[float]
    camera_config: object              # safetyd.config.CameraConfig
    perception_config: object          # safetyd.config.PerceptionConfig
    ids: list[np.ndarray] | None = None    # (H, W) int16 per frame: index of the person + 1, 0 elsewhere

    def __len__(self) -> int:
        return len(self.frames)


def _humans(name: str):
    from sim.spec import HumanSpec
    if name == "steady":
        return (HumanSpec("h1", rgb=RED, path=((0.0, 3.0, -3.0), (10.0, 3.0, 3.0))),
                HumanSpec("h2", rgb=BLUE, path=((0.0, -2.5, 3.5), (5.0, -1.6, 1.0), (10.0, -3.5, -1.5))))
    if name == "light":
        # h1 walks all along; h2 walks in through the door (from outside the room) at 11 s
        return (HumanSpec("h1", rgb=RED, path=((0.0, 2.5, -3.0), (14.0, 2.5, 3.0))),
                HumanSpec("h2", rgb=GREEN, path=((0.0, 1.0, 5.6), (10.5, 1.0, 5.6), (13.5, 1.0, 2.5))))
    if name == "frame0":
        # h1 stands still for the first 2.5 s, then walks away; h2 walks from the start
        return (HumanSpec("h1", rgb=RED, path=((0.0, 2.0, 2.0), (2.5, 2.0, 2.0), (8.0, 3.5, -2.5))),
                HumanSpec("h2", rgb=BLUE, path=((0.0, -2.0, -2.5), (8.0, -2.0, 2.5))))
    if name == "still":
        # three people walk up to the idle arm and stand next to it for over 11 s
        return (HumanSpec("h1", rgb=RED, path=((0.0, 3.0, 2.5), (3.0, 0.9, 0.7))),
                HumanSpec("h2", rgb=DARK_BLUE, path=((0.0, -2.5, -3.0), (3.5, -0.3, -0.9))),
                HumanSpec("h3", rgb=ORANGE, path=((0.0, -3.0, 2.5), (3.0, -0.8, 0.9))))
    if name == "leave":
        # two people walk up to the sweeping arm, stand still for 2.5 s and 2 s, and walk away
        return (HumanSpec("h1", rgb=RED, path=((0.0, 3.0, -2.5), (4.0, 1.0, 1.0), (6.5, 1.0, 1.0), (10.0, -3.5, 3.0))),
                HumanSpec("h2", rgb=GREEN, path=((0.0, -3.0, -3.0), (4.0, -0.6, -1.1), (6.0, -0.6, -1.1),
                                                 (9.0, -3.5, 2.5))))
    if name in ("arm_only", "resume"):
        return ()
    if name == "occlusion":
        # back and forth behind the arm as the camera sees it (the arm's base is at azimuth pi)
        ys = [-2.5, 2.5, -2.5, 2.5]
        path = tuple((i * 4.5, -1.6, y) for i, y in enumerate(ys))
        return (HumanSpec("h1", rgb=RED, path=path),)
    raise KeyError(name)


SCENES = {
    # name: (frames, arm task, light events [(t, level)])
    "steady": (150, "sweep", ()),
    "light": (215, "sweep", ((5.0, 0.35), (9.0, 1.0))),
    "frame0": (130, "sweep", ()),
    "arm_only": (350, "sweep", ()),
    "still": (240, "idle", ()),
    "leave": (165, "sweep", ()),
    "occlusion": (205, "idle", ()),
    "resume": (240, "sweep", ()),      # nobody; the arm held through the initial window and for 3 s later
}

# scenes whose arm is held (CommandMode.HOLD) in intervals [t0, t1): the daemon holds the arm through
# STARTUP and in STOP, and the sweep resumes afterwards (in SLOW: speed_scale 0.3)
HOLDS = {
    "resume": ((0.0, 3.5), (6.5, 9.5)),
}
SPEED = {"resume": 0.3}                # speed_scale of MOVE, 1.0 unless given


def render_scene(name: str, n_frames: int | None = None, seed: int = 3) -> Scene:
    cache_dir = os.environ.get("SAFETYD_SCENE_CACHE")
    n_default, task, lights = SCENES[name]
    n = n_default if n_frames is None else int(n_frames)
    if cache_dir:
        path = Path(cache_dir) / f"{name}-{n}-{seed}.pkl"
        if path.exists():
            with open(path, "rb") as f:
                return pickle.load(f)
    scene = _render(name, n, task, lights, seed)
    if cache_dir:
        Path(cache_dir).mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as f:
            pickle.dump(scene, f)
    return scene


def _render(name, n, task, lights, seed) -> Scene:
    from sim.spec import LightEvent, WorldSpec
    from sim.world import World
    holds = HOLDS.get(name, ())
    zones = load_zones(str(ZONES))
    spec = WorldSpec(zones=zones, humans=_humans(name), arm_task=task, seed=seed, frame_rate_hz=FPS,
                     lighting=tuple(LightEvent(t, level) for t, level in lights))
    world = World(spec)
    frames, masks, links, light, ids = [], [], [], [], []
    try:
        world.enable_frames(True)
        for k in range(n):
            if any(t0 <= k / FPS < t1 for t0, t1 in holds):
                world.apply(Command(world.t, CommandMode.HOLD, 0.0))
            else:
                world.apply(Command(world.t, CommandMode.MOVE, SPEED.get(name, 1.0)))
            world.step_to(k / FPS)
            for cf in world.take_captures():
                frames.append(cf.frame)
                masks.append(cf.person_mask)
                ids.append(cf.person_ids)
                links.append(list(world.ground_truth().links))
                light.append(world.light_level())
    finally:
        world.close()
    return Scene(name, frames, masks, links, light, zones.cameras[0], zones.perception, ids)


def f_measure(pred: np.ndarray, truth: np.ndarray) -> float:
    """F1 of a foreground mask against the truth (both (H, W) bool); 1.0
    when both are empty."""
    tp = np.count_nonzero(pred & truth)
    fp = np.count_nonzero(pred & ~truth)
    fn = np.count_nonzero(~pred & truth)
    if tp + fp + fn == 0:
        return 1.0
    return 2.0 * tp / (2.0 * tp + fp + fn)
