"""The daemon's cycle: the one place that wires the stages together.

    frames -> perception (per camera) -> localisation -> tracking
    encoders -> arm model -> link capsules -> proximity  (inside the supervisor)
    mark in frames -> visual pose estimate -> pose cross-check
    tracks + links + health -> supervisor -> events (fsync) -> command
    REORIENT: mark's theta in the frames -> joint-1 velocity (safetyd.servo.reorient)

``safetyd run`` (real time, service) and ``safetyd replay`` (simulated time,
faster than real time) both drive this same class; they differ only in the
clock, the hardware and the event-log path they pass in (STYLE.md: the
environment is passed in).  ``step()`` does not raise on bad inputs or
stage errors: anything unexpected becomes a FAULT decision with a HOLD
command.  The one exception is an event log that cannot be written: then
it sends HOLD and raises (an unlogged decision is not acted on).
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field, replace

from safetyd.arm_model import ArmModel
from safetyd.camera import FisheyeCamera
from safetyd.config import ZoneConfig
from safetyd.hardware import Clock, DetectionSource, Hardware
from safetyd.line_of_sight import LineOfSight
from safetyd.unseen_space import UnseenSpace
from safetyd.types import (Blob, Command, Event, Frame, JointState, PerceptionOutput, Reason,
                           State, Track, TrackStatus)


@dataclass(frozen=True)
class CycleResult:
    """What one cycle saw and decided (for replay metrics, status and recordings)."""

    now: float
    state: State
    reason: str
    command: Command
    tracks: tuple[Track, ...]
    separation_m: float
    protective_distance_m: float
    warning_distance_m: float
    speed_scale: float
    latency_s: float
    pose_error_m: float | None
    compute_s: float                       # wall-clock time of the cycle (metrics only, never decisions)
    events: tuple[Event, ...]
    outputs: tuple[PerceptionOutput, ...] = ()
    frames: tuple[Frame, ...] = ()
    joints: JointState | None = None
    terms: dict = field(default_factory=dict)
    reset_requested: bool = False
    command_s: float = 0.0                 # wall-clock time from reading the inputs to sending the command
    reconfigure_s: float = 0.0             # of compute_s, rebuilding the stages for a reload (the arm held)


class LatencyHold:
    """The pipeline latency that enters T_r: the largest measured in the last
    ``window_s`` (one frame period and half a cycle).

    The daemon cycles faster than the cameras deliver (30 Hz against 15 fps),
    so the newest frame's age is a sawtooth: 0 or 33 ms of sampling delay on
    top of the pipeline's own.  Fed to the SSM cycle by cycle, it made S_p and
    the SLOW speed scale flicker at the frame rate (0.45 / 0.55 in the lab
    scenario): a speed command chattering at 15 Hz.  The largest of the last
    frame period is the sawtooth's peak, steady, and never less than the
    latency measured now."""

    def __init__(self, window_s: float):
        self.window_s = float(window_s)
        self._h: deque[tuple[float, float]] = deque()

    def add(self, now: float, latency_s: float) -> float:
        """Record this cycle's latency; returns the largest of the window (a
        non-finite one as it is, for the supervisor to refuse)."""
        if not math.isfinite(latency_s):
            return latency_s
        self._h.append((now, latency_s))
        while self._h and self._h[0][0] < now - self.window_s:
            self._h.popleft()
        return max(v for _, v in self._h)


class Daemon:
    """One supervisor cycle per ``step()``.

    cfg: validated zone file.  hardware: frames, joints in; commands out.
    clock: the daemon's time.  event_log: an ``safetyd.eventlog.EventLog``
    (append + fsync).  use_detections: take ready-made perception outputs
    from the hardware (the simulator's ``detections`` fidelity) instead of
    running pixel perception.
    """

    def __init__(self, cfg: ZoneConfig, hardware: Hardware, clock: Clock, event_log,
                 *, use_detections: bool = False, keep_frames: bool = False,
                 pose_check_every: int = 3, perception_workers: int = 1, perception_processes: bool = False):
        self.hw = hardware
        self.clock = clock
        self.log = event_log
        self.use_detections = use_detections
        self.keep_frames = keep_frames
        self.pose_check_every = pose_check_every
        # perception_workers > 1: the cameras of a cycle on that many threads, or worker processes with
        # perception_processes (same outputs as serial; with processes the pipelines live in the workers)
        if perception_processes:
            from safetyd.perception.processes import ProcessPerception
            self._perception_pool = ProcessPerception(perception_workers)
        else:
            from safetyd.perception.parallel import ParallelPerception
            self._perception_pool = ParallelPerception(perception_workers)
        self._pending_cfg: ZoneConfig | None = None
        self._reset_requested = False
        self._frame_sets = 0
        self._servo_error: str | None = None
        self._pose_error_next: float | None = None    # the pose check run after the last command
        self._pose_checks_since: float | None = None  # the first cycle with frames for the pose check
        self._configure(cfg)
        self.sup_state = self.supervisor.initial_state(clock.now())

    # ------------------------------------------------------------------
    def _configure(self, cfg: ZoneConfig) -> bool:
        """Build every stage for ``cfg`` first, then swap them in together, so
        a configuration that cannot be built leaves the running one intact.
        Returns whether the cameras (and their perception) were rebuilt."""
        from safetyd.localisation import Localiser
        from safetyd.pose_check import JointHistory
        from safetyd.supervisor import Supervisor
        from safetyd.tracking import Tracker

        old = getattr(self, "cfg", None)
        arm = ArmModel.load(cfg.robot.model)
        cameras = [FisheyeCamera.from_config(c) for c in cfg.cameras]
        cameras_changed = old is None or [c.model_dump() for c in old.cameras] != [c.model_dump() for c in cfg.cameras] \
            or old.perception != cfg.perception
        new: dict = {"cfg": cfg, "arm": arm, "supervisor": Supervisor(cfg, arm), "_reorient": None, "_joint_history": JointHistory(),
                     "_latency_hold": LatencyHold(1.0 / cfg.perception.frame_rate_hz + 0.5 / cfg.service.cycle_hz)}
        if cameras_changed or old.robot.model != cfg.robot.model:
            new["_pose_check"] = None              # (a pending check's result is kept: _pose_error_next)
        if cameras_changed:
            new["cameras"] = cameras
            new["camera_by_name"] = {c.name: c for c in cameras}
            new["perception"] = self._build_perception(cameras, cfg)
            new["camera_health"] = {c.name: None for c in cameras}
            new["camera_last_stamp"] = {c.name: None for c in cameras}
            new["localiser"] = Localiser(cameras, cfg.tracking)
        if old is None or old.tracking != cfg.tracking or cameras_changed:
            new["tracker"] = Tracker(cfg.tracking, room_size_m=tuple(cfg.room_size_m))
            h = cfg.tracking.person_height_m
            new["line_of_sight"] = LineOfSight(cameras, body_heights_m=(0.6 * h, 0.9 * h),
                                               person_radius_m=cfg.tracking.person_radius_m)
            new["_seen_people"] = ()
        if old is None or old.tracking != cfg.tracking or old.coverage != cfg.coverage or cameras_changed:
            cov = cfg.coverage
            new["unseen_space"] = UnseenSpace(
                cameras, cfg.tracking.person_height_m, cfg.tracking.person_radius_m,
                cfg.tracking.coast_reach_speed_mps, watch_radius_m=cov.watch_radius_m, cell_m=cov.cell_m,
                min_clear_points=cov.min_clear_points) if cov.enabled else None
        if cameras_changed:
            # worker processes start here, not in a cycle, and before the swap: pipelines whose workers
            # cannot start leave the running configuration in place (the reload is not applied)
            try:
                self._perception_pool.prepare(new["perception"])
            except Exception as e:
                # the pool may have let the running pipelines' workers go: the next cycle latches a FAULT
                self._servo_error = self._servo_error or f"perception workers: {type(e).__name__}: {e}"
                raise
        for k, v in new.items():
            setattr(self, k, v)
        self.tracker.hand_over_to_unseen = self.unseen_space is not None
        return cameras_changed

    def _seeing_cameras(self, now: float) -> list[str]:
        """Cameras whose last output is ready, not frozen or dark, and fresh
        (within health.frame_timeout_s): the ones whose silence is evidence."""
        out = []
        for name, h in self.camera_health.items():
            last = self.camera_last_stamp.get(name)
            if h is not None and h.ready and not (h.frozen or h.dark) and last is not None \
                    and now - last <= self.cfg.health.frame_timeout_s:
                out.append(name)
        return out

    def _build_perception(self, cameras: list[FisheyeCamera], cfg: ZoneConfig) -> dict:
        if self.use_detections:
            return {}
        from safetyd.perception.pipeline import CameraPerception
        return {c.name: CameraPerception(c, cfg.perception) for c in cameras}

    def request_reload(self, cfg: ZoneConfig) -> None:
        """Take a new, already validated configuration at the next cycle boundary."""
        self._pending_cfg = cfg

    def request_reset(self) -> None:
        """Operator reset; the supervisor decides whether it is accepted."""
        self._reset_requested = True

    # ------------------------------------------------------------------
    def step(self, cycle_overrun: bool = False) -> CycleResult:
        """One cycle.  cycle_overrun: the caller's real-time loop missed this
        cycle's deadline (a FAULT input); replay never overruns."""
        t_wall = time.perf_counter()
        now = self.clock.now()
        events: list[Event] = []
        reconfigure_s = 0.0
        if self._pending_cfg is not None:
            cfg, self._pending_cfg = self._pending_cfg, None
            # the arm is held while the stages are rebuilt: starting perception worker processes takes a
            # second or more, and the last command must not stand unsupervised that long
            self.hw.send(Command.hold(now))
            t_cfg = time.perf_counter()
            try:
                cameras_changed = self._configure(cfg)
                events.append(Event(now, "config", self.sup_state.state.name, self.sup_state.state.name,
                                    Reason.CONFIG_RELOADED.value))
                awaiting_reset = self.sup_state.state == State.STOP and self.sup_state.needs_reset
                if cameras_changed and self.sup_state.state != State.FAULT and not awaiting_reset:
                    # new cameras start from nothing (no frame, no background model): that is a start-up,
                    # arm held, not a stale camera to latch a FAULT on; a latched FAULT, and a STOP that
                    # waits for an operator's reset, stay as they are
                    prev = self.sup_state.state.name
                    # (a pose mismatch already seen still stands: the encoder did not change with the cameras)
                    pose = self.sup_state.health.pose
                    self.sup_state = self.supervisor.initial_state(now)
                    self.sup_state = replace(self.sup_state, health=replace(self.sup_state.health, pose=pose))
                    events.append(Event(now, "transition", prev, State.STARTUP.name, Reason.CONFIG_RELOADED.value,
                                        detail="cameras reconfigured: their background models start again"))
            except Exception as e:  # a reload that cannot be applied keeps the old wiring
                events.append(Event(now, "config", self.sup_state.state.name, self.sup_state.state.name,
                                    Reason.INTERNAL_ERROR.value, detail=f"reload failed: {e}"))
            reconfigure_s = time.perf_counter() - t_cfg
        frames: list[Frame] = []
        outputs: list[PerceptionOutput] = []
        joints: JointState | None = None
        tracks: tuple[Track, ...] = ()
        unseen: tuple[Track, ...] = ()
        pose_error = None
        latency = latency_held = 0.0
        error: str | None = None
        try:
            frames = self.hw.read_frames()
            joints = self.hw.read_joints()
            q = joints.positions
            self._joint_history.add(joints.stamp, q)
            # link capsules at the encoder pose, with the velocities the task would have at full
            # speed (the supervisor assumes the worst case when the controller publishes no plan);
            # perception uses only their positions (egomotion mask)
            qd = joints.nominal_velocities if joints.nominal_velocities is not None else joints.velocities
            links = tuple(self.arm.link_states(q, qd))
            outputs = self._perceive(frames, links)
            newest = None
            for out in outputs:
                h = out.health
                self.camera_health[h.camera] = h
                prev = self.camera_last_stamp.get(h.camera)
                self.camera_last_stamp[h.camera] = h.stamp if prev is None else max(prev, h.stamp)
                newest = h.stamp if newest is None else max(newest, h.stamp)
            blobs: list[Blob] = [b for out in outputs if out.health.ready for b in out.blobs]
            self.line_of_sight.update(links, self._seeing_cameras(now), self._seen_people)
            self.tracker.set_line_of_sight(self.line_of_sight.sees_disc)
            if outputs:
                self.tracker.update(self.localiser.locate(blobs), now=newest)
                for xy, reach in self.tracker.pop_handed_over():      # orphans near the arm: now unseen space's
                    if self.unseen_space is None:                        # never dropped unaccounted: FAULT
                        raise RuntimeError("a track was handed over with no unseen space to take it")
                    self.unseen_space.seed(xy, reach)
            tracks = self.tracker.tracks_at(now)
            # the people seen this cycle hide what stands behind them (next cycle's line of sight)
            self._seen_people = tuple((t.xy, t.radius_m, t.height_m) for t in tracks
                                      if t.status == TrackStatus.CONFIRMED)
            if self.unseen_space is not None:
                # where a person could be that no ready camera sees (stand-ins for the SSM), as of the
                # newest frames: like the tracks' positions, its age is in the latency added to T_r
                if outputs:
                    self.unseen_space.update(now, links, self._seeing_cameras(now), self._seen_people, tracks)
                unseen = self.unseen_space.virtual_people(links)
            # the pose cross-check is a diagnostic, not on the path from a person to the stop: it runs
            # after the command (below) and its result enters the next cycle's decision
            pose_error, self._pose_error_next = self._pose_error_next, None
            if frames and self.sup_state.state == State.REORIENT:
                self._reorient_servo().see(frames, self._joint_history)      # the mark, for the turn
            # pipeline latency: age of the oldest camera's newest frame at decision time; T_r gets the
            # largest of the last frame period (LatencyHold), not this cycle's alone
            stamps = [s for s in self.camera_last_stamp.values() if s is not None]
            latency = self.clock.now() - min(stamps) if stamps else 0.0
            # a frame stamped a hair ahead of the clock (health refuses more than 1 ms) is 0 old; a NaN
            # stays NaN for the supervisor to refuse (max(0.0, nan) would have made it 0.0: the shortest T_r)
            latency = max(0.0, latency) if math.isfinite(latency) else latency
            latency_held = self._latency_hold.add(now, latency)
        except Exception as e:     # the supervisor turns it into a latched FAULT (its detail is logged)
            error = f"{type(e).__name__}: {e}"
            links = ()
        if self._servo_error is not None:
            error, self._servo_error = error or self._servo_error, None
        reset, self._reset_requested = self._reset_requested, False
        decision = self._decide(now, tracks, links, joints, pose_error, latency_held, error, reset, cycle_overrun,
                                unseen)
        events.extend(decision.events)
        command = decision.command
        if joints is not None:          # REORIENT: the joint-1 velocity from the mark's theta in the images
            try:
                command = self._reorient_servo().command(command, now, joints.positions)
            except Exception as e:      # hold now; the next cycle's supervisor latches the FAULT
                command = Command.hold(now)
                self._servo_error = f"reorient servo: {type(e).__name__}: {e}"
        if events:                 # written and fsync'ed before the command takes effect
            try:
                self.log.write_all(events)
            except Exception:
                # an event that cannot be logged must not be acted on: hold the arm, then fail loudly
                self.hw.send(Command.hold(now))
                raise
        self.hw.send(command)
        command_s = time.perf_counter() - t_wall
        self.sup_state = decision.state
        if frames and error is None:
            if self._pose_checks_since is None:
                self._pose_checks_since = now
            try:
                self._pose_error_next = self._check_pose(frames)
            except Exception as e:      # the next cycle's supervisor latches the FAULT
                self._servo_error = self._servo_error or f"pose check: {type(e).__name__}: {e}"
        compute = time.perf_counter() - t_wall
        res = CycleResult(
            now=now, state=decision.state.state, reason=decision.reason.value if hasattr(decision.reason, "value") else str(decision.reason),
            command=command, tracks=tracks, separation_m=decision.separation_m,
            protective_distance_m=decision.protective_distance_m, warning_distance_m=decision.warning_distance_m,
            speed_scale=decision.speed_scale, latency_s=latency, pose_error_m=pose_error, compute_s=compute,
            command_s=command_s, reconfigure_s=reconfigure_s,
            events=tuple(events), outputs=tuple(outputs), frames=tuple(frames) if self.keep_frames else (),
            joints=joints, terms=dict(decision.terms), reset_requested=reset)
        return res

    def _decide(self, now, tracks, links, joints, pose_error, latency, error, reset, overrun, unseen=()):
        from safetyd.supervisor import SupervisorInputs

        inp = SupervisorInputs(
            now=now, tracks=tracks, links=tuple(links), camera_health=dict(self.camera_health),
            camera_last_stamp=dict(self.camera_last_stamp), joints=joints, pose_error_m=pose_error,
            latency_s=latency, cycle_overrun=overrun, reset_requested=reset, internal_error=error,
            unseen=tuple(unseen), pose_checks_since=self._pose_checks_since)
        return self.supervisor.step(self.sup_state, inp)

    # ------------------------------------------------------------------
    def _perceive(self, frames: list[Frame], links) -> list[PerceptionOutput]:
        if self.use_detections:
            assert isinstance(self.hw, DetectionSource)
            # outputs of a camera the configuration does not name (a reload renamed or removed it) are not inputs
            return [o for o in self.hw.read_perception() if o.health.camera in self.camera_by_name]
        return self._perception_pool.process(self.perception, frames, links)

    def _check_pose(self, frames: list[Frame]) -> float | None:
        """Distance (m) between the tool position from the encoders and from
        the mark seen by the cameras, or None when no estimate this cycle
        (no frames: the ``detections`` fidelity has none)."""
        if not frames:
            return None
        # every pose_check_every-th set of frames (3: 5 checks a second at 15 fps; PoseCheck reports
        # the smallest of its last 3, so a biased encoder faults within ~0.6 s)
        self._frame_sets += 1
        if (self._frame_sets - 1) % self.pose_check_every:
            return None
        if self._pose_check is None:
            from safetyd.pose_check import PoseCheck
            self._pose_check = PoseCheck(self.cameras, self.arm)
        self._pose_check.agree_m = self.cfg.health.max_pose_error_m    # (a reload may change it)
        return self._pose_check.error_m(frames, self._joint_history)

    def _reorient_servo(self):
        if self._reorient is None:
            from safetyd.servo.reorient import ReorientServo
            self._reorient = ReorientServo(self.cameras, self.arm)
        return self._reorient

    def log_start(self, detail: str) -> Event:
        """The event that opens a run in the log (``safetyd run``): the daemon's
        clock starts again near 0 on every run, so ``detail`` says which run
        this is (wall-clock time, process, configuration).  Written and
        flushed like every event; raises if the log cannot be written."""
        st = self.sup_state.state.name
        ev = Event(self.clock.now(), "start", st, st, Reason.STARTUP.value, detail=detail)
        self.log.write(ev)
        return ev

    def shutdown(self, reason: Reason = Reason.SHUTDOWN, detail: str | None = None) -> Event:
        """Protective stop, logged and flushed, then the command (SIGTERM path).
        detail: why the run ends, when not a stop signal.  Returns the event
        written (the log's last line)."""
        now = self.clock.now()
        st = self.sup_state.state.name
        ev = Event(now, "transition", st, State.STOP.name, reason.value, detail=detail or "")
        try:
            self.log.write(ev)
        except Exception:
            # an unloggable stop is still a stop: hold the arm, then fail loudly (as in step)
            self.hw.send(Command.hold(now))
            self.close()
            raise
        self.hw.send(Command.hold(now))
        self.close()
        return ev

    def close(self) -> None:
        """Stop the perception workers (threads or processes), if any."""
        self._perception_pool.close()
