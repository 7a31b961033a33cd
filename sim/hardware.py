"""``SimHardware``: the simulated world behind the daemon's Hardware protocol.

The caller owns time: it advances the world (``world.step_to``) and then
reads.  ``read_frames`` returns every frame captured since the last call
(oldest first); frames are rendered when they fall due, never in between.
The truth of the frames just returned (person masks) is kept in
``last_captures`` for scoring perception.

With ``detections=True`` (the ``detections`` fidelity) nothing is rendered:
``read_frames`` returns [] and ``read_perception`` (safetyd.hardware
.DetectionSource) returns sim.detections' outputs.
"""

from __future__ import annotations

from safetyd.types import Command, Frame, JointState, PerceptionOutput

from sim.detections import SimDetections
from sim.world import CapturedFrame, World


class SimHardware:
    def __init__(self, world: World, detections: bool = False):
        self.world = world
        self.camera_names: tuple[str, ...] = world.camera_names
        self.last_captures: list[CapturedFrame] = []
        self.detections = SimDetections(world) if detections else None
        world.enable_frames(not detections)

    def read_frames(self) -> list[Frame]:
        self.last_captures = self.world.take_captures()
        return [c.frame for c in self.last_captures]

    def read_joints(self) -> JointState:
        return self.world.joint_state()

    def send(self, command: Command) -> None:
        self.world.apply(command)

    def read_perception(self) -> list[PerceptionOutput]:
        if self.detections is None:
            return []
        return self.detections.read_perception()
