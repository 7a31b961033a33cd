"""Arm control of the simulated cell: joint-space tasks and the daemon's
command interface.

Tasks are functions of their own phase s (seconds of task time), not of
the clock: the controller advances ``s`` by ``s_eff * dt`` where ``s_eff`` is
the effective speed scale, so scaling the speed slows the task along the
same path and scale 0 holds it.

Commands (``safetyd.types.Command``):
- MOVE at ``speed_scale``: ``s_eff`` ramps toward the scale at 1/T_s per
  second (full speed to rest in T_s = robot.stopping_time_s), the joints track
  the task at ``s_eff`` times its velocity.
- HOLD (protective stop): the same ramp toward 0, so the arm brakes along its
  path with deceleration ~ v / T_s, then holds.
- REORIENT: the task pauses (s_eff -> 0, the phase is kept) and joint 1 turns
  so that the tool's azimuth faces ``reorient_azimuth``, capped by
  ``max_joint_speed``, ``speed_scale`` x the joint's limit and the joint range;
  the other joints hold.  With ``joint1_velocity`` (the daemon's image-based
  turn) joint 1 runs at that velocity, within the same caps, instead.  Back
  in MOVE, the arm first rejoins the task's path (at up to half its joint
  speed limits, times the scale), then the task resumes.
- Dead-man: no command for longer than ``dead_man_s`` acts as HOLD.

Every joint velocity commanded is clipped to the URDF's limits and
rate-limited to the braking deceleration (x 1.25 headroom); sim.world moves
the joints by exactly these velocities (a kinematic arm), so the caps, the
braking and the dead-man are all here.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from safetyd.arm_model import ArmModel
from safetyd.geometry import wrap_angle
from safetyd.types import Command, CommandMode, FloatArray

HOME_DEG = (0.0, 30.0, 0.0, 60.0, 0.0, 45.0, 0.0)
SWEEP_AMPLITUDE_DEG = 90.0
SWEEP_PERIOD_S = 12.0
KP_TRACK = 5.0                 # 1/s, path tracking gain
REJOIN_EXIT_RAD = math.radians(0.5)
REJOIN_SPEED_FRACTION = 0.5
ACCEL_HEADROOM = 1.25


# --------------------------------------------------------------------------
# tasks: q(s) and dq/ds
# --------------------------------------------------------------------------
class Task:
    """A joint-space task: ``q(s)`` (n,) rad and ``qdot(s)`` = dq/ds (n,) rad/s.
    Subclasses give them as lists of floats (``q_values``, ``qdot_values``:
    the controller runs on floats, 240 times per simulated second)."""

    def q_values(self, s: float) -> list[float]: ...

    def qdot_values(self, s: float) -> list[float]: ...

    def q(self, s: float) -> FloatArray:
        return np.array(self.q_values(s))

    def qdot(self, s: float) -> FloatArray:
        return np.array(self.qdot_values(s))


class IdleTask(Task):
    def __init__(self, home_rad: FloatArray):
        self.home = np.asarray(home_rad, dtype=float)
        self._home = self.home.tolist()

    def q_values(self, s):
        return list(self._home)

    def qdot_values(self, s):
        return [0.0] * len(self._home)


class SweepTask(Task):
    """Joint 1 sweeps +-A sinusoidally with the arm reaching out (~0.85 m);
    the shoulder nods a little at twice the frequency.

        q1(s) = A sin(w s),  q2(s) = q2_home + B sin(2 w s) (1 - cos(w s)) / 2
    """

    def __init__(self, home_rad: FloatArray, amplitude: float = math.radians(SWEEP_AMPLITUDE_DEG),
                 period_s: float = SWEEP_PERIOD_S, nod: float = math.radians(8.0)):
        self.home = np.asarray(home_rad, dtype=float)
        self._home = self.home.tolist()
        self.A, self.w, self.B = amplitude, 2 * math.pi / period_s, nod

    def q_values(self, s):
        q = list(self._home)
        q[0] = self.A * math.sin(self.w * s)
        q[1] += self.B * math.sin(2 * self.w * s) * (1 - math.cos(self.w * s)) / 2
        return q

    def qdot_values(self, s):
        w, B = self.w, self.B
        v = [0.0] * len(self._home)
        v[0] = self.A * w * math.cos(w * s)
        v[1] = B * (2 * w * math.cos(2 * w * s) * (1 - math.cos(w * s)) / 2
                    + math.sin(2 * w * s) * w * math.sin(w * s) / 2)
        return v


class WaypointTask(Task):
    """Waypoints [(t, q (n,))] interpolated in time: linear (``smooth=False``,
    the velocity is each segment's slope) or with a cosine blend that stops at
    every waypoint (``smooth=True``).  Held at the ends; ``cyclic`` repeats
    the list with period = the last waypoint's time."""

    def __init__(self, waypoints: list[tuple[float, FloatArray]], smooth: bool = False, cyclic: bool = False):
        if not waypoints:
            raise ValueError("a waypoint task needs at least one waypoint")
        self.t = np.array([w[0] for w in waypoints], dtype=float)
        if np.any(np.diff(self.t) <= 0):
            raise ValueError("waypoint times must increase strictly")
        self.Q = np.array([np.asarray(w[1], dtype=float) for w in waypoints])
        self.smooth, self.cyclic = smooth, cyclic
        self._t = self.t.tolist()          # floats for bisect (np.searchsorted costs ~1 us a call)
        self._Q = self.Q.tolist()
        # per segment: (its start, its end - its start), the same differences as Q[i + 1] - Q[i]
        self._dQ = [(self._Q[i], (self.Q[i + 1] - self.Q[i]).tolist()) for i in range(len(self._Q) - 1)]

    def _locate(self, s: float) -> tuple[int, float] | None:
        t = self._t
        if self.cyclic and t[-1] > t[0]:
            s = t[0] + (s - t[0]) % (t[-1] - t[0])
        if s <= t[0] or len(t) == 1:
            return None
        if s >= t[-1]:
            return None
        i = bisect.bisect_right(t, s) - 1
        return i, (s - t[i]) / (t[i + 1] - t[i])

    def _end(self, s: float) -> list[float]:
        if self.cyclic:
            return list(self._Q[0])
        return list(self._Q[0]) if s <= self._t[0] else list(self._Q[-1])

    def q_values(self, s):
        loc = self._locate(s)
        if loc is None:
            return self._end(s)
        i, tau = loc
        w = (1 - math.cos(math.pi * tau)) / 2 if self.smooth else tau
        q0, dq = self._dQ[i]
        return [a + w * d for a, d in zip(q0, dq)]

    def qdot_values(self, s):
        loc = self._locate(s)
        if loc is None:
            return [0.0] * len(self._Q[0])
        i, tau = loc
        T = self._t[i + 1] - self._t[i]
        dw = math.pi / 2 * math.sin(math.pi * tau) / T if self.smooth else 1.0 / T
        return [dw * d for d in self._dQ[i][1]]


def pick_place_task() -> WaypointTask:
    """A cyclic pick-and-place between two table positions (period 11 s)."""
    d = np.radians
    A = d([-40, 48, 0, 72, 0, 55, 0])
    A_up = d([-40, 30, 0, 60, 0, 45, 0])
    B_up = d([40, 30, 0, 60, 0, 45, 0])
    B = d([40, 48, 0, 72, 0, 55, 0])
    seq = [(0.0, A), (0.5, A), (1.5, A_up), (4.0, B_up), (5.0, B), (5.5, B),
           (6.5, B_up), (9.0, A_up), (10.0, A), (11.0, A)]
    return WaypointTask(seq, smooth=True, cyclic=True)


def make_task(task, n: int = 7) -> Task:
    """``"idle" | "sweep" | "pick_place" | [(t, joints_deg (n,)), ...]``."""
    home = np.radians(HOME_DEG[:n])
    if isinstance(task, str):
        if task == "idle":
            return IdleTask(home)
        if task == "sweep":
            return SweepTask(home)
        if task == "pick_place":
            return pick_place_task()
        raise ValueError(f"unknown arm task {task!r} (idle, sweep, pick_place or a waypoint list)")
    wps = []
    for item in task:
        t, joints = (item["t"], item["joints_deg"]) if isinstance(item, dict) else item
        if len(joints) != n:
            raise ValueError(f"waypoint at t={t} has {len(joints)} joints, the arm has {n}")
        wps.append((float(t), np.radians(np.asarray(joints, dtype=float))))
    return WaypointTask(wps, smooth=False, cyclic=False)


# --------------------------------------------------------------------------
# geometry helpers shared with ground truth / metrics
# --------------------------------------------------------------------------
def tool_azimuth(model: ArmModel, q) -> float:
    """Base-frame azimuth (rad) of the tool point: atan2(y, x)."""
    p = model.tool_pose(q)[:3, 3]
    return math.atan2(p[1], p[0])


def reorient_target_q1(model: ArmModel, q, azimuth: float) -> float:
    """Joint 1 angle that puts the tool's azimuth at ``azimuth`` with the
    other joints as in q, within joint 1's range, nearest to the current q1."""
    q = np.asarray(q, dtype=float)
    offset = wrap_angle(tool_azimuth(model, q) - q[0])      # tool azimuth at q1 = 0
    base = wrap_angle(azimuth - offset)
    cands = np.array([base - 2 * math.pi, base, base + 2 * math.pi])
    inside = cands[(cands >= model.lower[0]) & (cands <= model.upper[0])]
    if len(inside) == 0:
        return float(np.clip(base, model.lower[0], model.upper[0]))
    return float(inside[np.argmin(np.abs(inside - q[0]))])


# --------------------------------------------------------------------------
# controller
# --------------------------------------------------------------------------
@dataclass
class ControlOutput:
    v_cmd: FloatArray            # (n,) rad/s sent to the motors
    v_nominal: FloatArray        # (n,) rad/s the task would command at scale 1 now
    q_ref: FloatArray            # (n,) the task's reference position


def _clip(x: float, lo: float, hi: float) -> float:
    """One element of the clip ufunc with array bounds (numpy's _NPY_CLIP:
    max then min, each taking the bound unless x is strictly inside it; NaN
    kept).  Signed zeros make it differ from ``_clip_scalar``."""
    if not (x > lo or x != x):
        x = lo
    return x if (x < hi or x != x) else hi


def _clip_scalar(x: float, lo: float, hi: float) -> float:
    """np.clip(x, lo, hi) of Python scalars: x unless strictly beyond a bound."""
    return lo if x < lo else (hi if x > hi else x)


def _minimum(a: float, b: float) -> float:
    """np.minimum of two floats (on a tie, e.g. -0.0 and 0.0, the second; NaN kept)."""
    return a if (a < b or a != a) else b


def _maximum(a: float, b: float) -> float:
    """np.maximum of two floats (on a tie the second; NaN kept)."""
    return a if (a > b or a != a) else b


def _sign(e: float) -> float:
    """np.sign of one float (+0.0 for either zero)."""
    return 1.0 if e > 0 else (-1.0 if e < 0 else (0.0 if e == 0 else e))


class ArmController:
    """Turns the latest command and the measured joint state into joint
    velocity commands, once per simulation step.  Deterministic.

    Per joint, in floats (``step_values``; ``step`` gives the same numbers as
    arrays): the operations of the vectorised formulas, in the same order, so
    the values are those numpy computes element by element."""

    def __init__(self, model: ArmModel, task: Task, stopping_time_s: float, dead_man_s: float):
        self.model = model
        self.task = task
        self.T_s = max(float(stopping_time_s), 1e-3)
        self.dead_man_s = float(dead_man_s)
        self.v_max = model.max_velocity.copy()                  # (n,) URDF limits
        # a_j = v_max_j / T_s: full speed to rest in T_s
        self.a_max = self.v_max / self.T_s
        self._v_max, self._a_max = self.v_max.tolist(), self.a_max.tolist()
        self._lower, self._upper = np.asarray(model.lower, float).tolist(), np.asarray(model.upper, float).tolist()
        self._dv_dt, self._dv = None, None               # (dt, deceleration limit per step at dt)
        self.phase = 0.0
        self.s_eff = 0.0
        self._v_prev = [0.0] * model.n
        self.command: Command | None = None
        self.command_time = -math.inf
        self.rejoining = False
        self._hold_q: list[float] | None = None

    @property
    def v_prev(self) -> FloatArray:
        """(n,) the last velocity command."""
        return np.array(self._v_prev)

    def initial_q(self) -> FloatArray:
        return self.model.clip(self.task.q(0.0))

    def receive(self, command: Command, t: float) -> None:
        """A command arrived at sim time t.  One with a non-finite number in it is
        refused as a controller would refuse it: the arm holds (before, a NaN speed
        scale made every joint NaN, then crashed the trajectory lookup)."""
        nums = (command.stamp, command.speed_scale, command.reorient_azimuth, command.max_joint_speed,
                command.joint1_velocity)
        if not all(v is None or math.isfinite(v) for v in nums):
            command = Command.hold(command.stamp if math.isfinite(command.stamp) else t)
        self.command = command
        self.command_time = t

    def dead_man_tripped(self, t: float) -> bool:
        return self.command is None or (t - self.command_time) > self.dead_man_s

    def mode(self, t: float) -> CommandMode:
        if self.dead_man_tripped(t):
            return CommandMode.HOLD
        return self.command.mode

    # ------------------------------------------------------------------
    @staticmethod
    def _approach(err: list, cap: list, a: list, kp: float) -> list[float]:
        """Velocity toward a target error ``err`` that can stop in time:
        v = sign(e) min(cap, sqrt(2 a |e|), kp |e|)."""
        return [_sign(e) * _minimum(_minimum(c, math.sqrt(2 * aj * abs(e))), kp * abs(e)) for e, c, aj in zip(err, cap, a)]

    def step(self, q: FloatArray, t: float, dt: float) -> ControlOutput:
        v_cmd, v_nom, q_ref = self.step_values(np.asarray(q, dtype=float).tolist(), t, dt)
        return ControlOutput(np.array(v_cmd), np.array(v_nom), np.array(q_ref))

    def step_values(self, q: list[float], t: float, dt: float) -> tuple[list, list, list]:
        """(v_cmd, v_nominal, q_ref) as lists of floats for joint positions q (list)."""
        mode = self.mode(t)
        cmd = self.command
        v_max, a_max = self._v_max, self._a_max
        if mode == CommandMode.REORIENT:
            if self._hold_q is None:
                self._hold_q = list(q)
            self.s_eff = 0.0
            self.rejoining = True           # the task resumes only after rejoining its path
            scale = float(_clip_scalar(cmd.speed_scale, 0.0, 1.0))
            cap = [v * REJOIN_SPEED_FRACTION * scale for v in v_max]
            cap1 = min(v_max[0] * scale,
                       cmd.max_joint_speed if cmd.max_joint_speed is not None else v_max[0])
            cap[0] = cap1
            target = list(self._hold_q)
            if cmd.reorient_azimuth is not None:
                target[0] = reorient_target_q1(self.model, np.array(self._hold_q), cmd.reorient_azimuth)
            err = [a - b for a, b in zip(target, q)]
            v_des = self._approach(err, cap, a_max, KP_TRACK)
            cap_nom = [_maximum(c, 0.0) for c in cap]
            cap_nom[0] = min(v_max[0], cmd.max_joint_speed if cmd.max_joint_speed is not None else v_max[0])
            v_nom = self._approach(err, cap_nom, a_max, KP_TRACK)
            if cmd.joint1_velocity is not None:
                # the daemon's image-based turn: joint 1 at the commanded velocity (within the caps),
                # nominal = the same at full scale
                v_des[0] = float(_clip_scalar(cmd.joint1_velocity, -cap1, cap1))
                v_nom[0] = float(_clip_scalar(cmd.joint1_velocity / max(scale, 1e-3), -cap_nom[0], cap_nom[0]))
                target[0] = q[0]
            q_ref = target
        else:
            self._hold_q = None
            s_target = min(max(float(cmd.speed_scale), 0.0), 1.0) if mode == CommandMode.MOVE else 0.0
            # s_eff ramps toward the commanded scale at 1/T_s per second
            ds_max = dt / self.T_s
            self.s_eff += min(max(s_target - self.s_eff, -ds_max), ds_max)
            q_ref = [_clip(x, lo, hi) for x, lo, hi in zip(self.task.q_values(self.phase), self._lower, self._upper)]
            err = [a - b for a, b in zip(q_ref, q)]
            # rejoin the path after REORIENT (tracking lag alone never pauses the task)
            if self.rejoining and max(abs(e) for e in err) < REJOIN_EXIT_RAD:
                self.rejoining = False
            if self.rejoining:
                cap = [v * REJOIN_SPEED_FRACTION for v in v_max]
                v_des = self._approach(err, [c * self.s_eff for c in cap], a_max, KP_TRACK)
                v_nom = self._approach(err, cap, a_max, KP_TRACK)
            else:
                # v = s (qdot_task(s) + Kp (q_ref - q)), then capped per joint below
                v_nom = [d + _clip(KP_TRACK * e, -v, v)
                         for d, e, v in zip(self.task.qdot_values(self.phase), err, v_max)]
                s_eff = self.s_eff
                v_des = [s_eff * v for v in v_nom]
                # phase advance: ds = s_eff dt
                self.phase += self.s_eff * dt
        # per-joint caps (the URDF's velocity limits), the deceleration limit, the joint ranges
        # (never drive further out of the range)
        if self._dv_dt != dt:
            self._dv_dt, self._dv = dt, (ACCEL_HEADROOM * self.a_max * dt).tolist()
        v_cmd = []
        for vd, vp, dv, v, qj, lo, hi in zip(v_des, self._v_prev, self._dv, v_max, q, self._lower, self._upper):
            vc = _clip(vp + _clip(_clip(vd, -v, v) - vp, -dv, dv), -v, v)
            if (qj >= hi and vc > 0) or (qj <= lo and vc < 0):
                vc = 0.0
            v_cmd.append(vc)
        self._v_prev = v_cmd
        return v_cmd, [_clip(x, -v, v) for x, v in zip(v_nom, v_max)], q_ref
