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
    if isinstance(v, int) and abs(v) > 1e300:      # float(10**400) raises OverflowError: bad input, not a crash
        raise ValueError(f"expected a finite number, got an integer of {len(str(abs(v)))} digits")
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

# Upper bounds (docs/zones.md "Bounds"): each one a value past which the setting no longer means anything
# physical and the daemon would only hang, overflow or go blind; none is near a sensible setting.
MAX_HUMAN_SPEED_MPS = 12.5      # a sprinter's top speed (~12.4 m/s); ISO 13855 uses 1.6 or 2.0
MAX_REACTION_TIME_S = 2.0       # 60 cycles at 30 Hz; T_r 2 s at 1.6 m/s already asks 3.2 m of separation
MAX_HYSTERESIS_M = 1.0          # a long stride; only the tracker's noise (~0.1 m) needs hysteresis
MAX_RADIUS_PX_PER_DIAGONAL = 1.0  # R at most the image's diagonal (a full-frame fisheye's is half of it)
MAX_K_SIGMA_FLOOR = 127.5       # k_sigma x sigma_floor: half the 8-bit range (a larger threshold sees nobody)
MAX_GATE_MAHALANOBIS = 10.0     # P(true pair outside) = exp(-g^2/2) is 2e-22 at 10: beyond, the gate gates nothing
MAX_WATCH_RADIUS_M = 20.0       # 12 s of walking at 1.6 m/s; at cell_m 0.05 already 640 000 cells
MAX_CYCLE_HZ = 1000.0           # a 1 ms cycle is below one cycle's own run time (docs/performance.md)
MAX_FRAME_RATE_HZ = 120.0       # the fastest fisheye cameras of this class; more only multiplies the work
MIN_MAX_CYCLE_S = 0.02          # health.max_cycle_s: a 2-camera pixel cycle's p99 is ~20 ms (docs/performance.md)
# min_blob_area_px: the smallest person the cameras must see (the campaign's shortest, a child or someone
# crouching: 0.9 m tall, 0.3 m wide) at the room's farthest floor corner must make a larger blob in the
# camera that sees that corner best. The worst case is the margin: 3 m from the base, where a detection
# decides a stop, the same person's blob is 3.5-5x larger (lab: 537-806 px against 148-164 at a corner)
# (no farther than DETECT_RANGE_M from the base: the lab's far corner is 7.3 m from a camera; a person
# farther away is more than 4 s of walking (1.6 m/s) from the arm's reach, and a larger room needs no more)
DETECT_RANGE_M = 7.5
MAX_ROOM_M = 100.0              # room_size_m: a large hall; a larger room is a typo (1e6 m)
SMALL_PERSON_HEIGHT_M = 0.9
SMALL_PERSON_RADIUS_M = 0.15
BLOB_AREA_MARGIN = 1.0


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RobotConfig(Strict):
    model: StrictStr = "pa10"
    reaction_time_s: Annotated[Number, Field(ge=0, le=MAX_REACTION_TIME_S)] = 0.10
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
    human_speed_mps: Annotated[Number, Field(ge=0, le=MAX_HUMAN_SPEED_MPS)] = 1.6
    intrusion_distance_m: NonNeg = 0.10
    warning_margin_m: NonNeg = 1.0


class InteractionConfig(Strict):
    enabled: StrictBool = False
    range_m: Pos = 3.0
    max_joint_speed_dps: Pos = 30


class RestartConfig(Strict):
    after_stop: Literal["auto", "manual"] = "auto"
    hysteresis_m: Annotated[Number, Field(ge=0, le=MAX_HYSTERESIS_M)] = 0.10
    release_dwell_s: NonNeg = 1.0


class HealthConfig(Strict):
    frame_timeout_s: Pos = 0.20
    freeze_s: Pos = 0.50
    min_cameras: Annotated[StrictInt, Field(ge=1)] = 1
    max_pose_error_m: Pos = 0.05
    encoder_timeout_s: Pos = 0.10
    max_cycle_s: Annotated[Number, Field(ge=MIN_MAX_CYCLE_S)] = 0.10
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
    frame_rate_hz: Annotated[Number, Field(gt=0, le=MAX_FRAME_RATE_HZ)] = 15

    @model_validator(mode="after")
    def _consistent(self):
        if self.roi_min_incidence_deg >= self.roi_max_incidence_deg:
            raise ValueError(f"perception.roi_min_incidence_deg: {self.roi_min_incidence_deg:g} must be below "
                             f"perception.roi_max_incidence_deg ({self.roi_max_incidence_deg:g}): the region of interest "
                             "would be empty")
        if self.k_sigma * self.sigma_floor > MAX_K_SIGMA_FLOOR:
            raise ValueError(f"perception.k_sigma: {self.k_sigma:g} x perception.sigma_floor {self.sigma_floor:g} is "
                             f"above {MAX_K_SIGMA_FLOOR:g} (half the 8-bit range): no person would differ from the "
                             "background by that much")
        return self


class TrackingConfig(Strict):
    max_accel_mps2: Pos = 3.0
    gate_mahalanobis: Annotated[Number, Field(gt=0, le=MAX_GATE_MAHALANOBIS)] = 4.0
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
    watch_radius_m: Annotated[Number, Field(gt=0, le=MAX_WATCH_RADIUS_M)] = 3.5
    min_clear_points: Annotated[StrictInt, Field(ge=1, le=3)] = 2


class ServiceConfig(Strict):
    cycle_hz: Annotated[Number, Field(gt=0, le=MAX_CYCLE_HZ)] = 30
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
    room_size_m: Annotated[list[Annotated[Number, Field(gt=0, le=MAX_ROOM_M)]], Field(min_length=3, max_length=3)] = [10, 10, 3]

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
            if z.kind == "protective" and "speed_scale" in z.model_fields_set:     # it was silently ignored
                raise ValueError(f"zones[{i}].speed_scale: a protective zone stops the arm; speed_scale is for "
                                 "warning zones")
        return zones

    @model_validator(mode="after")
    def _cameras_in_room(self, info):
        sx, sy, sz = self.room_size_m
        for i, c in enumerate(self.cameras):
            x, y, z = c.position_m
            if not (abs(x) < sx / 2 and abs(y) < sy / 2 and 0 <= z < sz):
                raise ValueError(f"cameras[{i}].position_m ({c.name}): {c.position_m} is outside the room {self.room_size_m}")
        if self.health.min_cameras > len(self.cameras):
            raise ValueError(f"health.min_cameras: {self.health.min_cameras} but only {len(self.cameras)} cameras are configured")
        for i, c in enumerate(self.cameras):
            w, h = c.image_size
            if c.radius_px > MAX_RADIUS_PX_PER_DIAGONAL * math.hypot(w, h):
                raise ValueError(f"cameras[{i}].radius_px ({c.name}): {c.radius_px:g} is larger than the {w}x{h} image's "
                                 f"diagonal ({math.hypot(w, h):.0f} px): the image would be a sliver of the lens")
        self._timings_agree(_given_in(info))
        self._cameras_see_the_floor()
        t = self.tracking
        if t.short_height_m != 0 and not 0.5 <= t.short_height_m < t.person_height_m:
            raise ValueError(f"tracking.short_height_m: {t.short_height_m} must be 0 (off) or at least 0.5 and below "
                             f"tracking.person_height_m ({t.person_height_m})")
        return self

    def _timings_agree(self, given):
        """Periods that contradict each other: the daemon would wait in STARTUP, or stop, for good.  The error
        is located at the first of the keys involved that the file gives."""
        frame = 1.0 / self.perception.frame_rate_hz
        cycle = 1.0 / self.service.cycle_hz
        # a cycle reads each camera's newest frame, younger than one frame period while the camera streams on
        # time (measured: at most 0.100 s at 10 Hz frames and 10 Hz cycles); health faults on age > timeout
        for key in ("frame_timeout_s", "freeze_s"):
            v = getattr(self.health, key)
            if v < frame:
                at = next((k for k in (f"health.{key}", "perception.frame_rate_hz") if given(k)), f"health.{key}")
                what = "" if at == f"health.{key}" else f"health.{key} "
                raise ValueError(f"{at}: {what}{v:g} s is shorter than one frame period (1/perception.frame_rate_hz "
                                 f"= {frame:.3g} s): a camera streaming on time would look stale or frozen "
                                 "between its frames")
        if self.service.dead_man_s < 2 * cycle:
            at = next((k for k in ("service.dead_man_s", "service.cycle_hz") if given(k)), "service.dead_man_s")
            what = "" if at == "service.dead_man_s" else "service.dead_man_s "
            raise ValueError(f"{at}: {what}{self.service.dead_man_s:g} s is shorter than two cycles "
                             f"(1/service.cycle_hz = {cycle:.3g} s): the arm would be stopped between any two commands")

    def _cameras_see_the_floor(self):
        """Each camera must see some of a person standing anywhere on the room's floor, and a small person at the room's far corners must make
        a blob larger than perception.min_blob_area_px (else people are invisible: full speed beside them)."""
        import numpy as np

        from safetyd.camera.fisheye import FisheyeCamera

        sx, sy, _ = self.room_size_m
        roi_max = math.radians(self.perception.roi_max_incidence_deg)
        gx, gy = np.meshgrid(np.linspace(-sx / 2, sx / 2, 41), np.linspace(-sy / 2, sy / 2, 41))
        h = self.tracking.person_height_m      # a standing person anywhere in the room: some of them in view
        floor = np.concatenate([np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, f * h)], axis=1)
                                for f in (0.1, 0.5, 0.9)])
        cams = [FisheyeCamera.from_config(c) for c in self.cameras]
        for i, (c, cam) in enumerate(zip(self.cameras, cams)):
            if not _visible(cam, roi_max, floor).any():
                raise ValueError(f"cameras[{i}].rpy_deg ({c.name}): with rpy_deg {c.rpy_deg} and fov_deg {c.fov_deg:g} "
                                 f"this camera sees nobody standing anywhere on the room's floor ({sx:g} x {sy:g} m)")
        corners = [(a * sx / 2, b * sy / 2) for a in (-1, 1) for b in (-1, 1)]
        far = math.hypot(sx / 2, sy / 2)
        corners = [(x * min(1.0, DETECT_RANGE_M / far), y * min(1.0, DETECT_RANGE_M / far)) for x, y in corners]
        best = [max(person_blob_area_px(cam, roi_max, xy) for cam in cams) for xy in corners]
        seen = [a for a in best if a > 0]
        if seen:
            bound = BLOB_AREA_MARGIN * min(seen)
            why = (f"the blob of a {SMALL_PERSON_HEIGHT_M:g} m tall person at the room's farthest corner "
                   f"(or {DETECT_RANGE_M:g} m away)")
        else:      # no camera sees a corner (a small field of view): a fixed share of the smallest lens circle
            bound = 1e-3 * min(math.pi * cam.radius_px ** 2 for cam in cams)
            why = "0.1 % of the lens circle"
        if self.perception.min_blob_area_px > bound:
            raise ValueError(f"perception.min_blob_area_px: {self.perception.min_blob_area_px:g} is above {bound:.0f} px, "
                             f"{why}: such a person would never be detected")

    def camera(self, name: str) -> CameraConfig:
        for c in self.cameras:
            if c.name == name:
                return c
        raise KeyError(name)


def _given_in(info):
    """given("health.freeze_s"): whether the document being validated sets that key (for locating an error
    that involves several keys at the one the user wrote)."""
    doc = (info.context or {}).get("doc") if info is not None and info.context else None

    def given(dotted_key: str) -> bool:
        data = doc.data if doc is not None else None
        for part in dotted_key.split("."):
            if not isinstance(data, dict) or part not in data:
                return False
            data = data[part]
        return True
    return given


def _visible(cam, roi_max: float, p_B):
    """Which base-frame points (N, 3) the camera images: inside its field of view, the region of interest
    and the image."""
    import numpy as np

    theta, alpha = cam.bearing_base(p_B)
    px = cam.bearing_to_pixel(theta, alpha)
    return ((alpha <= min(cam.max_incidence, roi_max)) & (px[:, 0] >= 0) & (px[:, 0] < cam.width)
            & (px[:, 1] >= 0) & (px[:, 1] < cam.height))


def person_blob_area_px(cam, roi_max: float, xy, height_m: float = SMALL_PERSON_HEIGHT_M,
                        radius_m: float = SMALL_PERSON_RADIUS_M, n: int = 16) -> float:
    """Pixel area of a person (a flat 2 radius_m x height_m board facing the camera) standing at xy: the
    board's grid projected, the cells imaged summed (0: not seen)."""
    import numpy as np

    c = cam.position_B
    d = np.asarray(xy, float) - c[:2]
    dist = float(np.hypot(*d))
    u = d / dist if dist > 1e-9 else np.array([1.0, 0.0])
    perp = np.array([-u[1], u[0]])
    S, Z = np.meshgrid(np.linspace(-radius_m, radius_m, n + 1), np.linspace(0.0, height_m, 2 * n + 1))
    P = np.stack([xy[0] + S * perp[0], xy[1] + S * perp[1], Z], -1).reshape(-1, 3)
    theta, alpha = cam.bearing_base(P)
    px = cam.bearing_to_pixel(theta, alpha).reshape(Z.shape + (2,))
    ok = _visible(cam, roi_max, P).reshape(Z.shape)
    a = px[:-1, 1:] - px[:-1, :-1]
    b = px[1:, :-1] - px[:-1, :-1]
    cell = np.abs(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])
    vis = ok[:-1, :-1] & ok[1:, :-1] & ok[:-1, 1:] & ok[1:, 1:]
    return float(cell[vis].sum())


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
