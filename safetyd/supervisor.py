"""The supervisor: one pure step from (state, inputs) to (next state, command, events).

States (SPEC section 3) are ``safetyd.types.State``, ordered by severity so
that "strictest wins" is a comparison.  Each cycle:

1. ``health.assess``: faults (latch FAULT) and blind perception (STOP).
2. ``proximity.compute``: FCL distance for every link-person pair.
3. ``ssm.evaluate``: S_p, the warning distance and the largest safe speed scale
   per pair; ``zones.hits``: people in the fixed zones.
4. Two demanded levels: the *entry* level (thresholds as configured) and the
   *held* level (thresholds grown by ``restart.hysteresis_m``).  A stricter
   entry level is taken at once; a milder one only once the held level has
   been below the current state for ``restart.release_dwell_s``, and out of a
   STOP under ``restart.after_stop: manual`` only with a reset.  FAULT is left
   only through a reset with healthy inputs and nobody within protective
   distance (plus hysteresis); a reset leads to RUN or SLOW.
5. The command: HOLD in STARTUP, STOP and FAULT; otherwise the task at the SSM
   speed scale (capped by warning zones), or in REORIENT the turn toward the
   nearest confirmed person, capped by interaction.max_joint_speed_dps and by
   the SSM scale computed for a worst-case approach speed.

The object holds only configuration; everything the machine remembers is in
``SupervisorState`` (Drake style), and time comes in with the inputs.  ``step``
never raises: an exception inside becomes FAULT / internal_error with a HOLD.
See docs/supervisor.md.
"""

from __future__ import annotations

import math
import traceback
from dataclasses import dataclass

import numpy as np

from safetyd import health, proximity, ssm, zones
from safetyd.config import ZoneConfig
from safetyd.health import HealthMemory, HealthVerdict
from safetyd.types import (CameraHealth, Command, CommandMode, Event, JointState, LinkState, PairDistance, Reason,
                           State, Track, TrackStatus)

_MOVING = (State.RUN, State.SLOW, State.REORIENT)
_MIN_REACH_M = 0.1
_TIME_EPS_S = 1e-9      # float slack on the dwell comparison (cycle times are sums of floats)


@dataclass(frozen=True)
class SupervisorInputs:
    """Everything one cycle looks at.

    links: the arm's capsules in the base frame with end-point velocities at
        the nominal (scale 1) task speed.
    camera_health: newest perception report per configured camera (None: never seen).
    camera_last_stamp: capture stamp of the newest frame per camera (None: never seen).
    pose_error_m: |encoder pose - visual pose| of the end effector (m), None
        when there is no visual estimate this cycle.
    unseen: stand-in people where an undetected person could be
        (``safetyd.unseen_space``; negative ids): the SSM acts on them, with
        reason ``unseen_space``; zones and REORIENT look at real tracks only.
    latency_s: measured pipeline latency (frame capture to now), added to T_r.
    pose_checks_since: when the pose cross-check got its first frames (None:
        it never did, e.g. the ``detections`` fidelity): from then on, no
        estimate at all for ``health.max_pose_check_age_s`` leaves the
        encoders unverified, as an estimate that old does.
    """

    now: float
    tracks: tuple[Track, ...]
    links: tuple[LinkState, ...]
    camera_health: dict[str, CameraHealth | None]
    camera_last_stamp: dict[str, float | None]
    joints: JointState | None
    pose_error_m: float | None
    latency_s: float
    cycle_overrun: bool
    reset_requested: bool
    internal_error: str | None = None
    unseen: tuple[Track, ...] = ()
    pose_checks_since: float | None = None


@dataclass(frozen=True)
class SupervisorState:
    """Everything the machine remembers between cycles.

    since: time the current state was entered.
    release_since: time since which the held level has been below the current
        state (the dwell timer), None while it is not.
    needs_reset: a STOP was caused by a person (not by blind perception) under
        ``after_stop: manual``: leaving it needs a reset.
    fault, fault_detail: the latched fault.
    fault_logged: the fault reasons already logged while this fault is latched.
    """

    state: State
    since: float
    reason: Reason
    last_now: float | None = None
    release_since: float | None = None
    needs_reset: bool = False
    fault: Reason | None = None
    fault_detail: str = ""
    health: HealthMemory = HealthMemory()
    fault_logged: tuple[Reason, ...] = ()


@dataclass(frozen=True)
class Decision:
    """One cycle's outcome.

    separation_m, protective_distance_m, warning_distance_m: of the binding
        pair (the one allowing the least speed), S_p at the commanded scale.
    min_separation_m: smallest separation over all pairs (inf: nobody).
    terms: the binding pair's S_p terms (see ssm.terms) plus person and link.
    """

    state: SupervisorState
    command: Command
    events: tuple[Event, ...]
    separation_m: float
    protective_distance_m: float
    warning_distance_m: float
    speed_scale: float
    reason: Reason
    pairs: tuple[PairDistance, ...]
    terms: dict
    min_separation_m: float = math.inf
    detail: str = ""


@dataclass(frozen=True)
class _Level:
    """A demanded level with its cause."""

    state: State
    reason: Reason
    person: int | None = None
    link: str | None = None
    detail: str = ""


@dataclass(frozen=True)
class _World:
    """Everything computed from one cycle's inputs before the state machine runs."""

    verdict: HealthVerdict
    prox: proximity.ProximityResult | None
    task: ssm.SsmResult | None          # v_r from the task's nominal speed (or worst case)
    worst: ssm.SsmResult | None         # v_r = max TCP speed (REORIENT turn)
    entry: _Level
    held: _Level
    stop_by_person: bool                # a STOP condition other than blindness (entry thresholds)
    s_task: float                       # allowed scale for the task (SSM and zone caps)
    s_turn: float                       # allowed scale for the REORIENT turn
    target: Track | None                # REORIENT: the nearest confirmed person in range
    reach: float                        # largest distance of a link surface point from the base origin (m)
    T_r: float                          # reaction time incl. measured latency (s)


class Supervisor:
    """Frozen: holds the configuration only.  ``step`` is a pure function."""

    __slots__ = ("cfg", "arm", "params", "_frozen")

    def __init__(self, cfg: ZoneConfig, arm=None):
        if arm is None:
            from safetyd.arm_model import ArmModel
            arm = ArmModel.load(cfg.robot.model)
        self.cfg = cfg
        self.arm = arm
        self.params = ssm.SsmParams.from_config(cfg)
        self._frozen = True

    def __setattr__(self, name, value):
        if getattr(self, "_frozen", False):
            raise AttributeError("Supervisor is immutable; its state lives in SupervisorState")
        object.__setattr__(self, name, value)

    def initial_state(self, now: float) -> SupervisorState:
        return SupervisorState(State.STARTUP, now, Reason.STARTUP)

    # ------------------------------------------------------------------
    def step(self, st: SupervisorState, inp: SupervisorInputs) -> Decision:
        """The next state, the command and the events of one cycle.  Never raises."""
        try:
            return self._step(st, inp)
        except Exception as exc:  # noqa: BLE001 - the run loop must never raise
            return _internal_fault(st, inp, exc)

    # ------------------------------------------------------------------
    def _step(self, st: SupervisorState, inp: SupervisorInputs) -> Decision:
        cfg = self.cfg
        now = inp.now
        verdict = health.assess(cfg, inp, st.health, st.last_now, self.arm)
        world = self._world(verdict, inp)
        events: list[Event] = []
        cur = st.state
        nxt, reason, detail = cur, st.reason, ""
        release_since, needs_reset = st.release_since, st.needs_reset
        fault, fault_detail, fault_logged = st.fault, st.fault_detail, st.fault_logged
        manual = cfg.restart.after_stop == "manual"
        dwell = cfg.restart.release_dwell_s
        first = verdict.first
        def ev(kind: str, to: State, why: Reason, lvl: _Level | None = None, text: str = "") -> None:
            lv = lvl or world.entry
            terms = self._terms(world, to) if lvl is not None else {}
            events.append(Event(now, kind, cur.name, to.name, why.value, terms,
                                lv.person if lvl is not None else None, lv.link if lvl is not None else None,
                                text or (lv.detail if lvl is not None else "")))

        latching = [f for f in verdict.faults if cur != State.STARTUP or f.reason not in health.STARTUP_TOLERATED]
        if cur == State.STARTUP and first is not None and not latching:
            # still coming up: stale/absent cameras or encoder only hold the arm (and restart the settle)
            detail = "; ".join(f.detail for f in verdict.faults)
            release_since = None
            if inp.reset_requested:
                ev("reset", cur, Reason.RESET_REFUSED, text="starting up: " + detail)
        elif first is not None:
            # ---- FAULT: latch ----
            if cur != State.FAULT:
                # the reason is the first fault that latches here (in STARTUP a stale camera that sorts
                # before it does not); the event's text lists them all, so all count as logged
                cause = latching[0]
                nxt, reason, fault, fault_detail = State.FAULT, cause.reason, cause.reason, cause.detail
                fault_logged = tuple(dict.fromkeys(f.reason for f in verdict.faults))
                ev("fault", nxt, reason, text="; ".join(f.detail for f in verdict.faults))
            else:
                # every other fault while latched is logged once per reason, not once per cycle
                # (its detail, e.g. how long a camera has been frozen, changes every cycle)
                for f in verdict.faults:
                    if f.reason != st.fault and f.reason not in fault_logged:
                        ev("fault", cur, f.reason, text=f.detail)
                        fault_detail = f"{f.reason.value}: {f.detail}"
                        fault_logged += (f.reason,)
                if inp.reset_requested:
                    ev("reset", cur, Reason.RESET_REFUSED, text="inputs unhealthy: " + first.detail)
            release_since, needs_reset = None, False
            detail = first.detail
        elif cur == State.FAULT:
            detail = st.fault_detail
            if inp.reset_requested:
                if world.held.state < State.STOP:
                    nxt = State.RUN if world.held.state == State.RUN else State.SLOW
                    reason = Reason.RESET
                    fault, fault_detail, fault_logged = None, "", ()
                    ev("reset", nxt, Reason.RESET, world.held, f"fault {st.fault.value if st.fault else ''} reset")
                else:
                    ev("reset", cur, Reason.RESET_REFUSED, world.held,
                       f"{world.held.reason.value}: within protective distance (+ hysteresis) or blind")
        elif cur == State.STARTUP:
            # Leaving STARTUP needs every input healthy for health.startup_settle_s: the first ready
            # frame of a camera may not show yet a person standing next to the arm (the tracker has not
            # integrated a single detection), and "no track" is not "nobody there".
            settle = cfg.health.startup_settle_s
            if verdict.all_ready:
                release_since = st.release_since if st.release_since is not None else now
                if now - release_since >= settle:
                    nxt, reason = world.held.state, world.held.reason
                    needs_reset = manual and nxt == State.STOP and world.stop_by_person
                    ev("transition", nxt, reason, world.held)
                    release_since = None
                else:
                    detail = f"cameras ready: settling {now - release_since:.2f} of {settle} s"
                    if inp.reset_requested:
                        ev("reset", cur, Reason.RESET_REFUSED, text=detail)
            else:
                release_since = None
                detail = "waiting for cameras: ready " + ", ".join(verdict.ready_cameras)
                if inp.reset_requested:
                    ev("reset", cur, Reason.RESET_REFUSED, text=detail)
        else:
            entry, held = world.entry, world.held
            if entry.state >= cur:
                nxt, reason, release_since = entry.state, entry.reason, None
                if nxt == State.STOP and manual and world.stop_by_person:
                    needs_reset = True
                if nxt != cur:
                    ev("transition", nxt, reason, entry)
                if inp.reset_requested:
                    ev("reset", cur, Reason.RESET_REFUSED, entry,
                       "nothing to reset" if cur in _MOVING else f"{entry.reason.value} still present")
            elif held.state >= cur:
                # inside the hysteresis band: stay
                release_since = None
                if held.state == cur:
                    reason = held.reason
                if inp.reset_requested:
                    ev("reset", cur, Reason.RESET_REFUSED, held, "inside the release hysteresis band")
            else:
                release_since = st.release_since if st.release_since is not None else now
                # the dwell guards leaving SLOW and STOP; REORIENT is left as soon as its target is
                # out of range + hysteresis (its SSM limits hold in whatever comes next)
                dwelt = cur == State.REORIENT or now - release_since >= dwell - _TIME_EPS_S
                if not dwelt:
                    detail = f"releasing: {now - release_since:.2f} of {dwell} s"
                    if inp.reset_requested:
                        ev("reset", cur, Reason.RESET_REFUSED, held, detail)
                elif cur == State.STOP and needs_reset:
                    if inp.reset_requested:
                        nxt = State.RUN if held.state == State.RUN else State.SLOW
                        reason = Reason.RESET
                        ev("reset", nxt, Reason.RESET, held, "protective stop reset")
                    else:
                        detail = "waiting for reset (restart.after_stop: manual)"
                else:
                    nxt, reason = held.state, held.reason
                    ev("transition", nxt, reason, held)
                    if inp.reset_requested:
                        ev("reset", nxt, Reason.RESET_REFUSED, held, "after_stop: auto, nothing to reset")
            if nxt != cur:
                release_since = None
            if nxt != State.STOP:
                needs_reset = False

        since = st.since if nxt == cur else now
        new_st = SupervisorState(nxt, since, reason, now, release_since, needs_reset, fault, fault_detail,
                                 verdict.memory, fault_logged)
        return self._decide(new_st, world, tuple(events), detail)

    # ------------------------------------------------------------------
    def _world(self, verdict: HealthVerdict, inp: SupervisorInputs) -> _World:
        cfg, p = self.cfg, self.params
        h = cfg.restart.hysteresis_m
        inputs_ok = not any(f.reason == Reason.INVALID_INPUT or f.reason == Reason.INTERNAL_ERROR
                            for f in verdict.faults)
        tracks = tuple(inp.tracks) if inputs_ok else ()
        people = tracks + tuple(inp.unseen) if inputs_ok else ()       # the SSM also answers for unseen space
        prox = task = worst = None
        if inputs_ok and people and inp.links:
            prox = proximity.compute(inp.links, people)
            unknown_plan = inp.joints is None or inp.joints.nominal_velocities is None
            task, worst = ssm.evaluate_both(p, prox, people, inp.latency_s, unknown_plan, cfg.interaction.enabled)
        hits_in, hits_out = zones.hits_with_release(cfg.zones, tracks, h)
        caps = [z.speed_scale for z in hits_in if z.kind == "warning"]
        s_task = min([1.0] + caps + ([float(task.s.min())] if task is not None and len(task.s) else []))
        s_turn = min([1.0] + caps + ([float(worst.s.min())] if worst is not None and len(worst.s) else []))
        target = self._reorient_target(tracks, margin=0.0)
        capping = tuple(z for z in hits_in if z.kind == "warning")
        entry, stop_by_person = self._level(verdict, prox, task, hits_in, tracks, s_turn, 0.0, capping)
        held, _ = self._level(verdict, prox, task, hits_out, tracks, s_turn, h, capping)
        if entry.state == State.REORIENT or held.state == State.REORIENT:
            target = target or self._reorient_target(tracks, margin=h)
        reach = _MIN_REACH_M
        if inputs_ok and inp.links:
            E = np.array([(l.a, l.b) for l in inp.links], dtype=float)                  # (L, 2, 3)
            r = np.array([l.radius for l in inp.links], dtype=float)
            reach = max(reach, float((np.sqrt(np.einsum("lij,lij->li", E, E)).max(axis=1) + r).max()))
        T_r = p.reaction_time_s + (float(inp.latency_s) if inputs_ok else 0.0)
        return _World(verdict, prox, task, worst, entry, held, stop_by_person, s_task, s_turn, target, reach, T_r)

    def _level(self, verdict, prox, task, hits, tracks, s_turn, margin, capping=()) -> tuple[_Level, bool]:
        """The strictest level demanded by this cycle's inputs, thresholds grown by margin; capping:
        the warning zones someone is in now (their caps are what the commanded scale takes)."""
        person_stop: _Level | None = None
        for z in hits:
            if z.kind == "protective":
                person_stop = _Level(State.STOP, Reason.PROTECTIVE_ZONE, z.track_id, None, f"zone {z.zone}")
                break
        if person_stop is None and task is not None and len(task.S):
            # S <= S_p(0) + margin, or no usable speed
            close = (task.S <= task.K + margin) | (task.s < ssm.MIN_SPEED_SCALE)
            if close.any():
                k = int(np.argmin(np.where(close, task.S - task.K, np.inf)))
                why = Reason.PROTECTIVE_DISTANCE if task.S[k] <= task.K[k] + margin else Reason.NO_SAFE_SPEED
                person_stop = self._pair_level(State.STOP, why, prox, k)
        if verdict.blind:
            return _Level(State.STOP, Reason.BLIND, detail="ready: " + ", ".join(verdict.ready_cameras)), \
                person_stop is not None
        if verdict.pose_unverified_s is not None:
            return _Level(State.STOP, Reason.POSE_UNVERIFIED,
                          detail=f"no pose estimate for {verdict.pose_unverified_s:.2f} s"), person_stop is not None
        if person_stop is not None:
            return person_stop, person_stop.reason != Reason.UNSEEN_SPACE
        ic = self.cfg.interaction
        if ic.enabled and s_turn >= ssm.MIN_SPEED_SCALE:
            t = self._reorient_target(tracks, margin)
            if t is not None:
                return _Level(State.REORIENT, Reason.INTERACTION, t.id), False
        binding = min(capping, key=lambda z: z.speed_scale, default=None)
        if task is not None and len(task.S):
            near = task.S <= task.W + margin
            # the reason is the binding limit: a warning zone someone is in whose cap is below the SSM's
            # scale slows the arm more than the warning distance does (SLOW's SSM scale may be 1); a zone
            # held only by the release margin caps nothing
            if near.any() and not (binding is not None and binding.speed_scale < float(task.s.min())):
                k = int(np.argmin(np.where(near, task.S - task.W, np.inf)))
                return self._pair_level(State.SLOW, Reason.WARNING_DISTANCE, prox, k), False
        zone = binding if binding is not None else next((z for z in hits if z.kind == "warning"), None)
        if zone is not None:
            return _Level(State.SLOW, Reason.WARNING_ZONE, zone.track_id, None, f"zone {zone.zone}"), False
        return _Level(State.RUN, Reason.CLEAR), False

    def _pair_level(self, state: State, why: Reason, prox, k: int) -> _Level:
        tid = prox.track_ids[prox.track_index[k]]
        if tid < 0:         # a stand-in for unseen space, not a person: it releases by itself once seen
            xy = prox.point_on_person[k]
            return _Level(state, Reason.UNSEEN_SPACE, None, prox.link_names[prox.link_index[k]],
                          f"no ready camera sees the floor at ({xy[0]:.2f}, {xy[1]:.2f}) m ({why.value})")
        return _Level(state, why, tid, prox.link_names[prox.link_index[k]])

    def _reorient_target(self, tracks, margin: float) -> Track | None:
        """The nearest confirmed person within interaction.range_m (+ margin) of the base axis."""
        best, best_r = None, self.cfg.interaction.range_m + margin
        for t in tracks:
            if t.status == TrackStatus.CONFIRMED:
                r = math.hypot(float(t.xy[0]), float(t.xy[1]))
                if r <= best_r:
                    best, best_r = t, r
        return best

    # ------------------------------------------------------------------
    def _binding(self, res: ssm.SsmResult | None) -> int | None:
        """Index of the pair allowing the least speed (ties: closest to its warning distance)."""
        if res is None or len(res.s) == 0:
            return None
        return int(np.lexsort((res.S - res.W, res.s))[0])

    def _terms(self, world: _World, to: State) -> dict:
        """S_p terms of the binding pair at the scale commanded in state ``to``."""
        res = world.task
        k = self._binding(res)
        if k is None:
            return {}
        s = world.s_task if to in _MOVING else 0.0
        t = res.terms(self.params, k, s)
        t.update(W=float(res.W[k]), S_p_full=float(res.S_p1[k]), person=int(world.prox.track_ids[world.prox.track_index[k]]),
                 link=world.prox.link_names[world.prox.link_index[k]])
        return t

    def _decide(self, st: SupervisorState, world: _World, events: tuple[Event, ...], detail: str) -> Decision:
        now = st.last_now
        p = self.params
        # the turn needs its own worst-case SSM pass (computed only with interaction enabled): without it
        # (a reload that turned interaction off while in REORIENT) s_turn would default to full speed
        if st.state == State.REORIENT and world.target is not None and world.worst is not None:
            s = world.s_turn
            reach = world.reach
            cap = math.radians(self.cfg.interaction.max_joint_speed_dps)
            # a base-yaw turn at w moves no link point faster than w * reach
            w_max = min(cap, s * p.max_tcp_speed_mps / reach)
            az = math.atan2(float(world.target.xy[1]), float(world.target.xy[0]))
            cmd = Command(now, CommandMode.REORIENT, s, reorient_azimuth=az, max_joint_speed=w_max)
            res = world.worst
        elif st.state in (State.RUN, State.SLOW):     # (REORIENT with no target to turn to: task paused, held)
            s = world.s_task
            cmd = Command(now, CommandMode.MOVE, s)
            res = world.task
        else:
            s = 0.0
            cmd = Command.hold(now)
            res = world.task
            if st.state == State.REORIENT:
                detail = detail or ("target lost inside the stop hysteresis band: task paused, held"
                                    if world.target is None else "no turn allowed (interaction disabled): held")
        k = self._binding(res)
        if k is None:
            T_r = world.T_r
            sep, min_sep = math.inf, math.inf
            S_p = float(ssm.protective_distance(p, s, p.human_speed_mps, p.max_tcp_speed_mps, T_r, 0.0))
            W = float(ssm.protective_distance(p, 1.0, p.human_speed_mps, p.max_tcp_speed_mps, T_r, 0.0)) + p.warning_margin_m
            terms: dict = {}
        else:
            sep, min_sep = float(res.S[k]), float(res.S.min())
            S_p = float(ssm.protective_distance(p, s, res.v_h[k], res.v_r1[k], res.T_r, res.Z_d[k]))
            W = float(res.W[k])
            terms = res.terms(p, k, s)
            terms.update(W=W, S_p_full=float(res.S_p1[k]), person=int(world.prox.track_ids[world.prox.track_index[k]]),
                         link=world.prox.link_names[world.prox.link_index[k]])
        pairs = world.prox.pairs() if world.prox is not None else ()
        return Decision(st, cmd, events, sep, S_p, W, s, st.reason, pairs, terms, min_sep, detail)


def _internal_fault(st, inp, exc: BaseException) -> Decision:
    """FAULT / internal_error with a HOLD, built so that it cannot itself fail."""
    try:
        now = float(inp.now)
        if not math.isfinite(now):
            raise ValueError
    except Exception:  # noqa: BLE001
        now = float(getattr(st, "last_now", None) or 0.0)
    detail = f"{type(exc).__name__}: {exc}"
    try:
        tb = traceback.format_exception(type(exc), exc, exc.__traceback__)
        detail += " | " + tb[-2].strip().replace("\n", " ") if len(tb) >= 2 else ""
    except Exception:  # noqa: BLE001
        pass
    prev = getattr(st, "state", State.FAULT)
    prev_name = prev.name if isinstance(prev, State) else str(prev)
    memory = getattr(st, "health", HealthMemory())
    if not isinstance(memory, HealthMemory):
        memory = HealthMemory()
    new_st = SupervisorState(State.FAULT, now, Reason.INTERNAL_ERROR, now, None, False, Reason.INTERNAL_ERROR,
                             detail, memory)
    ev = Event(now, "fault", prev_name, State.FAULT.name, Reason.INTERNAL_ERROR.value, {}, None, None, detail)
    return Decision(new_st, Command.hold(now), (ev,), math.nan, math.nan, math.nan, 0.0, Reason.INTERNAL_ERROR,
                    (), {}, math.nan, detail)
