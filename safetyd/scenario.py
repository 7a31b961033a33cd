"""The scenario file (SPEC section 5): a typed, commented schema.

A scenario says what happens in the simulated cell (people and their paths,
lights, faults, commands, the arm's task) and what must hold (``expect``).
It names its zone file, relative to itself; ``--zones`` overrides it.  Like
zone files, it is validated strictly and errors name ``file:line:col``.
"""

from __future__ import annotations

import math
import operator
import re
from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import AfterValidator, Discriminator, Field, StrictInt, StrictStr, Tag, field_validator, model_validator

from safetyd.config import Number, NonNeg, Pos, Strict, Vec2, Vec3, ZoneConfig, load_zones
from safetyd.errors import ConfigError, ConfigIssue
from safetyd.types import Reason, State
from safetyd.yamlfile import load_yaml, validate

# metrics of SPEC section 6 that expectations may name
METRICS = (
    "min_separation_m", "min_separation_while_moving_m", "protective_violations", "max_time_to_stop_s",
    "false_stops", "blind_stops", "blind_stop_time_s", "fault_stops", "full_speed_fraction",
    "reorient_error_deg", "track_recall", "id_switches", "position_rmse_m", "cycle_p50_ms", "cycle_p99_ms",
    "stop_episodes", "slow_time_s", "reorient_episodes",
)
STATE_NAMES = tuple(s.name for s in State)
REASON_CODES = tuple(r.value for r in Reason)


def _state_name(v: str) -> str:
    if v not in STATE_NAMES:
        raise ValueError(f"unknown state {v!r} (states: {', '.join(STATE_NAMES)})")
    return v


def _reason_code(v: str) -> str:
    if v not in REASON_CODES:
        raise ValueError(f"unknown reason code {v!r} (codes: {', '.join(REASON_CODES)})")
    return v


StateName = Annotated[StrictStr, AfterValidator(_state_name)]
ReasonCode = Annotated[StrictStr, AfterValidator(_reason_code)]


class Waypoint(Strict):
    t: NonNeg
    xy: Vec2


class Human(Strict):
    id: StrictStr
    height_m: Annotated[Number, Field(gt=0.3, le=2.5)] = 1.75
    radius_m: Annotated[Number, Field(gt=0.05, le=0.6)] = 0.22
    rgb: Annotated[list[Annotated[StrictInt, Field(ge=0, le=255)]], Field(min_length=3, max_length=3)] = [180, 40, 40]
    path: Annotated[list[Waypoint], Field(min_length=1)]

    @field_validator("path")
    @classmethod
    def _times_increase(cls, path: list[Waypoint]):
        for i in range(1, len(path)):
            if path[i].t <= path[i - 1].t:
                raise ValueError(f"path[{i}].t: waypoint times must increase ({path[i].t} after {path[i - 1].t})")
        return path


class JointWaypoint(Strict):
    t: NonNeg
    joints_deg: Annotated[list[Number], Field(min_length=7, max_length=7)]


def _task_kind(v) -> str | None:
    """A named task or a list of joint waypoints: validated as that one only, so a typo'd name gives one
    error, not one per kind of task."""
    if isinstance(v, str):
        return "named task"
    if isinstance(v, list):
        return "joint waypoints"
    return None


class Arm(Strict):
    task: Annotated[Union[Annotated[Literal["sweep", "idle", "pick_place"], Tag("named task")],
                          Annotated[Annotated[list[JointWaypoint], Field(min_length=1)], Tag("joint waypoints")]],
                    Discriminator(_task_kind, custom_error_type="task_kind",
                                  custom_error_message="a task is sweep, idle, pick_place or a list of joint waypoints")
                    ] = "sweep"

    @field_validator("task")
    @classmethod
    def _times_increase(cls, task):
        if isinstance(task, list):
            for i in range(1, len(task)):
                if task[i].t <= task[i - 1].t:
                    raise ValueError(f"task[{i}].t: waypoint times must increase ({task[i].t:g} after {task[i - 1].t:g})")
        return task


class Room(Strict):
    size_m: Vec3 = [10, 10, 3]


class Light(Strict):
    t: NonNeg
    level: Annotated[Number, Field(ge=0, le=2)]
    duration_s: NonNeg = 0.0


class Fault(Strict):
    t: NonNeg
    kind: Literal["dropout", "freeze", "noise", "blackout", "encoder_bias"]
    camera: StrictStr | None = None
    duration_s: Pos | None = None          # None: until the end of the run
    joint: Annotated[StrictInt, Field(ge=1, le=7)] | None = None
    value_deg: Number | None = None

    @model_validator(mode="after")
    def _fields_for_kind(self):
        if self.kind == "encoder_bias":
            if self.joint is None or self.value_deg is None:
                raise ValueError("encoder_bias needs joint and value_deg")
        elif self.camera is None:
            raise ValueError(f"{self.kind} needs a camera")
        return self


class Cmd(Strict):
    t: NonNeg
    command: Literal["reset"]


NAME_RE = re.compile(r"[A-Za-z0-9_.-]{1,200}")

# the values a metric can take (default: 0 to infinity)
METRIC_RANGE = {"full_speed_fraction": (0.0, 1.0), "track_recall": (0.0, 1.0)}

OPS = {"ge": operator.ge, "gt": operator.gt, "le": operator.le, "lt": operator.lt, "eq": operator.eq}
OP_SIGNS = {"ge": ">=", "gt": ">", "le": "<=", "lt": "<", "eq": "=="}


class MetricExpect(Strict):
    metric: StrictStr
    ge: Number | None = None
    gt: Number | None = None
    le: Number | None = None
    lt: Number | None = None
    eq: Number | None = None

    @field_validator("metric")
    @classmethod
    def _known(cls, metric: str) -> str:
        if metric not in METRICS:
            raise ValueError(f"unknown metric {metric!r} (known: {', '.join(METRICS)})")
        return metric

    @model_validator(mode="after")
    def _one_bound(self):
        if all(getattr(self, k) is None for k in ("ge", "gt", "le", "lt", "eq")):
            raise ValueError("give at least one of ge, gt, le, lt, eq")
        # an expectation no value can meet fails every run whatever the daemon does: a mistake in the file
        lo, hi = METRIC_RANGE.get(self.metric, (0.0, math.inf))
        probe = [v for v in (lo, hi, self.ge, self.gt, self.le, self.lt, self.eq) if v is not None and math.isfinite(v)]
        cands = sorted(set(probe)) if self.eq is None else [self.eq]
        if self.eq is None and not math.isfinite(hi):
            cands.append(cands[-1] + 1.0)               # above every finite bound: what a lone gt/ge needs
        mids = [(a + b) / 2 for a, b in zip(cands, cands[1:])]
        if not any(lo <= v <= hi and self.holds(v) for v in cands + mids):
            raise ValueError(f"{self.describe()} can never hold ({self.metric} is "
                             + (f"between {lo:g} and {hi:g})" if math.isfinite(hi) else f"at least {lo:g})"))
        return self

    def describe(self) -> str:
        return " and ".join(f"{self.metric} {OP_SIGNS[k]} {getattr(self, k):g}" for k in OPS if getattr(self, k) is not None)

    def holds(self, v: float | None) -> bool:
        """Every bound given holds for v (a missing value holds none)."""
        if v is None:
            return False
        return all(OPS[k](v, bound) for k in OPS if (bound := getattr(self, k)) is not None)


class StateAtExpect(Strict):
    state_at: NonNeg
    in_: Annotated[list[StateName], Field(alias="in", min_length=1)]

    def describe(self) -> str:
        return f"state at {self.state_at:g} s in {self.in_}"


class FinalStateExpect(Strict):
    final_state: StateName

    def describe(self) -> str:
        return f"final state {self.final_state}"


class ReasonSeenExpect(Strict):
    """Some logged event (a transition, a fault, a reset or a refused reset)
    carries this reason code, optionally going to a state."""
    reason_seen: ReasonCode
    to: StateName | None = None

    def describe(self) -> str:
        return f"transition with reason {self.reason_seen}" + (f" to {self.to}" if self.to else "")


class NeverStateExpect(Strict):
    never_state: StateName

    def describe(self) -> str:
        return f"never in {self.never_state}"


# an expectation is the kind its key names (the first of these it has), validated as that kind only, so a
# typo gives one error; the tags are not document keys (the error's location is the document's)
_EXPECT_KINDS = {"metric": MetricExpect, "state_at": StateAtExpect, "final_state": FinalStateExpect,
                 "reason_seen": ReasonSeenExpect, "never_state": NeverStateExpect}


def _expect_kind(v) -> str | None:
    if isinstance(v, dict):
        return next((f"{k} expectation" for k in _EXPECT_KINDS if k in v), None)
    return next((f"{k} expectation" for k, cls in _EXPECT_KINDS.items() if isinstance(v, cls)), None)


Expectation = Annotated[Union[tuple(Annotated[cls, Tag(f"{k} expectation")] for k, cls in _EXPECT_KINDS.items())],
                        Discriminator(_expect_kind, custom_error_type="expectation_kind",
                                      custom_error_message="each expectation needs one of " + ", ".join(sorted(_EXPECT_KINDS)))]


class Scenario(Strict):
    version: Literal[1]
    name: StrictStr
    zones: StrictStr
    duration_s: Annotated[Number, Field(gt=0, le=3600)]
    seed: Annotated[StrictInt, Field(ge=0)] = 0
    fidelity: Literal["pixels", "detections"] = "detections"
    description: StrictStr = ""
    room: Room = Room()
    arm: Arm = Arm()
    humans: list[Human] = []
    lighting: list[Light] = []
    faults: list[Fault] = []
    commands: list[Cmd] = []
    expect: list[Expectation] = []

    @field_validator("name")
    @classmethod
    def _safe_name(cls, name: str) -> str:
        """The name is a folder under replay's --out: a path separator, '..' or '' would write elsewhere."""
        if not NAME_RE.fullmatch(name) or name in (".", ".."):
            raise ValueError(f"name {name!r}: use letters, digits, '-', '_' and '.' only (not empty, not '.' or "
                             "'..'): it names the scenario's output folder")
        return name

    @field_validator("humans")
    @classmethod
    def _unique_ids(cls, humans):
        seen = set()
        for i, h in enumerate(humans):
            if h.id in seen:
                raise ValueError(f"humans[{i}].id: human id {h.id!r} is used twice")
            seen.add(h.id)
        return humans

    @model_validator(mode="after")
    def _times_inside_the_run(self):
        """What is timed must happen inside the run: a fault, light change, command or state expectation
        after its end would never be applied or checked, and the run would still pass."""
        end = self.duration_s
        for i, f in enumerate(self.faults):          # keys of another kind of fault were silently ignored
            for key in ("camera",) if f.kind == "encoder_bias" else ("joint", "value_deg"):
                if getattr(f, key) is not None:
                    raise ValueError(f"faults[{i}].{key}: {f.kind} takes no {key}"
                                     + ("" if key == "camera" else " (only encoder_bias does)"))
        for key in ("lighting", "faults", "commands"):
            for i, item in enumerate(getattr(self, key)):
                if item.t >= end:       # at the end itself it would never take effect either
                    where = "after" if item.t > end else "at"
                    raise ValueError(f"{key}[{i}].t: {item.t:g} s is {where} the run's end (duration_s {end:g})"
                                     + ("" if item.t > end else ": it would never take effect"))
        for i, e in enumerate(self.expect):
            if isinstance(e, StateAtExpect) and e.state_at > end:
                raise ValueError(f"expect[{i}].state_at: {e.state_at:g} s is after the run's end (duration_s {end:g})")
        return self


class LoadedScenario:
    """A validated scenario, its resolved zone file and that file's config."""

    def __init__(self, path: str, scenario: Scenario, zones_path: str, zones: ZoneConfig):
        self.path = path
        self.scenario = scenario
        self.zones_path = zones_path
        self.zones = zones


def _path_enters(h: Human, sx: float, sy: float) -> bool:
    """Some point of the person's path (its segments sampled every 5 cm) is inside the room."""
    import numpy as np

    xy = np.array([w.xy for w in h.path], float)
    pts = [xy[:1]]
    for a, b in zip(xy, xy[1:]):
        n = max(2, int(np.hypot(*(b - a)) / 0.05) + 2)
        pts.append(a + np.linspace(0, 1, n)[:, None] * (b - a))
    p = np.concatenate(pts)
    return bool(((np.abs(p[:, 0]) < sx / 2) & (np.abs(p[:, 1]) < sy / 2)).any())


def _inside_the_arm(doc, sc: Scenario, zones: ZoneConfig) -> list[ConfigIssue]:
    """A person whose first waypoint overlaps the arm's links (at the task's first pose, or zero for a named
    task) on the floor plan: nobody can stand there, and the run's separation would be 0 from the start."""
    import numpy as np

    from safetyd.arm_model import ArmModel

    arm = ArmModel.load(zones.robot.model)
    q = np.radians(sc.arm.task[0].joints_deg) if isinstance(sc.arm.task, list) else np.zeros(arm.n)
    if len(q) != arm.n:
        return []
    links = arm.link_states(q, np.zeros(arm.n))
    out = []
    for i, h in enumerate(sc.humans):
        p = np.array(h.path[0].xy, float)
        for ln in links:
            if min(ln.a[2], ln.b[2]) - ln.radius > h.height_m:
                continue                                   # above the person's head
            a, b = np.asarray(ln.a[:2], float), np.asarray(ln.b[:2], float)
            ab = b - a
            t = 0.0 if ab @ ab < 1e-12 else float(np.clip((p - a) @ ab / (ab @ ab), 0, 1))
            if np.hypot(*(a + t * ab - p)) < ln.radius + h.radius_m:
                out.append(doc.issue(("humans", i, "path", 0, "xy"),
                                     f"person {h.id!r} starts inside the arm (link {ln.name} at "
                                     f"{np.hypot(*(a + t * ab - p)):.2f} m, less than its radius plus the person's)"))
                break
    return out


def load_scenario(path: str | Path, zones_override: str | Path | None = None) -> LoadedScenario:
    """Load and validate a scenario and its zone file; cross-check them
    (fault cameras exist, cameras inside the room).  Raises ConfigError."""
    doc = load_yaml(path)
    sc: Scenario = validate(doc, Scenario)
    zpath = Path(zones_override) if zones_override else (Path(path).parent / sc.zones)
    if not zones_override and not zpath.is_file():      # named at the scenario's zones: line, not at the missing file
        why = "is a directory" if zpath.is_dir() else "no such file"
        raise ConfigError([doc.issue(("zones",), f"cannot read zone file {str(zpath)!r}: {why}")])
    zones = load_zones(zpath)
    issues: list[ConfigIssue] = []
    zx, zy, zz = zones.room_size_m
    rx, ry, _ = sc.room.size_m
    if rx > zx or ry > zy:     # the tracker drops detections outside the zone file's floor (x, y only)
        given = isinstance(doc.data.get("room"), dict)
        at = ("room", "size_m") if given else ("zones",)
        issues.append(doc.issue(at, f"room.size_m {sc.room.size_m}{'' if given else ' (the default)'} is larger in x or "
                                f"y than the zone file's room_size_m {zones.room_size_m} ({zpath}): people in the "
                                "difference would be dropped by the tracker, unseen"))
    names = {c.name for c in zones.cameras}
    for i, f in enumerate(sc.faults):
        if f.camera is not None and f.camera not in names:
            issues.append(doc.issue(("faults", i, "camera"), f"no camera {f.camera!r} in {zpath} (cameras: {', '.join(sorted(names))})"))
    sx, sy, sz = sc.room.size_m
    for c in zones.cameras:
        x, y, z = c.position_m
        if not (abs(x) < sx / 2 and abs(y) < sy / 2 and 0 <= z < sz):
            issues.append(doc.issue(("room", "size_m"), f"camera {c.name!r} at {c.position_m} is outside this room"))
    for i, h in enumerate(sc.humans):
        for j, w in enumerate(h.path):
            if abs(w.xy[0]) > sx / 2 + 5 or abs(w.xy[1]) > sy / 2 + 5:
                issues.append(doc.issue(("humans", i, "path", j, "xy"), f"waypoint {w.xy} is far outside the room"))
        if not _path_enters(h, sx, sy):
            issues.append(doc.issue(("humans", i, "path"), f"person {h.id!r} never enters the room ({sx:g} x {sy:g} m): "
                                    "nothing would be measured"))
    issues += _inside_the_arm(doc, sc, zones)
    if issues:
        raise ConfigError(issues)
    return LoadedScenario(str(path), sc, str(zpath), zones)
