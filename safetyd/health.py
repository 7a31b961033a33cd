"""Per-cycle health of the supervisor's inputs.

Two outcomes besides "healthy":

- **blind**: fewer than ``health.min_cameras`` cameras have a ready background
  model (startup, rebuilding after an illumination change).  The supervisor
  stops with reason ``blind_perception`` and releases by itself once the
  models are ready: a light switch is an everyday event, not a failure.
- **faults** (the supervisor latches FAULT): a stale camera (newest frame, or
  newest perception report, older than ``frame_timeout_s``), a frozen camera
  (perception says so, the sequence number did not advance for ``freeze_s``,
  went backwards, or a newer stamp arrived with the same sequence number), a
  dark or masked camera, a stale or missing encoder reading, encoder and
  visual pose disagreeing by more than ``max_pose_error_m``, NaN or
  out-of-range inputs, a cycle overrun, an internal error.

Faults are only raised for cameras marked ``required`` (the default); an
unhealthy optional camera simply does not count as ready.

Pure: the little this needs to remember between cycles (each camera's last
sequence number and when it last advanced) is a ``HealthMemory`` value that
goes in and comes back out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np

from safetyd.config import ZoneConfig
from safetyd.types import CameraHealth, JointState, LinkState, Reason, Track

if TYPE_CHECKING:  # pragma: no cover
    from safetyd.arm_model import ArmModel
    from safetyd.supervisor import SupervisorInputs

# tolerances on "out of range" (documented in docs/supervisor.md)
STAMP_FUTURE_TOLERANCE_S = 1e-3     # a reading stamped later than now by more than this is invalid
JOINT_LIMIT_TOLERANCE_RAD = 0.02    # encoder beyond its joint limit by more than this is invalid
JOINT_SPEED_TOLERANCE = 1.5         # |qdot| above this times the URDF velocity limit is invalid

# faults in the order they are reported (the first one is the reason)
FAULT_ORDER = (Reason.INTERNAL_ERROR, Reason.INVALID_INPUT, Reason.CYCLE_OVERRUN, Reason.STALE_ENCODER,
               Reason.POSE_MISMATCH, Reason.STALE_CAMERA, Reason.FROZEN_CAMERA, Reason.DARK_CAMERA)
# faults that only hold STARTUP (the system is still coming up: inputs not fresh yet, the room's lights
# not on yet; a dark or frozen frame never enters the initial model) rather than latching FAULT; a pose
# mismatch is the hardware disagreeing with itself whenever it is seen, and latches
STARTUP_TOLERATED = frozenset({Reason.CYCLE_OVERRUN, Reason.STALE_ENCODER, Reason.STALE_CAMERA,
                               Reason.FROZEN_CAMERA, Reason.DARK_CAMERA})


@dataclass(frozen=True)
class CameraMemory:
    seq: int
    seq_changed_at: float   # supervisor time when seq last advanced
    stamp: float            # stamp of the report that carried seq


@dataclass(frozen=True)
class HealthMemory:
    """cameras: each camera's last sequence number.  pose: the newest visual pose check
    (disagreement in m, supervisor time), kept because most cycles carry none: a mismatch stands
    until a newer check agrees, so no cycle without an estimate reads as "the pose is fine"."""

    cameras: tuple[tuple[str, CameraMemory], ...] = ()
    pose: tuple[float, float] | None = None

    def get(self, name: str) -> CameraMemory | None:
        for n, m in self.cameras:
            if n == name:
                return m
        return None


@dataclass(frozen=True)
class Fault:
    reason: Reason
    detail: str


@dataclass(frozen=True)
class HealthVerdict:
    """faults: every problem found, in FAULT_ORDER.  blind: fewer than
    min_cameras ready.  all_ready: every required camera ready (STARTUP exit).
    pose_unverified_s: the age of the newest pose estimate (or, before the
    first, the time since the pose check got its first frames) when it is
    older than ``health.max_pose_check_age_s`` (the cameras have not
    confirmed the encoders: a STOP, not a latch), else None."""

    faults: tuple[Fault, ...]
    blind: bool
    ready_cameras: tuple[str, ...]
    all_ready: bool
    memory: HealthMemory
    pose_unverified_s: float | None = None

    @property
    def healthy(self) -> bool:
        return not self.faults

    @property
    def first(self) -> Fault | None:
        return self.faults[0] if self.faults else None


def _finite(*xs) -> bool:
    return all(math.isfinite(x) for x in xs)


def _finite_array(a) -> bool:
    a = np.asarray(a, dtype=float)
    return bool(np.isfinite(a).all())


def assess(cfg: ZoneConfig, inp: "SupervisorInputs", memory: HealthMemory, last_now: float | None,
           arm: "ArmModel | None" = None) -> HealthVerdict:
    """Health of one cycle's inputs; returns the verdict and the updated memory."""
    hc = cfg.health
    now = inp.now
    found: list[Fault] = []

    def fault(reason: Reason, detail: str) -> None:
        found.append(Fault(reason, detail))

    if inp.internal_error:
        fault(Reason.INTERNAL_ERROR, str(inp.internal_error))
    if not isinstance(now, (int, float)) or not math.isfinite(now):
        # nothing else can be judged without a clock
        fault(Reason.INVALID_INPUT, f"now = {now!r}")
        return HealthVerdict(tuple(found), True, (), False, memory)
    if last_now is not None and now < last_now:
        fault(Reason.INVALID_INPUT, f"time went backwards: now {now} < previous {last_now}")
    if inp.cycle_overrun:
        fault(Reason.CYCLE_OVERRUN, f"cycle longer than {hc.max_cycle_s} s")
    if not _finite(inp.latency_s) or inp.latency_s < 0.0:
        fault(Reason.INVALID_INPUT, f"latency_s = {inp.latency_s!r}")
    _check_joints(cfg, inp.joints, now, arm, fault)
    pose = memory.pose
    if inp.pose_error_m is not None:
        if not _finite(inp.pose_error_m) or inp.pose_error_m < 0.0:
            fault(Reason.INVALID_INPUT, f"pose_error_m = {inp.pose_error_m!r}")
        else:
            pose = (float(inp.pose_error_m), float(now))
    if pose is not None and pose[0] > hc.max_pose_error_m:
        fault(Reason.POSE_MISMATCH, f"encoder and visual pose differ by {pose[0]:.3f} m > {hc.max_pose_error_m} m"
              + ("" if pose[1] == now else f" (newest check, at t = {pose[1]:.3f} s)"))
    _check_tracks(inp.tracks, fault)
    _check_links(inp.links, fault)

    ready: list[str] = []
    all_ready = True
    mem_out: list[tuple[str, CameraMemory]] = []
    for cam in cfg.cameras:
        report = inp.camera_health.get(cam.name)
        stamp = inp.camera_last_stamp.get(cam.name)
        problems: list[Fault] = []
        mem = memory.get(cam.name)
        new_mem = mem
        if report is None or stamp is None:
            problems.append(Fault(Reason.STALE_CAMERA, f"camera {cam.name}: no frame yet"))
        elif not _finite(stamp, report.stamp) or not isinstance(report.seq, int):
            problems.append(Fault(Reason.INVALID_INPUT, f"camera {cam.name}: stamp {stamp!r} / report {report!r}"))
        else:
            new_mem, seq_problem = _check_seq(cam.name, report, mem, now, hc.freeze_s)
            if seq_problem:
                problems.append(seq_problem)
            if stamp > now + STAMP_FUTURE_TOLERANCE_S or report.stamp > now + STAMP_FUTURE_TOLERANCE_S:
                problems.append(Fault(Reason.INVALID_INPUT, f"camera {cam.name}: stamp in the future"))
            age = now - min(stamp, report.stamp)
            if age > hc.frame_timeout_s:
                problems.append(Fault(Reason.STALE_CAMERA,
                                      f"camera {cam.name}: newest frame {age:.3f} s old > {hc.frame_timeout_s} s"))
            if report.frozen:
                problems.append(Fault(Reason.FROZEN_CAMERA, f"camera {cam.name}: image frozen (perception)"))
            if report.dark:
                problems.append(Fault(Reason.DARK_CAMERA, f"camera {cam.name}: image dark or masked"))
        if new_mem is not None:
            mem_out.append((cam.name, new_mem))
        is_ready = (not problems and report is not None and report.ready and not report.rebuilding)
        if is_ready:
            ready.append(cam.name)
        elif cam.required:
            all_ready = False
        if cam.required:
            found.extend(problems)
    order = {r: i for i, r in enumerate(FAULT_ORDER)}
    found.sort(key=lambda f: order.get(f.reason, len(order)))
    blind = len(ready) < hc.min_cameras
    # the cameras must confirm the encoders and keep doing so: without an estimate (the mark hidden, or
    # not found) the last agreeing check would stand for ever, and an offset present from the start would
    # never be judged (docs/supervisor.md "Encoder and vision")
    unverified = None
    since = pose[1] if pose is not None else inp.pose_checks_since
    if since is not None and hc.max_pose_check_age_s > 0.0 and now - since > hc.max_pose_check_age_s:
        unverified = float(now - since)
    return HealthVerdict(tuple(found), blind, tuple(ready), all_ready and not blind, HealthMemory(tuple(mem_out), pose),
                         unverified)


def _check_seq(name: str, report: CameraHealth, mem: CameraMemory | None, now: float,
               freeze_s: float) -> tuple[CameraMemory, Fault | None]:
    """Our own freeze check on sequence numbers and stamps."""
    if mem is None or report.seq > mem.seq:
        return CameraMemory(report.seq, now, report.stamp), None
    if report.seq < mem.seq:
        return (CameraMemory(report.seq, now, report.stamp),
                Fault(Reason.FROZEN_CAMERA, f"camera {name}: sequence went backwards {mem.seq} -> {report.seq}"))
    # same sequence number
    if report.stamp > mem.stamp:
        return (CameraMemory(mem.seq, mem.seq_changed_at, report.stamp),
                Fault(Reason.FROZEN_CAMERA, f"camera {name}: new stamp with the same sequence number {report.seq}"))
    if now - mem.seq_changed_at > freeze_s:
        return mem, Fault(Reason.FROZEN_CAMERA,
                          f"camera {name}: sequence {report.seq} not advancing for {now - mem.seq_changed_at:.3f} s")
    return mem, None


def _check_joints(cfg: ZoneConfig, js: JointState | None, now: float, arm, fault) -> None:
    if js is None:
        fault(Reason.STALE_ENCODER, "no encoder reading")
        return
    if not _finite(js.stamp):
        fault(Reason.INVALID_INPUT, f"encoder stamp {js.stamp!r}")
        return
    if js.stamp > now + STAMP_FUTURE_TOLERANCE_S:
        fault(Reason.INVALID_INPUT, f"encoder stamp {js.stamp} in the future (now {now})")
    if now - js.stamp > cfg.health.encoder_timeout_s:
        fault(Reason.STALE_ENCODER, f"encoder reading {now - js.stamp:.3f} s old > {cfg.health.encoder_timeout_s} s")
    try:
        rows = [js.positions, js.velocities] + ([js.nominal_velocities] if js.nominal_velocities is not None else [])
        J = np.array(rows, dtype=float)                                           # (2 or 3, n)
    except (TypeError, ValueError) as e:
        fault(Reason.INVALID_INPUT, f"encoder arrays: {e}")
        return
    if J.ndim != 2 or (arm is not None and J.shape[1] != arm.n):
        fault(Reason.INVALID_INPUT, f"encoder arrays have shape {J.shape}, the arm has {getattr(arm, 'n', '?')} joints")
        return
    if not np.isfinite(J).all():
        fault(Reason.INVALID_INPUT, f"encoder reading not finite: {J.tolist()}")
        return
    if arm is not None:
        q, qd = J[0], np.abs(J[1])
        bad = (q < arm.lower - JOINT_LIMIT_TOLERANCE_RAD) | (q > arm.upper + JOINT_LIMIT_TOLERANCE_RAD)
        if bad.any():
            fault(Reason.INVALID_INPUT, f"encoder position beyond joint limits at joints {np.flatnonzero(bad).tolist()}")
        fast = (arm.max_velocity > 0) & (qd > arm.max_velocity * JOINT_SPEED_TOLERANCE)
        if fast.any():
            fault(Reason.INVALID_INPUT, f"encoder velocity beyond limits at joints {np.flatnonzero(fast).tolist()}")


def _check_tracks(tracks: Sequence[Track], fault) -> None:
    if not tracks:
        return
    try:
        X = np.array([(t.xy[0], t.xy[1], t.v[0], t.v[1], t.speed_toward_arm, t.z_d, t.radius_m, t.height_m)
                      for t in tracks], dtype=float)                                # (N, 8)
        shapes_ok = all(np.shape(t.xy) == (2,) and np.shape(t.v) == (2,) for t in tracks)
    except (TypeError, ValueError, IndexError) as e:
        fault(Reason.INVALID_INPUT, f"tracks: {e}")
        return
    bad = ~np.isfinite(X).all(axis=1) | (X[:, 5] < 0.0) | (X[:, 6] <= 0.0) | (X[:, 7] <= 0.0)
    if bad.any() or not shapes_ok:
        i = int(np.argmax(bad)) if bad.any() else 0
        t = tracks[i]
        fault(Reason.INVALID_INPUT, f"track {t.id}: xy {np.asarray(t.xy).tolist()} v {np.asarray(t.v).tolist()} "
                                    f"z_d {t.z_d} r {t.radius_m} h {t.height_m} speed {t.speed_toward_arm}")


def _check_links(links: Sequence[LinkState], fault) -> None:
    if not links:
        fault(Reason.INVALID_INPUT, "no arm links: separation cannot be computed")
        return
    try:
        E = np.array([(l.a, l.b, l.va, l.vb) for l in links], dtype=float)          # (L, 4, 3)
        r = np.array([l.radius for l in links], dtype=float)
    except (TypeError, ValueError) as e:
        fault(Reason.INVALID_INPUT, f"links: {e}")
        return
    bad = ~np.isfinite(E).all(axis=(1, 2)) | ~np.isfinite(r) | (r < 0.0)
    if bad.any():
        fault(Reason.INVALID_INPUT, f"link {links[int(np.argmax(bad))].name}: not finite")
