"""The daemon's only door to the world: frames and joint states in, commands out.

``safetyd`` never imports the simulator.  The simulator (``sim.SimHardware``)
is one implementation of these protocols; a real robot cell is another.

Time is passed in: every reading carries its own capture stamp on the
daemon's clock, and the daemon's cycle takes one ``now`` from a ``Clock``.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable

from safetyd.types import Command, Frame, JointState, PerceptionOutput


@runtime_checkable
class Clock(Protocol):
    def now(self) -> float:
        """Monotonic seconds."""
        ...


class MonotonicClock:
    """The real clock, for ``safetyd run`` on hardware."""

    def now(self) -> float:
        return time.monotonic()


@runtime_checkable
class Hardware(Protocol):
    """Cameras, encoders and the arm's command input."""

    camera_names: tuple[str, ...]

    def read_frames(self) -> list[Frame]:
        """Frames captured since the last call (zero or more per camera), oldest first."""
        ...

    def read_joints(self) -> JointState:
        """The newest encoder reading."""
        ...

    def send(self, command: Command) -> None:
        """Hand one command to the arm controller.  Must not block."""
        ...


@runtime_checkable
class DetectionSource(Protocol):
    """Optional: a source of ready-made perception outputs (the simulator's
    ``detections`` fidelity).  When the hardware provides it, the daemon skips
    pixel perception and uses these outputs; everything after is identical."""

    def read_perception(self) -> list[PerceptionOutput]:
        ...
