"""The zone file (SPEC section 4): one strict, typed schema.

Every key is validated at load time: unknown keys, wrong types (``"yes"``
where a number belongs), impossible values and duplicate names are refused
with ``file:line:col: key.path: message``.  Sections beyond SPEC section 4
(``tracking``, ``coverage``, ``service``) are optional and documented in docs/zones.md.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, StrictBool, StrictInt, StrictStr, field_validator, model_validator

from safetyd.yamlfile import load_yaml, validate



def _number(v):
    """1 and 1.0 are numbers; "1", "yes", true and .nan are not."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"expected a number, got {v!r}")
    if not math.isfinite(v):
        raise ValueError(f"expected a finite number, got {v!r}")
    return float(v)


Number = Annotated[float, BeforeValidator(_number)]
Pos = Annotated[Number, Field(gt=0)]
NonNeg = Annotated[Number, Field(ge=0)]
Fraction = Annotated[Number, Field(gt=0, le=1)]
Vec2 = Annotated[list[Number], Field(min_length=2, max_length=2)]
Vec3 = Annotated[list[Number], Field(min_length=3, max_length=3)]

KNOWN_ARM_MODELS = ("pa10",)


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RobotConfig(Strict):
    model: StrictStr = "pa10"
    reaction_time_s: NonNeg = 0.10
    stopping_time_s: NonNeg = 0.30
    stopping_distance_m: NonNeg = 0.20
    position_uncertainty_m: NonNeg = 0.02
    max_tcp_speed_mps: Pos = 1.0

    @field_validator("model")
    @classmethod
    def _known_model(cls, v: str) -> str:
        if v not in KNOWN_ARM_MODELS and not v.endswith(".urdf"):
            raise ValueError(f"unknown arm model {v!r} (known: {', '.join(KNOWN_ARM_MODELS)}, or a .urdf path)")
        if v.endswith(".urdf"):     # read it now: a file the daemon cannot model is bad input, not a crash later
            import xml.etree.ElementTree as ET

            from safetyd.arm_model import ArmModel
            try:
                ArmModel.load(v)
            except (OSError, ValueError, ET.ParseError) as e:      # (ArmModel.load raises no other kind)
                raise ValueError(f"cannot use arm model {v!r}: {e}") from None
        return v


class CameraConfig(Strict):
    name: StrictStr
    position_m: Vec3
    rpy_deg: Vec3 = [0, 0, 0]
    image_size: Annotated[list[Annotated[StrictInt, Field(gt=0, le=8192)]], Field(min_length=2, max_length=2)] = [640, 480]
    center_px: Vec2 = [320, 240]
    radius_px: Pos = 235
    fov_deg: Annotated[Number, Field(gt=0, le=360)] = 185
    required: StrictBool = True

    @model_validator(mode="after")
    def _center_in_image(self):
        w, h = self.image_size
        cx, cy = self.center_px
        if not (0 <= cx < w and 0 <= cy < h):
            raise ValueError(f"center_px {self.center_px} is outside the {w}x{h} image")
        return self


class CylinderZone(Strict):
    name: StrictStr
    kind: Literal["protective", "warning"]
    shape: Literal["cylinder"]
    center_m: Vec2
    radius_m: Pos
    height_m: Pos = 3.0
    speed_scale: Annotated[Number, Field(gt=0, le=1)] = 0.5


class BoxZone(Strict):
    name: StrictStr
    kind: Literal["protective", "warning"]
    shape: Literal["box"]
    min_m: Vec3
    max_m: Vec3
    speed_scale: Annotated[Number, Field(gt=0, le=1)] = 0.5

    @model_validator(mode="after")
    def _ordered(self):
        if any(a >= b for a, b in zip(self.min_m, self.max_m)):
            raise ValueError(f"min_m {self.min_m} must be below max_m {self.max_m} on every axis")
        return self


Zone = Annotated[Union[CylinderZone, BoxZone], Field(discriminator="shape")]


class SsmConfig(Strict):
    human_speed_mps: NonNeg = 1.6
    intrusion_distance_m: NonNeg = 0.10
    warning_margin_m: NonNeg = 1.0


class InteractionConfig(Strict):
    enabled: StrictBool = False
    range_m: Pos = 3.0
    max_joint_speed_dps: Pos = 30


class RestartConfig(Strict):
    after_stop: Literal["auto", "manual"] = "auto"
    hysteresis_m: NonNeg = 0.10
    release_dwell_s: NonNeg = 1.0


class HealthConfig(Strict):
    frame_timeout_s: Pos = 0.20
    freeze_s: Pos = 0.50
    min_cameras: Annotated[StrictInt, Field(ge=1)] = 1
    max_pose_error_m: Pos = 0.05
    encoder_timeout_s: Pos = 0.10
    max_cycle_s: Pos = 0.10
    startup_settle_s: NonNeg = 0.5     # every input healthy this long before STARTUP is left
    max_pose_check_age_s: NonNeg = 2.0  # no pose estimate for longer (after one): STOP pose_unverified; 0: off


class PerceptionConfig(Strict):
    k_sigma: Pos = 2.5
    learning_rate: Fraction = 0.02
    illumination_change_fraction: Fraction = 0.4
    min_blob_area_px: NonNeg = 60
    occlusion_memory_frames: Annotated[StrictInt, Field(ge=0)] = 30
    sigma_floor: Pos = 4.0
    roi_min_incidence_deg: Annotated[Number, Field(ge=0, le=180)] = 0
    roi_max_incidence_deg: Annotated[Number, Field(gt=0, le=180)] = 92.5
    frame_rate_hz: Pos = 15


class TrackingConfig(Strict):
    max_accel_mps2: Pos = 3.0
    gate_mahalanobis: Pos = 4.0
    confirm_hits: Annotated[StrictInt, Field(ge=1)] = 3
    person_height_m: Pos = 1.75
    person_radius_m: Pos = 0.25
    bearing_sigma_deg: Pos = 1.0
    incidence_sigma_deg: Pos = 1.0     # noise of a blob's incidence_top/bottom
    height_sigma_m: Pos = 0.20         # spread of the person-height prior (3 sigma: 1.15 m, crouching, to 2.35 m)
    head_radius_m: NonNeg = 0.0        # a blob's top is the near edge of a head this round (0: the head top on the axis)
    person_max_radius_m: NonNeg = 0.30  # width bound: nobody is wider than this (half-width, m); a blob's azimuth
                                       # span then caps the range, and so the height prior (0: no width bound)
    short_height_m: NonNeg = 1.10      # short-person hypothesis: a cluster seen by two or more cameras is also fitted
                                       # with this prior mean (a child, someone crouching), taken when the cameras
                                       # agree with it clearly better (0: none)
    coast_after_s: Pos = 0.15          # no detection for this long: confirmed -> coasting
    tentative_timeout_s: Pos = 0.30    # a tentative track unseen this long is dropped
    coast_max_zd_m: Pos = 2.0          # a coasting track with a larger Z_d is meaningless
    coast_max_s: Pos = 3.0             # a track last seen away from the arm is dropped after coasting this long
    coast_keep_near_m: NonNeg = 1.0    # ... "away" = beyond arm reach + person radius + this
    coast_visible_s: Pos = 1.0         # a coasting track last seen near the arm is dropped when every place the
                                       # person could have reached has been seen, empty, this long
    coast_reach_speed_mps: Pos = 2.0   # ... "could have reached": within Z_d + this speed x the time unseen


class CoverageConfig(Strict):
    """Unseen space (safetyd.unseen_space): floor no ready camera keeps in view counts as possibly occupied."""
    enabled: StrictBool = True
    cell_m: Annotated[Number, Field(ge=0.05, le=0.5)] = 0.15
    watch_radius_m: Pos = 3.5
    min_clear_points: Annotated[StrictInt, Field(ge=1, le=3)] = 2


class ServiceConfig(Strict):
    cycle_hz: Pos = 30
    bind: StrictStr = "127.0.0.1"
    port: Annotated[StrictInt, Field(ge=0, le=65535)] = 9815
    event_log: StrictStr = "safetyd-events.jsonl"
    dead_man_s: Pos = 0.25


class ZoneConfig(Strict):
    version: Literal[1]
    robot: RobotConfig = RobotConfig()
    cameras: Annotated[list[CameraConfig], Field(min_length=1)]
    ssm: SsmConfig = SsmConfig()
    zones: list[Zone] = []
    interaction: InteractionConfig = InteractionConfig()
    restart: RestartConfig = RestartConfig()
    health: HealthConfig = HealthConfig()
    perception: PerceptionConfig = PerceptionConfig()
    tracking: TrackingConfig = TrackingConfig()
    coverage: CoverageConfig = CoverageConfig()
    service: ServiceConfig = ServiceConfig()
    room_size_m: Vec3 = [10, 10, 3]

    @field_validator("cameras")
    @classmethod
    def _unique_cameras(cls, cams: list[CameraConfig]):
        seen: set[str] = set()
        for i, c in enumerate(cams):
            if c.name in seen:
                raise ValueError(f"cameras[{i}].name: camera name {c.name!r} is used twice")
            seen.add(c.name)
        return cams

    @field_validator("zones")
    @classmethod
    def _unique_zones(cls, zones):
        seen: set[str] = set()
        for i, z in enumerate(zones):
            if z.name in seen:
                raise ValueError(f"zones[{i}].name: zone name {z.name!r} is used twice")
            seen.add(z.name)
        return zones

    @model_validator(mode="after")
    def _cameras_in_room(self):
        sx, sy, sz = self.room_size_m
        for i, c in enumerate(self.cameras):
            x, y, z = c.position_m
            if not (abs(x) < sx / 2 and abs(y) < sy / 2 and 0 <= z < sz):
                raise ValueError(f"cameras[{i}].position_m ({c.name}): {c.position_m} is outside the room {self.room_size_m}")
        if self.health.min_cameras > len(self.cameras):
            raise ValueError(f"health.min_cameras: {self.health.min_cameras} but only {len(self.cameras)} cameras are configured")
        t = self.tracking
        if t.short_height_m != 0 and not 0.5 <= t.short_height_m < t.person_height_m:
            raise ValueError(f"tracking.short_height_m: {t.short_height_m} must be 0 (off) or at least 0.5 and below "
                             f"tracking.person_height_m ({t.person_height_m})")
        return self

    def camera(self, name: str) -> CameraConfig:
        for c in self.cameras:
            if c.name == name:
                return c
        raise KeyError(name)


class LoadedZones:
    """A validated zone file with where it came from and its content hash."""

    def __init__(self, path: str, config: ZoneConfig, sha256: str):
        self.path = path
        self.config = config
        self.sha256 = sha256


def load_zones(path: str | Path) -> ZoneConfig:
    """Load and validate a zone file; raise ConfigError (file:line:col)."""
    return load_zones_with_hash(path).config


def load_zones_with_hash(path: str | Path) -> LoadedZones:
    doc = load_yaml(path)
    cfg = validate(doc, ZoneConfig)
    return LoadedZones(str(path), cfg, doc.sha256)
