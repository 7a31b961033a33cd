"""Plain data types shared by every stage of the daemon.

This module imports nothing of the project: every stage (camera model,
perception, localisation, tracking, proximity, supervisor, service) and the
simulator speak in these types.  All of them are immutable; arrays inside them
must be treated as read-only.

Units are SI (metres, seconds, radians).  Positions are in the robot **base
frame** B (x forward, y left, z up, origin on the floor under the arm's first
joint) unless a name says otherwise.  Poses follow Drake's monogram notation:
``X_BC`` is the pose of frame C expressed in frame B, as a 4x4 homogeneous
matrix, so that ``p_B = X_BC @ p_C``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------
# Supervisor states and reasons
# --------------------------------------------------------------------------
class State(enum.IntEnum):
    """Supervisor states ordered by severity, so "strictest wins" is ``max()``.

    The names are the contract (SPEC section 3): logs, metrics and scenario
    files use them verbatim.  ``STARTUP`` holds the arm still like ``STOP``
    but is only ever the first state.
    """

    RUN = 0
    SLOW = 1
    REORIENT = 2
    STOP = 3
    STARTUP = 4
    FAULT = 5


class Reason(str, enum.Enum):
    """Reason codes carried by every decision and every logged transition."""

    STARTUP = "startup"
    CLEAR = "clear"
    WARNING_DISTANCE = "warning_distance"
    WARNING_ZONE = "warning_zone"
    INTERACTION = "interaction"
    PROTECTIVE_DISTANCE = "protective_distance"
    PROTECTIVE_ZONE = "protective_zone"
    NO_SAFE_SPEED = "no_safe_speed"
    BLIND = "blind_perception"
    UNSEEN_SPACE = "unseen_space"
    RESET = "reset"
    RESET_REFUSED = "reset_refused"
    SHUTDOWN = "shutdown"
    STALE_CAMERA = "stale_camera"
    FROZEN_CAMERA = "frozen_camera"
    DARK_CAMERA = "dark_camera"
    STALE_ENCODER = "stale_encoder"
    POSE_MISMATCH = "pose_mismatch"
    POSE_UNVERIFIED = "pose_unverified"
    INVALID_INPUT = "invalid_input"
    CYCLE_OVERRUN = "cycle_overrun"
    INTERNAL_ERROR = "internal_error"
    CONFIG_RELOADED = "config_reloaded"


# --------------------------------------------------------------------------
# Hardware inputs
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class Frame:
    """One image from one camera.

    image: (H, W, 3) uint8, BGR (OpenCV order).
    stamp: capture time in seconds on the daemon's clock.
    seq:   sequence number, strictly increasing per camera while it streams.
    """

    camera: str
    seq: int
    stamp: float
    image: NDArray[np.uint8]


@dataclass(frozen=True)
class JointState:
    """Joint encoder reading of the arm.

    positions, velocities: (n_joints,) rad, rad/s.
    nominal_velocities: (n_joints,) rad/s, the velocity the task would command
        at speed scale 1 at this instant (the controller's plan), or None when
        the controller does not publish it; the supervisor then assumes the
        worst case (every link at ``robot.max_tcp_speed_mps`` toward the person).
    """

    stamp: float
    positions: FloatArray
    velocities: FloatArray
    nominal_velocities: FloatArray | None = None


class CommandMode(str, enum.Enum):
    MOVE = "move"          # follow the task at ``speed_scale``
    HOLD = "hold"          # protective stop: controlled braking, then hold
    REORIENT = "reorient"  # pause the task, turn to face ``reorient_azimuth``


@dataclass(frozen=True)
class Command:
    """What the supervisor sends to the arm each cycle.

    speed_scale: in [0, 1], applied to the task's joint velocities.
    reorient_azimuth: base-frame azimuth (rad) to face, in REORIENT mode.
    max_joint_speed: rad/s cap on every joint, in REORIENT mode.
    joint1_velocity: rad/s for joint 1 in REORIENT mode, the other joints
        holding (the daemon's image-based turn, safetyd.servo.reorient;
        within max_joint_speed); None: the arm turns toward reorient_azimuth
        by itself.
    """

    stamp: float
    mode: CommandMode
    speed_scale: float
    reorient_azimuth: float | None = None
    max_joint_speed: float | None = None
    joint1_velocity: float | None = None

    @staticmethod
    def hold(stamp: float) -> "Command":
        return Command(stamp=stamp, mode=CommandMode.HOLD, speed_scale=0.0)


# --------------------------------------------------------------------------
# Perception
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class CameraHealth:
    """Health of one camera's perception, reported with every processed frame.

    ready: the background model is built and usable.
    rebuilding: the model is being rebuilt after a sudden illumination change.
    frozen: the image content has not changed for too long.
    dark: the image is masked or black (no usable signal).
    """

    camera: str
    stamp: float
    seq: int
    ready: bool
    rebuilding: bool = False
    frozen: bool = False
    dark: bool = False


@dataclass(frozen=True)
class Blob:
    """A moving object seen by one camera, expressed as bearings.

    azimuth: rad, in the camera frame, atan2(v, u) of the blob's foot-most
        axis (people appear as radial strokes toward the circle's border).
    incidence_top, incidence_bottom: rad, incidence of the highest body point
        (closest to the principal point) and of the lowest visible point.
    area_px: pixel count of the blob's mask.
    bbox_px: (x, y, w, h) in the fisheye image.
    centroid_px: (u, v) absolute pixel coordinates of the mask's centroid.
    pattern_id: identity of the object in this camera, kept through occlusion.
    confidence: in [0, 1].
    top_occluded: the blob's highest point borders the arm's mask (or the
        region of interest's inner edge), so the head may be hidden behind the
        arm: the true incidence_top is at most the reported one, and the person
        may be nearer than the top suggests.  Localisation then takes the top
        as a bound, not a measurement.
    half_width: rad, half the blob's azimuth span as seen from the camera's
        axis (its widest extent across the radial stroke); NaN when unknown
        (a blob around the principal point, or an emulated blob partly
        hidden).  An upright body of radius r at horizontal range rho spans
        asin(r / rho) on each side, whatever its height, so localisation takes
        it as a bound on the range (safetyd.localisation, "Width bound").
    """

    camera: str
    stamp: float
    azimuth: float
    incidence_top: float
    incidence_bottom: float
    area_px: int
    bbox_px: tuple[int, int, int, int]
    centroid_px: tuple[float, float]
    pattern_id: int
    confidence: float = 1.0
    top_occluded: bool = False
    half_width: float = math.nan


@dataclass(frozen=True)
class PerceptionOutput:
    """Everything one camera's perception says about one frame."""

    health: CameraHealth
    blobs: tuple[Blob, ...] = ()


# --------------------------------------------------------------------------
# Localisation and tracking
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class Detection:
    """A person located on the floor plane from one or more cameras.

    xy: (2,) m, base frame.  cov: (2, 2) m^2.
    """

    stamp: float
    xy: FloatArray
    cov: FloatArray
    cameras: tuple[str, ...]
    height_m: float | None = None


class TrackStatus(str, enum.Enum):
    TENTATIVE = "tentative"
    CONFIRMED = "confirmed"
    COASTING = "coasting"


@dataclass(frozen=True)
class Track:
    """A tracked person, predicted to the supervisor's cycle time.

    xy, v: (2,) m and m/s in the base frame.  cov: (4, 4) state covariance of
    (x, y, vx, vy).  speed_toward_arm: m/s, positive when closing in on the
    arm's base axis.  z_d: position uncertainty radius (m) for SSM.
    radius_m, height_m: body size assumed for the proximity capsule.
    """

    id: int
    status: TrackStatus
    stamp: float
    xy: FloatArray
    v: FloatArray
    cov: FloatArray
    speed_toward_arm: float
    z_d: float
    radius_m: float = 0.25
    height_m: float = 1.8


# --------------------------------------------------------------------------
# Arm and proximity
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class LinkState:
    """One arm link as a capsule in the base frame.

    a, b: (3,) m, the capsule's segment end points.  radius: m.
    va, vb: (3,) m/s, velocity of the end points at the nominal (scale 1)
        task speed, used for the arm's speed toward a person.
    """

    name: str
    a: FloatArray
    b: FloatArray
    radius: float
    va: FloatArray
    vb: FloatArray


@dataclass(frozen=True)
class PairDistance:
    """Minimum distance between one arm link and one person capsule."""

    track_id: int
    link: str
    distance: float
    point_on_link: FloatArray
    point_on_person: FloatArray
    link_speed_toward: float  # m/s at scale 1, positive when closing


# --------------------------------------------------------------------------
# Supervisor output
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class Event:
    """One line of the append-only event log."""

    t: float
    kind: str           # "transition", "reset", "fault", "config", ...
    from_state: str
    to_state: str
    reason: str
    terms: dict = field(default_factory=dict)   # S_p terms that caused it
    person: int | None = None
    link: str | None = None
    detail: str = ""

    def to_json_dict(self) -> dict:
        return {
            "t": self.t, "kind": self.kind, "from": self.from_state,
            "to": self.to_state, "reason": self.reason, "terms": self.terms,
            "person": self.person, "link": self.link, "detail": self.detail,
        }
