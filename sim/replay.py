"""Scenario replay: the daemon's own cycle in closed loop with the simulator.

``run_scenario`` builds the world from a scenario and its zone file, runs
``safetyd.daemon.Daemon`` (the same class ``safetyd run`` uses) against it in
simulated time, faster than real time, records the ground truth of every
cycle, and scores it (safetyd.scoring) against the scenario's expectations.

Determinism: the world is seeded from the scenario, the daemon's clock is
the simulated time, and nothing in a decision depends on the wall clock, so
the same scenario and seed give the same decisions bit for bit.
"""

from __future__ import annotations

import json
import math
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from safetyd.daemon import CycleResult, Daemon
from safetyd.scenario import FinalStateExpect, LoadedScenario, MetricExpect, NeverStateExpect, ReasonSeenExpect, StateAtExpect
from safetyd.scoring import MOVING_MPS, RECENT_EVENT_S, TruthSample, capsule_distance, score
from safetyd.types import CommandMode, Event
from safetyd.zones import footprint_overlaps, vertical_overlaps
from sim.ground_truth import arm_speed
from sim.spec import FaultSpec, HumanSpec, LightEvent, WorldSpec

FIDELITIES = ("pixels", "detections")


def world_spec(loaded: LoadedScenario, fidelity: str | None = None, seed: int | None = None) -> WorldSpec:
    """WorldSpec of a validated scenario (file format -> plain simulator inputs)."""
    sc = loaded.scenario
    task = sc.arm.task
    if not isinstance(task, str):
        task = tuple((w.t, tuple(float(a) for a in w.joints_deg)) for w in task)
    return WorldSpec(
        zones=loaded.zones,
        room_size_m=tuple(float(v) for v in sc.room.size_m),
        humans=tuple(HumanSpec(id=h.id, height_m=h.height_m, radius_m=h.radius_m, rgb=tuple(h.rgb),
                               path=tuple((w.t, float(w.xy[0]), float(w.xy[1])) for w in h.path)) for h in sc.humans),
        lighting=tuple(LightEvent(t=l.t, level=l.level, duration_s=l.duration_s) for l in sc.lighting),
        faults=tuple(FaultSpec(t=f.t, kind=f.kind, camera=f.camera, duration_s=f.duration_s, joint=f.joint,
                               value_deg=f.value_deg if f.value_deg is not None else (40.0 if f.kind == "noise" else 0.0))
                     for f in sc.faults),
        arm_task=task,
        seed=sc.seed if seed is None else seed,
        frame_rate_hz=float(loaded.zones.perception.frame_rate_hz),
        dead_man_s=float(loaded.zones.service.dead_man_s),
    )


class SimClock:
    """The daemon's clock in replay: simulated seconds."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t


@dataclass
class ReplayResult:
    scenario: str
    seed: int
    fidelity: str
    passed: bool
    expectations: list[dict]
    metrics: dict
    transitions: list[dict]
    samples: list[TruthSample] = field(default_factory=list)
    cycles: list[CycleResult] = field(default_factory=list)
    snapshots: dict = field(default_factory=dict)      # t -> {camera: (frame, foreground mask or None)}
    events_path: str = ""

    def to_json(self) -> dict:
        return {"scenario": self.scenario, "seed": self.seed, "fidelity": self.fidelity, "passed": self.passed,
                "expectations": self.expectations, "metrics": self.metrics, "transitions": self.transitions}

    def write(self, out_dir: str | Path) -> Path:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        p = out / "result.json"
        p.write_text(json.dumps(self.to_json(), indent=2, default=_json_default) + "\n")
        return p


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


# ----------------------------------------------------------------------
def _disturbance_windows(spec: WorldSpec) -> list[tuple[float, float]]:
    out = []
    for f in spec.faults:
        end = math.inf if f.duration_s is None else f.t + f.duration_s
        out.append((f.t, end + RECENT_EVENT_S))
    for l in spec.lighting:
        out.append((l.t, l.t + l.duration_s + RECENT_EVENT_S))
    return out


def _sp_truth(cfg, arm_speed: float) -> tuple[float, float]:
    """(S_p at the arm's current speed, warning distance) from ground truth:
    no track uncertainty (Z_d = 0), the configured human speed, the arm's
    true speed; braking time and distance scale with speed as in safetyd.ssm."""
    from safetyd import ssm

    p = ssm.SsmParams.from_config(cfg)
    v_h, T_r = cfg.ssm.human_speed_mps, cfg.robot.reaction_time_s
    full = ssm.protective_distance(p, 1.0, v_h, cfg.robot.max_tcp_speed_mps, T_r, 0.0)
    s = min(1.0, arm_speed / cfg.robot.max_tcp_speed_mps)
    # v_r1 * s = the arm's true speed
    now = ssm.protective_distance(p, s, v_h, cfg.robot.max_tcp_speed_mps, T_r, 0.0)
    return float(now), float(full) + cfg.ssm.warning_margin_m


def truth_sample(world, cfg, res: CycleResult, windows) -> TruthSample:
    gt = world.ground_truth()
    links = gt.links
    sep = math.inf
    nearest_az = None
    people_xy = {}
    in_zone = False
    plan = None
    for p in gt.people:
        if not p.in_room:
            continue
        people_xy[p.id] = np.asarray(p.xy, float)
        # truly in a zone: the person's body (footprint disc and height) meets it, as the supervisor's
        # zone test meets a track's (safetyd.zones), without the track's uncertainty
        in_zone = in_zone or any(footprint_overlaps(z, p.xy, p.radius_m) and vertical_overlaps(z, p.height_m)
                                 for z in cfg.zones)
        if plan is None:
            plan = [(l, float(l.a[0]), float(l.a[1]), float(l.b[0]), float(l.b[1])) for l in links]
        d = _person_separation(p, plan, sep)
        if d < sep or d != d:
            sep = d
            nearest_az = math.atan2(p.xy[1], p.xy[0])
        if sep != sep:
            break                 # NaN: not "far" (safetyd.scoring counts it), whatever the others
    # the fastest surface point: end points plus rotation about the link's own axis (sim.ground_truth)
    speed = arm_speed(world.model, gt)
    sp_now, warn = _sp_truth(cfg, speed)
    tracks = {t.id: np.asarray(t.xy, float) for t in res.tracks if t.status.value != "tentative"}
    return TruthSample(
        t=res.now, state=res.state.name, reason=res.reason, speed_scale=res.speed_scale,
        min_separation_m=sep, arm_speed_mps=float(speed), protective_distance_m=sp_now, warning_distance_m=warn,
        recent_disturbance=any(a <= res.now < b for a, b in windows), compute_s=res.compute_s,
        person_xy=people_xy, tracks_xy=tracks, nearest_person_azimuth=nearest_az,
        arm_azimuth=gt.tool_azimuth, in_zone=in_zone)


_BOUND_SLACK_M = 1e-9      # far above the rounding of the bound and of the closed form (~1e-15 m)
PERSON_SPEED_BOUND_MPS = 3.0   # at least this; a scenario with a faster person uses its speed


def fastest_person_mps(spec: WorldSpec) -> float:
    """The largest speed on any person's piecewise-linear path."""
    v = 0.0
    for h in spec.humans:
        for (t0, x0, y0), (t1, x1, y1) in zip(h.path, h.path[1:]):
            v = max(v, math.hypot(x1 - x0, y1 - y0) / (t1 - t0))
    return v


class BetweenCycles:
    """The true separation at the simulator's own steps (240 Hz) between two cycles, wherever it could
    have come within S_min: a person at 2 m/s closes 7 cm in a 30 Hz cycle, and the end of a braking
    falls between two samples (a review found violations that once-a-cycle sampling missed).  From
    the last separation known (a cycle's sample or a step computed here), it cannot have fallen faster
    than ``bound_mps`` (the fastest person's speed, at least 3 m/s, plus twice the arm's TCP speed
    limit), so a step is computed only when S_min is within that reach; elsewhere nothing is
    computed, and the minima
    above S_min + bound x cycle (~0.29 m) are the cycles' samples (at most bound x cycle / 2, ~8 cm,
    above the truth between them).  Computing every step where a new minimum could lie took the
    detections replay from 14x to 8.5x real time."""

    def __init__(self, world, s_min_m: float, person_mps: float, arm_mps: float):
        self.world, self.s_min, self.person_mps = world, s_min_m, person_mps
        self.bound = person_mps + 2.0 * arm_mps
        self.last_t, self.last_sep, self.may_move = 0.0, math.inf, True
        self.reset()

    def reset(self) -> None:
        self.min_sep = self.min_moving = math.inf

    def note(self, t: float, sep: float, may_move: bool, arm_mps: float = 0.0) -> None:
        """A cycle's sample: the separation known at t; whether the arm may move before the next (it
        moves, or it was sent anything but HOLD: an arm at rest and held stays at rest); the arm's
        speed then (an arm seen faster than the TCP limit widens the bound to twice that)."""
        self.last_t, self.last_sep, self.may_move = t, sep, may_move
        self.bound = max(self.bound, self.person_mps + 2.0 * arm_mps)

    def __call__(self) -> None:
        w = self.world
        # (a NaN separation known is within reach of anything: the comparison is written so)
        if not self.may_move or self.last_sep - self.bound * (w.t - self.last_t) >= self.s_min:
            return
        w.people.update(w.t)
        gt = w.ground_truth()
        plan = [(l, float(l.a[0]), float(l.a[1]), float(l.b[0]), float(l.b[1])) for l in gt.links]
        sep = math.inf
        for p in gt.people:
            if p.in_room:
                sep = _nanmin(sep, _person_separation(p, plan, sep))
        self.last_t, self.last_sep = w.t, sep
        self.min_sep = _nanmin(self.min_sep, sep)
        speed = arm_speed(w.model, gt)
        if speed != speed or math.isinf(speed):
            self.min_moving = math.nan        # the arm's speed unknown: safetyd.scoring counts it
        elif speed > MOVING_MPS:
            self.min_moving = _nanmin(self.min_moving, sep)


def _nanmin(a: float, b: float) -> float:
    """min(a, b), NaN when either is NaN (whatever the order)."""
    return math.nan if a != a or b != b else min(a, b)


def _person_separation(p, plan, sep: float) -> float:
    """min over the links of capsule_distance(link, person), or any value >= ``sep``
    when that minimum is >= sep (the caller keeps only values below sep).

    The same numbers as computing every pair: pairs are visited in order of a
    lower bound (the floor-plane distance from the person's axis to the link's
    segment, minus both radii: projecting onto the floor shortens every
    distance), and a pair whose bound exceeds the smallest distance found so
    far (or ``sep``) is skipped, since its distance cannot be smaller.
    """
    x, y, rp = float(p.xy[0]), float(p.xy[1]), float(p.radius_m)
    bounds = []
    for l, ax, ay, bx, by in plan:
        dx, dy = bx - ax, by - ay
        L2 = dx * dx + dy * dy
        t = min(max(((x - ax) * dx + (y - ay) * dy) / L2, 0.0), 1.0) if L2 > 0.0 else 0.0
        bounds.append((math.hypot(x - (ax + t * dx), y - (ay + t * dy)) - l.radius - rp, l))
    if any(lb != lb for lb, _ in bounds):
        return math.nan               # a NaN link or person: the separation is unknown, not "far"
    bounds.sort(key=lambda bl: bl[0])
    best = math.inf
    for lb, l in bounds:
        if lb - _BOUND_SLACK_M > min(best, sep):
            break
        d = capsule_distance(l.a, l.b, l.radius, p.a, p.b, p.radius_m)
        if d != d:
            return math.nan
        best = min(best, d)
    return best


def evaluate(expectations, samples: list[TruthSample], metrics: dict, events: list[dict]) -> list[dict]:
    """Each expectation with its value; ``events`` are every logged event
    (transitions, faults, resets and refused resets) as dicts."""
    out = []
    for e in expectations:
        if isinstance(e, MetricExpect):
            v = metrics.get(e.metric)
            ok = e.holds(v)
        elif isinstance(e, StateAtExpect):
            before = [s for s in samples if s.t <= e.state_at + 1e-9]
            v = before[-1].state if before else None
            ok = v in e.in_
        elif isinstance(e, FinalStateExpect):
            v = samples[-1].state if samples else None
            ok = v == e.final_state
        elif isinstance(e, ReasonSeenExpect):
            hits = [ev for ev in events if ev["reason"] == e.reason_seen and (e.to is None or ev["to"] == e.to)]
            v = hits[0]["t"] if hits else None
            ok = bool(hits)
        elif isinstance(e, NeverStateExpect):
            hits = [s.t for s in samples if s.state == e.never_state]
            v = hits[0] if hits else None
            ok = not hits
        else:  # pragma: no cover - the schema admits nothing else
            v, ok = None, False
        out.append({"expect": e.describe(), "passed": bool(ok), "value": v})
    return out


def run_scenario(loaded: LoadedScenario, *, fidelity: str | None = None, seed: int | None = None,
                 events_path: str | Path | None = None, progress=None, snapshot_times=(),
                 keep_cycles: bool = True, recorder=None) -> ReplayResult:
    """Run one scenario in closed loop; returns the scored result.

    progress: optional callable(fraction) for a progress bar.
    snapshot_times: simulated times at which to keep the frames (and the
        perception's foreground) of every camera, for reports.
    recorder: optional safetyd.recording.Recorder receiving every cycle.
    """
    from safetyd.eventlog import EventLog
    from sim.hardware import SimHardware
    from sim.world import World

    sc = loaded.scenario
    fid = fidelity or sc.fidelity
    if fid not in FIDELITIES:
        raise ValueError(f"unknown fidelity {fid!r} (pixels or detections)")
    spec = world_spec(loaded, fid, seed)
    cfg = loaded.zones
    world = World(spec)
    hw = SimHardware(world, detections=(fid == "detections"))   # detections: nothing rendered
    clock = SimClock()
    tmp = None
    if events_path is None:
        tmp = tempfile.TemporaryDirectory(prefix="safetyd-replay-")
        events_path = Path(tmp.name) / "events.jsonl"
    log = EventLog(events_path, fsync=_no_fsync)     # simulated time, no arm: nothing to make durable first
    daemon = Daemon(cfg, hw, clock, log, use_detections=(fid == "detections"), keep_frames=bool(snapshot_times) or recorder is not None)
    windows = _disturbance_windows(spec)
    s_min = cfg.ssm.intrusion_distance_m + cfg.robot.position_uncertainty_m
    between = BetweenCycles(world, s_min, max(PERSON_SPEED_BOUND_MPS, fastest_person_mps(spec)),
                            cfg.robot.max_tcp_speed_mps)
    world.add_step_listener(between)
    dt = 1.0 / cfg.service.cycle_hz
    n = int(round(sc.duration_s / dt)) + 1
    commands = sorted(sc.commands, key=lambda c: c.t)
    snaps_due = sorted(snapshot_times)
    samples: list[TruthSample] = []
    cycles: list[CycleResult] = []
    snapshots: dict = {}
    events: list[Event] = []
    ci = 0
    for k in range(n):
        t = k * dt
        clock.t = t
        world.step_to(t)
        while ci < len(commands) and commands[ci].t <= t + 1e-9:
            daemon.request_reset()
            ci += 1
        res = daemon.step()
        events.extend(res.events)
        sample = truth_sample(world, cfg, res, windows)
        if between.min_sep < math.inf:
            sample = replace(sample, between_min_separation_m=between.min_sep,
                             between_min_moving_separation_m=between.min_moving)
        between.note(sample.t, sample.min_separation_m,   # (a NaN speed is not "at rest")
                     not sample.arm_speed_mps <= MOVING_MPS or res.command.mode != CommandMode.HOLD, sample.arm_speed_mps)
        between.reset()
        samples.append(sample)
        if recorder is not None:
            recorder.cycle(res)
        if snaps_due and t >= snaps_due[0] and res.frames:
            snaps_due.pop(0)
            snapshots[t] = _annotated(daemon, hw, res)
        if keep_cycles:
            cycles.append(_light(res))
        if progress is not None and (k % 10 == 0 or k == n - 1):
            progress((k + 1) / n)
    shutdown_event = daemon.shutdown()
    if recorder is not None:
        recorder.event(shutdown_event)         # the log's last line, after the last cycle
    log.close()
    metrics = score(samples, s_min)
    transitions = [{"t": round(ev.t, 6), "from": ev.from_state, "to": ev.to_state, "reason": ev.reason}
                   for ev in events if ev.from_state != ev.to_state]
    exps = evaluate(sc.expect, samples, metrics, [{"t": ev.t, "from": ev.from_state, "to": ev.to_state,
                                                     "reason": ev.reason} for ev in events])
    result = ReplayResult(scenario=sc.name, seed=spec.seed, fidelity=fid, passed=all(e["passed"] for e in exps),
                          expectations=exps, metrics=metrics, transitions=transitions, samples=samples,
                          cycles=cycles, snapshots=snapshots, events_path=str(events_path))
    world.close()
    if tmp is not None:
        tmp.cleanup()
        result.events_path = ""
    return result


def _no_fsync(fd: int) -> None:
    """The replay's event log is written line by line like the service's, but
    not fsync'ed: the command goes to a simulated arm, and an fsync costs
    ~5-30 ms of wall time per event on a busy disk (issue 6)."""


def _annotated(daemon: Daemon, hw, res: CycleResult) -> dict:
    """{camera: {"fisheye", "panorama", "patterns": BGR images}} of this
    cycle's frames, annotated as in the paper's Figs. 2, 10 and 11
    (foreground red, arm mask cyan, true person outline yellow, blob ids)."""
    from safetyd.perception.annotate import annotate_fisheye, annotate_panorama, pattern_strip

    truth = {c.frame.camera: c.person_mask for c in getattr(hw, "last_captures", [])}
    outs = {o.health.camera: o for o in res.outputs}
    snap = {}
    for f in res.frames:
        P = daemon.perception.get(f.camera)
        out = outs.get(f.camera)
        if P is None or out is None or P.last_foreground is None:
            continue
        snap[f.camera] = {"fisheye": annotate_fisheye(f.image, P, out, truth=truth.get(f.camera)),
                          "panorama": annotate_panorama(f.image, P, out), "patterns": pattern_strip(P)}
    return snap


def _light(res: CycleResult) -> CycleResult:
    """The cycle without its frames (kept for plots and transitions)."""
    if not res.frames:
        return res
    from dataclasses import replace
    return replace(res, frames=())
