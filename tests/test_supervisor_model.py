"""Model checks of the supervisor: an exhaustive exploration over an input abstraction, and a
hypothesis state machine driving the real implementation with random concrete inputs.

Invariants (issue 10):
  I1 never RUN, SLOW or REORIENT while a required input is unhealthy (stale/frozen camera, blind);
  I2 FAULT is left only through a reset with healthy inputs (and nobody within protective distance);
  I3 the commanded speed never exceeds what SSM allows (HOLD = 0 in STARTUP, STOP, FAULT);
  I4 leaving STOP needs the release condition held for the dwell;
  I5 REORIENT only outside protective distance (and only with interaction enabled);
  I6 nobody within protective distance while moving; RUN only with nobody within warning distance.
"""

from __future__ import annotations

import itertools
import math
from collections import deque

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from helpers_supervisor import LINK_R, PERSON_R, cfg_from, person, pole_link
from safetyd.arm_model import ArmModel
from safetyd.supervisor import Supervisor, SupervisorInputs
from safetyd.types import CameraHealth, CommandMode, JointState, State, TrackStatus

ARM = ArmModel.load("pa10")
MOVING = (State.RUN, State.SLOW, State.REORIENT)
HELD = (State.STARTUP, State.STOP, State.FAULT)
CAMS = ("left", "right")


# --------------------------------------------------------------------- independent SSM reference
def allowed_scale(S: float, v_h: float, v_r1: float, T_r: float, Z_d: float, cfg) -> float:
    """Largest s in [0, 1] with S_p(s) <= S, by numpy's polynomial roots (not the module's formula)."""
    r = cfg.robot
    K = v_h * T_r + cfg.ssm.intrusion_distance_m + Z_d + r.position_uncertainty_m
    if S <= K:
        return 0.0
    coeffs = [r.stopping_distance_m, v_h * r.stopping_time_s + v_r1 * T_r, K - S]
    roots = [x.real for x in np.roots(np.trim_zeros(coeffs, "f")) if abs(x.imag) < 1e-12 and x.real >= 0] \
        if any(coeffs[:2]) else [math.inf]
    return min(1.0, max(roots) if roots else 1.0)


def stopped_distance(v_h: float, T_r: float, Z_d: float, cfg) -> float:
    return v_h * T_r + cfg.ssm.intrusion_distance_m + Z_d + cfg.robot.position_uncertainty_m


# --------------------------------------------------------------------- exhaustive check
Z_D = 0.05


def bands(cfg):
    """Separation bands -> S (None: nobody).  Pole at rest, v_h 1.6, latency 0."""
    K = stopped_distance(1.6, cfg.robot.reaction_time_s, Z_D, cfg)
    S_p1 = K + 1.6 * cfg.robot.stopping_time_s + cfg.robot.stopping_distance_m
    W = S_p1 + cfg.ssm.warning_margin_m
    h = cfg.restart.hysteresis_m
    far = cfg.interaction.range_m + h + 0.2 - LINK_R - PERSON_R
    return {"none": None, "far": far, "clear": W + h + 0.1, "warning_band": W + h / 2, "warning": (K + W) / 2,
            "protective_band": K + h / 2, "protective": K - 0.1}, K, W


CAM_STATUS = ("healthy", "stale", "frozen", "rebuilding")


def camera_inputs(status: str, name: str, now: float, seq: int):
    """(CameraHealth, newest frame stamp, next seq) for an abstract camera status."""
    if status == "healthy":
        return CameraHealth(name, now, seq + 1, True), now, seq + 1
    if status == "rebuilding":
        return CameraHealth(name, now, seq + 1, False, rebuilding=True), now, seq + 1
    if status == "stale":
        return CameraHealth(name, now - 0.5, seq, True), now - 0.5, seq
    return CameraHealth(name, now, seq, True, frozen=True), now, seq          # frozen


def explore(interaction: bool, after_stop: str):
    cfg = cfg_from(zones=[], interaction={"enabled": interaction}, restart={"after_stop": after_stop})
    sup = Supervisor(cfg, ARM)
    band_S, K, W = bands(cfg)
    dwell, h = cfg.restart.release_dwell_s, cfg.restart.hysteresis_m
    q = np.zeros(ARM.n)
    # both cameras are configured alike, so a camera pair is explored as an unordered combination
    # (left stale / right healthy stands for its mirror image too): 10 combinations, not 16
    cam_pairs = list(itertools.combinations_with_replacement(CAM_STATUS, 2))
    symbols = [(b, c1, c2, reset, elapsed) for b in band_S for c1, c2 in cam_pairs
               for reset in (False, True) for elapsed in (False, True)]
    band_tracks = {b: () if S is None else (person(S + LINK_R + PERSON_R, z_d=Z_D),) for b, S in band_S.items()}

    def key(node):
        st, now, seqs, clear_since = node
        rel = None if st.release_since is None else (now - st.release_since >= dwell)
        mon = None if clear_since is None else (now - clear_since >= dwell)
        mem = tuple(now - m.seq_changed_at > cfg.health.freeze_s for _, m in st.health.cameras)
        return (st.state, st.reason, st.needs_reset, st.fault, rel, mon, mem, st.fault_logged)

    start = (sup.initial_state(0.0), 0.0, (0, 0), None)
    seen = {key(start)}
    queue = deque([start])
    transitions = 0
    while queue:
        node = queue.popleft()
        st0, now0, seqs, clear_since = node
        for band, c_left, c_right, reset, elapsed in symbols:
            now = now0 + (dwell + 0.01 if elapsed else 0.01)
            ch, stamps, nseq = {}, {}, []
            for name, status, seq in zip(CAMS, (c_left, c_right), seqs):
                ch[name], stamps[name], s = camera_inputs(status, name, now, seq)
                nseq.append(s)
            S = band_S[band]
            tracks = band_tracks[band]
            inp = SupervisorInputs(now, tracks, (pole_link(),), ch, stamps, JointState(now, q, q, q),
                                   None, 0.0, False, reset)
            d = sup.step(st0, inp)
            transitions += 1
            unhealthy = any(s in ("stale", "frozen") for s in (c_left, c_right))
            blind = all(s != "healthy" for s in (c_left, c_right))
            release_ok = not unhealthy and not blind and (S is None or S > K + h)
            new_clear = (clear_since if clear_since is not None else now) if release_ok else None
            check_invariants(cfg, st0.state, d, S, K, W, unhealthy or blind, reset, clear_since, now, interaction,
                             v_r1_task=0.0, v_h=1.6, T_r=cfg.robot.reaction_time_s, Z_d=Z_D,
                             context=(band, c_left, c_right, reset, elapsed))
            nxt = (d.state, now, tuple(nseq), new_clear)
            k = key(nxt)
            if k not in seen:
                seen.add(k)
                queue.append(nxt)
    return len(seen), transitions, len(symbols)


def check_invariants(cfg, prev: State, d, S, K, W, unhealthy: bool, reset: bool, clear_since, now, interaction,
                     *, v_r1_task, v_h, T_r, Z_d, context=()):
    nxt = d.state.state
    dwell = cfg.restart.release_dwell_s
    msg = f"{prev.name} -> {nxt.name} on {context}"
    # I1
    if unhealthy:
        assert nxt not in MOVING, msg
    # I2
    if prev == State.FAULT and nxt != State.FAULT:
        assert reset and not unhealthy and (S is None or S > K), msg
    # I3
    if nxt in HELD:
        assert d.command.mode == CommandMode.HOLD and d.command.speed_scale == 0.0, msg
    else:
        assert 0.0 < d.command.speed_scale <= 1.0, msg
        if S is not None:
            worst = nxt == State.REORIENT
            s_ok = allowed_scale(S, v_h, cfg.robot.max_tcp_speed_mps if worst else v_r1_task, T_r, Z_d, cfg)
            assert d.command.speed_scale <= s_ok + 1e-9, msg
    # I4
    if prev == State.STOP and nxt in MOVING:
        assert clear_since is not None and now - clear_since >= dwell - 1e-9, msg
    # I5
    if nxt == State.REORIENT:
        assert interaction and S is not None and S > K, msg
        assert d.command.mode == CommandMode.REORIENT
        assert d.command.max_joint_speed <= math.radians(cfg.interaction.max_joint_speed_dps) + 1e-12
    # I6
    if nxt in MOVING and S is not None:
        assert S > K, msg
    if nxt == State.RUN:
        assert S is None or S > W, msg


def test_exhaustive_exploration_of_the_abstraction_keeps_every_invariant():
    total_states = total_transitions = 0
    for interaction, after_stop in itertools.product((False, True), ("auto", "manual")):
        n_states, n_trans, n_symbols = explore(interaction, after_stop)
        print(f"interaction={'on' if interaction else 'off'} after_stop={after_stop}: "
              f"{n_states} abstract states, {n_trans} transitions ({n_symbols} input symbols)")
        assert n_states >= 10
        total_states += n_states
        total_transitions += n_trans
    print(f"exhaustive check: {total_states} states, {total_transitions} transitions explored")


# --------------------------------------------------------------------- hypothesis state machine
class SupervisorMachine(RuleBasedStateMachine):
    """Random concrete inputs (people anywhere, moving arm, camera trouble, resets, time jumps)."""

    @initialize(interaction=st.booleans(), manual=st.booleans())
    def setup(self, interaction, manual):
        self.cfg = cfg_from(zones=[], interaction={"enabled": interaction},
                            restart={"after_stop": "manual" if manual else "auto"})
        self.sup = Supervisor(self.cfg, ARM)
        self.now = 0.0
        self.st = self.sup.initial_state(0.0)
        self.people = []                    # (range m, azimuth rad, speed toward arm m/s, confirmed)
        self.v_link = np.zeros(3)
        self.cam = {c: "healthy" for c in CAMS}
        self.seq = {c: 0 for c in CAMS}
        self.latency = 0.0
        self.clear_since = None
        self.last = None

    @rule(r=st.floats(0.2, 4.0), az=st.floats(-math.pi, math.pi), v=st.floats(0.0, 2.5), confirmed=st.booleans())
    def person_appears(self, r, az, v, confirmed):
        if len(self.people) < 3:
            self.people.append((r, az, v, confirmed))

    @rule(i=st.integers(0, 2), dr=st.floats(-1.5, 1.5))
    def person_moves(self, i, dr):
        if i < len(self.people):
            r, az, v, c = self.people[i]
            self.people[i] = (min(max(r + dr, 0.0), 5.0), az, v, c)

    @rule(i=st.integers(0, 2))
    def person_leaves(self, i):
        if i < len(self.people):
            self.people.pop(i)

    @rule(v=st.tuples(st.floats(-1, 1), st.floats(-1, 1)))
    def arm_velocity(self, v):
        self.v_link = np.array([v[0], v[1], 0.0])

    @rule(name=st.sampled_from(CAMS), status=st.sampled_from(("healthy", "healthy", "stale", "frozen", "rebuilding",
                                                              "dark")))
    def camera(self, name, status):
        self.cam[name] = status

    @rule(lat=st.floats(0.0, 0.15))
    def latency_changes(self, lat):
        self.latency = lat

    @rule(dt=st.sampled_from((0.01, 0.033, 0.1, 0.5, 1.2)), reset=st.booleans())
    def cycle(self, dt, reset):
        self.now += dt
        now = self.now
        ch, stamps = {}, {}
        for c in CAMS:
            s = self.cam[c]
            if s == "dark":
                ch[c], stamps[c] = CameraHealth(c, now, self.seq[c] + 1, False, dark=True), now
                self.seq[c] += 1
            else:
                ch[c], stamps[c], self.seq[c] = camera_inputs(s, c, now, self.seq[c])
        tracks = tuple(person(r * math.cos(az), r * math.sin(az), tid=i + 1, speed_toward_arm=v,
                              status=TrackStatus.CONFIRMED if conf else TrackStatus.TENTATIVE)
                       for i, (r, az, v, conf) in enumerate(self.people))
        link = pole_link()
        link = type(link)(link.name, link.a, link.b, link.radius, self.v_link, self.v_link.copy())
        q = np.zeros(ARM.n)
        inp = SupervisorInputs(now, tracks, (link,), ch, stamps, JointState(now, q, q, q), None, self.latency,
                               False, reset)
        prev = self.st.state
        d = self.sup.step(self.st, inp)
        self.st = d.state
        # independent reference: the pole is vertical on the base axis, people upright -> horizontal distances
        T_r = self.cfg.robot.reaction_time_s + self.latency
        unhealthy = any(s in ("stale", "frozen", "dark") for s in self.cam.values())
        blind = all(s != "healthy" for s in self.cam.values())
        s_task, s_turn = 1.0, 1.0
        for (r, az, v, _), t in zip(self.people, tracks):
            S = max(r - LINK_R - PERSON_R, 0.0) if r - LINK_R - PERSON_R - Z_D > 0 else 0.0
            u = np.array([math.cos(az), math.sin(az), 0.0])
            v_r1 = max(0.0, float(self.v_link @ u))
            v_h = max(1.6, v)
            K = stopped_distance(v_h, T_r, Z_D, self.cfg)
            W = K + v_h * self.cfg.robot.stopping_time_s + v_r1 * T_r + self.cfg.robot.stopping_distance_m \
                + self.cfg.ssm.warning_margin_m
            s_task = min(s_task, allowed_scale(S, v_h, v_r1, T_r, Z_D, self.cfg))
            s_turn = min(s_turn, allowed_scale(S, v_h, self.cfg.robot.max_tcp_speed_mps, T_r, Z_D, self.cfg))
            if S <= K:
                assert d.state.state in HELD, f"person {S:.3f} <= {K:.3f} while {d.state.state.name}"
            if d.state.state == State.RUN:
                assert S > W, f"RUN with a person at {S:.3f} <= W {W:.3f}"
        h = self.cfg.restart.hysteresis_m
        release_ok = not unhealthy and not blind and all(
            max(r - LINK_R - PERSON_R, 0.0) > stopped_distance(max(1.6, v), T_r, Z_D, self.cfg) + h
            for r, _, v, _ in self.people)
        clear_before = self.clear_since
        self.clear_since = (self.clear_since if self.clear_since is not None else now) if release_ok else None
        nxt = d.state.state
        if unhealthy or blind:
            assert nxt not in MOVING                                            # I1
        if prev == State.FAULT and nxt != State.FAULT:
            assert reset and not unhealthy                                      # I2
        if nxt in HELD:
            assert d.command.mode == CommandMode.HOLD and d.command.speed_scale == 0.0
        else:                                                                   # I3
            limit = s_turn if nxt == State.REORIENT else s_task
            assert d.command.speed_scale <= limit + 1e-9, (d.command.speed_scale, limit)
        if prev == State.STOP and nxt in MOVING:                                # I4
            assert clear_before is not None and now - clear_before >= self.cfg.restart.release_dwell_s - 1e-9
        if nxt == State.REORIENT:                                               # I5
            assert self.cfg.interaction.enabled
        self.last = d

    @invariant()
    def state_is_a_state(self):
        assert isinstance(self.st.state, State)


TestSupervisorMachine = SupervisorMachine.TestCase
TestSupervisorMachine.settings = settings(max_examples=60, stateful_step_count=40, deadline=None,
                                          suppress_health_check=[HealthCheck.too_slow], derandomize=True)
