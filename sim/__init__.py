"""The simulated cell for safetyd: a pybullet room with the PA10 arm, people,
lights, faults and fisheye cameras rendered on the CPU.

Public API::

    from sim import World, WorldSpec, HumanSpec, LightEvent, FaultSpec, SimHardware, SimDetections
"""

from sim.spec import DetectionNoise, FaultSpec, HumanSpec, LightEvent, WorldSpec
from sim.world import CapturedFrame, World
from sim.hardware import SimHardware

__all__ = ["World", "WorldSpec", "HumanSpec", "LightEvent", "FaultSpec", "DetectionNoise",
           "SimHardware", "CapturedFrame"]

try:  # the detections fidelity (optional until it lands)
    from sim.detections import SimDetections  # noqa: F401
    __all__.append("SimDetections")
except ImportError:  # pragma: no cover
    pass
