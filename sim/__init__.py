"""The simulated cell for safetyd: a pybullet room with the PA10 arm, people,
lights, faults and fisheye cameras rendered on the CPU.

Public API::

    from sim import World, WorldSpec, HumanSpec, LightEvent, FaultSpec, SimHardware, SimDetections
"""

import os as _os
import sys as _sys


def _import_pybullet_quietly():
    """pybullet's C module writes "pybullet build time: ..." to the process's stderr when it is first
    imported; every replay, demo and campaign worker printed it. Imported here once with file
    descriptor 2 pointed at /dev/null (an import error is still raised, not printed)."""
    if "pybullet" in _sys.modules:
        return
    try:
        _sys.stderr.flush()
        saved = _os.dup(2)
    except (OSError, ValueError, AttributeError):          # no usable stderr: import as it is
        import pybullet  # noqa: F401
        return
    try:
        null = _os.open(_os.devnull, _os.O_WRONLY)
        _os.dup2(null, 2)
        _os.close(null)
        import pybullet  # noqa: F401
    finally:
        _os.dup2(saved, 2)
        _os.close(saved)


_import_pybullet_quietly()

from sim.spec import DetectionNoise, FaultSpec, HumanSpec, LightEvent, WorldSpec  # noqa: E402
from sim.world import CapturedFrame, World  # noqa: E402
from sim.hardware import SimHardware  # noqa: E402

__all__ = ["World", "WorldSpec", "HumanSpec", "LightEvent", "FaultSpec", "DetectionNoise",
           "SimHardware", "CapturedFrame"]

try:  # the detections fidelity (optional until it lands)
    from sim.detections import SimDetections  # noqa: F401
    __all__.append("SimDetections")
except ImportError:  # pragma: no cover
    pass
