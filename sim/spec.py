"""Plain inputs of the simulated world, independent of any file format.

The scenario loader (safetyd replay) builds these from YAML; tests build them
directly.  Units SI; positions in the robot base frame B; joint angles in the
``*_deg`` fields are degrees, everything else radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Union

from safetyd.config import ZoneConfig

FaultKind = Literal["dropout", "freeze", "noise", "blackout", "encoder_bias"]
FAULT_KINDS: tuple[str, ...] = ("dropout", "freeze", "noise", "blackout", "encoder_bias")
CAMERA_FAULTS: tuple[str, ...] = ("dropout", "freeze", "noise", "blackout")
TASK_NAMES: tuple[str, ...] = ("idle", "sweep", "pick_place")


@dataclass(frozen=True)
class HumanSpec:
    """An upright person walking a piecewise-linear floor path.

    path: [(t, x, y), ...] with strictly increasing t; before the first and
        after the last waypoint the person stands at that waypoint.
    rgb: clothing colour, 0..255.
    """

    id: str
    height_m: float = 1.75
    radius_m: float = 0.22
    rgb: tuple[int, int, int] = (180, 40, 40)
    path: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True)
class LightEvent:
    """Global illumination change to ``level`` (1.0 nominal) starting at t:
    a step when duration_s == 0, else a linear ramp over duration_s."""

    t: float
    level: float
    duration_s: float = 0.0


@dataclass(frozen=True)
class FaultSpec:
    """An injected fault from t for duration_s (None: until the end).

    kind: dropout | freeze | noise | blackout (camera faults: ``camera`` names
        the camera, None means every camera) or encoder_bias (``joint`` is
        1-based, the reported position is offset by ``value_deg``).
    value_deg: for noise, the added noise sigma in grey levels (default 40).
    """

    t: float
    kind: FaultKind
    camera: str | None = None
    duration_s: float | None = None
    joint: int | None = None
    value_deg: float = 0.0

    def active(self, t: float) -> bool:
        return t >= self.t and (self.duration_s is None or t < self.t + self.duration_s)


# "idle" | "sweep" | "pick_place" | [(t, joints_deg (7,)), ...]
ArmTask = Union[str, tuple[tuple[float, tuple[float, ...]], ...], list]


@dataclass(frozen=True)
class DetectionNoise:
    """Noise of the ``detections`` fidelity (sim.detections)."""

    bearing_sigma_deg: float = 0.7      # azimuth and incidence noise
    miss_probability: float = 0.05      # a visible person not reported in one frame
    latency_frames: int = 1             # outputs describe the frame before the newest
    startup_s: float = 1.0              # frames until the background model is ready
    rebuild_s: float = 0.5              # not ready after an illumination step
    light_step_threshold: float = 0.25  # relative level change within one frame that counts as a step
    area_sigma_frac: float = 0.15


@dataclass(frozen=True)
class WorldSpec:
    """Everything the simulated world needs.

    zones: the validated zone file (cameras, robot timing).
    face_px: resolution of a full cube face of the fisheye renderer (pixels
        across 90 degrees); the speed/quality trade of sim.fisheye_render.
    supersample: antialiasing of the fisheye renderer: k x k samples per face
        pixel, averaged (1: one sample, the TinyRenderer's aliased edges).
    sensor_noise_sigma: grey levels of Gaussian noise on every frame.
    physics_hz: rate of the arm controller and of the kinematic arm's steps.
    """

    zones: ZoneConfig
    room_size_m: tuple[float, float, float] = (10.0, 10.0, 3.0)
    humans: tuple[HumanSpec, ...] = ()
    lighting: tuple[LightEvent, ...] = ()
    faults: tuple[FaultSpec, ...] = ()
    arm_task: ArmTask = "sweep"
    seed: int = 0
    frame_rate_hz: float = 15.0
    physics_hz: float = 240.0
    dead_man_s: float = 0.25
    face_px: int = 160
    supersample: int = 1
    sensor_noise_sigma: float = 2.0
    detection_noise: DetectionNoise = field(default_factory=DetectionNoise)
