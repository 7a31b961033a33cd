"""Random scenarios for a campaign, one per run, from one campaign seed.

Run i draws everything from ``numpy.random.Generator(SeedSequence(seed,
spawn_key=(i,)))`` -- the i-th child of ``SeedSequence(seed).spawn`` -- so
run i is the same whatever N, the job count or the completion order.  The
scenario's own ``seed`` (noise of the simulated sensors) comes from the same
child.

What a scenario contains (probabilities per run; see docs/campaign.md):

- 0-4 people (uniform), of random height, girth and clothing colour
  (with ``p_short``, each person is short -- a child, someone crouching --
  with that probability: 0.9-1.4 m, drawn from a stream of its own, so
  every other draw, and every run without a short person, is the same as
  with ``p_short`` 0); each
  starts at the room's edge (just inside a wall, or outside the door and
  walking in) or inside the room (at least ``min_start_radius_m`` from the
  arm's base axis), then walks legs until the end of the run: wander to a
  random point, approach the arm (to within 0.3-1.6 m of its axis), pass
  behind the arm (an arc around it through the direction where the arm's
  column hides the person from one camera), or leave the room.  Each leg has
  its own speed (up to 2 m/s) and may end with a pause.
- light: the lights go off (level 0.05-0.4) and on again 1-4 s later; or
  a slow ramp down and back (which must not blind the perception).
- camera faults (dropout, freeze, noise, blackout; 0.3-3 s, sometimes on
  both cameras) and encoder bias (2-8 degrees on one joint for 1-3 s), each
  followed by operator ``reset`` presses 0.5-1 s, then 2 s and 4 s after the
  fault ends (a reset is refused while inputs are unhealthy or someone is
  near; the later presses let the run recover).
- the arm's task: sweep, pick_place or idle.

Expectations are the safety goals: ``protective_violations == 0`` and
``false_stops == 0``.  Nothing here looks at the pipeline: the generator
must never be tuned to make runs pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TASKS = ("sweep", "pick_place", "idle")
TASK_P = (0.5, 0.3, 0.2)
CAMERA_FAULT_KINDS = ("dropout", "freeze", "noise", "blackout")
LEG_KINDS = ("wander", "approach", "behind", "leave")
LEG_P = (0.45, 0.25, 0.2, 0.1)
EXPECT = ({"metric": "protective_violations", "eq": 0}, {"metric": "false_stops", "eq": 0})


@dataclass(frozen=True)
class GeneratorConfig:
    """What a campaign's scenarios may contain.

    room_size_m: the room (the arm's base at its centre); doors: the warning
        zones of the zone file one may enter through, as (xmin, ymin, xmax,
        ymax) boxes on the floor.
    """

    duration_s: float = 20.0
    fidelity: str = "detections"
    zones_ref: str = "../zones/lab.yaml"        # as written in the scenario file (relative to it)
    room_size_m: tuple[float, float, float] = (10.0, 10.0, 3.0)
    doors: tuple[tuple[float, float, float, float], ...] = ((-4.9, -1.0, -3.8, 1.0),)
    camera_names: tuple[str, ...] = ("left", "right")
    n_joints: int = 7
    max_people: int = 4
    max_speed_mps: float = 2.0
    wall_margin_m: float = 0.3
    min_start_radius_m: float = 1.0
    p_light: float = 0.25
    p_camera_fault: float = 0.3
    p_both_cameras: float = 0.15
    p_encoder_bias: float = 0.1
    p_short: float = 0.0
    short_height_m: tuple[float, float] = (0.9, 1.4)
    name_prefix: str = "c"


def run_seed(seed: int, index: int) -> np.random.SeedSequence:
    """The seed sequence of run ``index``: the same as
    ``SeedSequence(seed).spawn(index + 1)[index]``."""
    return np.random.SeedSequence(seed, spawn_key=(index,))


def short_seed(seed: int, index: int) -> np.random.SeedSequence:
    """The seed sequence of run ``index``'s short-people draws: a stream of
    its own (``run_seed``'s first child), so ``p_short`` changes no other draw."""
    return np.random.SeedSequence(seed, spawn_key=(index, 0))


def _r(v: float) -> float:
    return round(float(v), 3)


# ----------------------------------------------------------------------
# People
# ----------------------------------------------------------------------
def _inside(rng: np.random.Generator, cfg: GeneratorConfig, r_min: float) -> np.ndarray:
    hx, hy = cfg.room_size_m[0] / 2 - cfg.wall_margin_m, cfg.room_size_m[1] / 2 - cfg.wall_margin_m
    while True:
        p = rng.uniform([-hx, -hy], [hx, hy])
        if math.hypot(*p) >= r_min:
            return p


def _edge(rng: np.random.Generator, cfg: GeneratorConfig) -> np.ndarray:
    hx, hy = cfg.room_size_m[0] / 2 - cfg.wall_margin_m, cfg.room_size_m[1] / 2 - cfg.wall_margin_m
    side = int(rng.integers(4))
    s = rng.uniform(-1, 1)
    return np.array([[hx, s * hy], [-hx, s * hy], [s * hx, hy], [s * hx, -hy]][side])


def _door_outside(rng: np.random.Generator, cfg: GeneratorConfig) -> tuple[np.ndarray, np.ndarray]:
    """(a point outside the room beyond a door, the point just inside it)."""
    x0, y0, x1, y1 = cfg.doors[int(rng.integers(len(cfg.doors)))]
    hx, hy = cfg.room_size_m[0] / 2, cfg.room_size_m[1] / 2
    y = rng.uniform(y0 + 0.2, y1 - 0.2)
    x = rng.uniform(x0 + 0.2, x1 - 0.2)
    # the wall the door is on: the one it touches (x side by default)
    if abs(x0) >= hx - 0.5 or abs(x1) >= hx - 0.5:
        sx = -1.0 if x0 < 0 else 1.0
        return np.array([sx * (hx + 0.5), y]), np.array([x, y])
    sy = -1.0 if y0 < 0 else 1.0
    return np.array([x, sy * (hy + 0.5)]), np.array([x, y])


def _speed(rng: np.random.Generator, cfg: GeneratorConfig) -> float:
    if rng.random() < 0.15:
        return float(rng.uniform(1.6, cfg.max_speed_mps))
    return float(rng.uniform(0.4, 1.6))


def _leg(rng: np.random.Generator, cfg: GeneratorConfig, here: np.ndarray) -> tuple[str, list[np.ndarray]]:
    """One leg: its kind and the points it passes through after ``here``."""
    kind = LEG_KINDS[int(rng.choice(len(LEG_KINDS), p=LEG_P))]
    if kind == "wander":
        return kind, [_inside(rng, cfg, 0.0)]
    if kind == "approach":
        r, phi = rng.uniform(0.3, 1.6), rng.uniform(-math.pi, math.pi)
        return kind, [np.array([r * math.cos(phi), r * math.sin(phi)])]
    if kind == "behind":
        # an arc around the arm through phi0: 0 hides from the left camera (x=-0.35), pi from the right
        phi0 = (0.0 if rng.random() < 0.5 else math.pi) + rng.normal(0, math.radians(20))
        span = math.radians(rng.uniform(60, 180))
        r = rng.uniform(0.7, 2.0)
        direction = 1.0 if rng.random() < 0.5 else -1.0
        k = int(rng.integers(3, 6))
        phis = phi0 + direction * np.linspace(-span / 2, span / 2, k)
        pts = [np.array([r * math.cos(p), r * math.sin(p)]) for p in phis]
        return kind, pts
    # leave: through a door, or out at the nearest wall
    if rng.random() < 0.5:
        outside, inside = _door_outside(rng, cfg)
        return kind, [inside, outside]
    hx, hy = cfg.room_size_m[0] / 2, cfg.room_size_m[1] / 2
    p = _edge(rng, cfg)
    out = p * np.array([(hx + 0.5) / (hx - cfg.wall_margin_m), 1.0]) if abs(p[0]) > abs(p[1]) \
        else p * np.array([1.0, (hy + 0.5) / (hy - cfg.wall_margin_m)])
    return kind, [p, out]


def _person(rng: np.random.Generator, cfg: GeneratorConfig, i: int) -> tuple[dict, list[str]]:
    D = cfg.duration_s
    start = rng.random()
    if start < 0.15:
        outside, inside = _door_outside(rng, cfg)
        pts, t = [outside], float(rng.uniform(0, 0.4 * D))      # waits outside, then comes in
        path = [(0.0, outside)]
        if t > 0:
            path.append((t, outside))
        path.append((t + float(np.linalg.norm(inside - outside)) / _speed(rng, cfg), inside))
        tags = ["door"]
    elif start < 0.5:
        path, tags = [(0.0, _edge(rng, cfg))], ["edge"]
    else:
        path, tags = [(0.0, _inside(rng, cfg, cfg.min_start_radius_m))], ["inside"]
    left = False
    while path[-1][0] < D and not left:
        t, here = path[-1]
        kind, pts = _leg(rng, cfg, here)
        v = _speed(rng, cfg)
        for p in pts:
            t += max(float(np.linalg.norm(p - here)) / v, 0.05)
            path.append((t, p))
            here = p
        tags.append(kind + (" fast" if v > 1.6 else ""))
        left = kind == "leave"
        if not left and rng.random() < 0.35:
            path.append((t + float(rng.uniform(0.5, 4.0)), here))
    # waypoint times strictly increase (after rounding)
    out, last_t = [], -1.0
    for t, p in path:
        t = max(_r(t), _r(last_t + 0.001)) if out else _r(t)
        out.append({"t": t, "xy": [_r(p[0]), _r(p[1])]})
        last_t = t
    h = {"id": f"h{i + 1}", "height_m": _r(rng.uniform(1.5, 1.95)), "radius_m": _r(rng.uniform(0.18, 0.27)),
         "rgb": [int(c) for c in rng.integers(30, 231, 3)], "path": out}
    return h, tags


# ----------------------------------------------------------------------
# Lights, faults, resets
# ----------------------------------------------------------------------
def _lighting(rng: np.random.Generator, cfg: GeneratorConfig) -> tuple[list[dict], list[str]]:
    D = cfg.duration_s
    if rng.random() >= cfg.p_light or D < 6:
        return [], []
    t0 = float(rng.uniform(2.0, D - 4.0))
    level = _r(rng.uniform(0.05, 0.4))
    back = t0 + float(rng.uniform(1.0, 4.0))
    if rng.random() < 0.2:    # a slow ramp down and back (dusk, a cloud): no rebuild needed
        ramp = _r(rng.uniform(2.0, 4.0))
        return ([{"t": _r(t0), "level": level, "duration_s": ramp}, {"t": _r(t0 + ramp + 0.5), "level": 1.0,
                 "duration_s": ramp}], [f"light ramp {level:g}"])
    return [{"t": _r(t0), "level": level}, {"t": _r(back), "level": 1.0}], [f"light off {level:g}"]


def _faults(rng: np.random.Generator, cfg: GeneratorConfig) -> tuple[list[dict], list[dict], list[str]]:
    D = cfg.duration_s
    faults, ends, tags = [], [], []
    if rng.random() < cfg.p_camera_fault:
        kind = CAMERA_FAULT_KINDS[int(rng.integers(len(CAMERA_FAULT_KINDS)))]
        t = _r(rng.uniform(2.0, max(2.0, D - 3.0)))
        dur = _r(rng.uniform(0.3, 3.0))
        cams = list(cfg.camera_names) if rng.random() < cfg.p_both_cameras else \
            [cfg.camera_names[int(rng.integers(len(cfg.camera_names)))]]
        for c in cams:
            faults.append({"t": t, "camera": c, "kind": kind, "duration_s": dur})
        ends.append(t + dur)
        tags.append(f"{kind} {'+'.join(cams)} {dur:g}s")
    if rng.random() < cfg.p_encoder_bias:
        t = _r(rng.uniform(2.0, max(2.0, D - 3.0)))
        dur = _r(rng.uniform(1.0, 3.0))
        joint = int(rng.integers(1, cfg.n_joints + 1))
        value = _r(rng.choice([-1.0, 1.0]) * rng.uniform(2.0, 8.0))
        faults.append({"t": t, "kind": "encoder_bias", "joint": joint, "value_deg": value, "duration_s": dur})
        ends.append(t + dur)
        tags.append(f"encoder_bias j{joint} {value:g}deg")
    commands = []
    presses = sorted({_r(e + d) for e in ends for d in (float(rng.uniform(0.5, 1.0)), 2.0, 4.0)})
    for t in presses:
        if t < D:
            commands.append({"t": t, "command": "reset"})
    return faults, commands, tags


# ----------------------------------------------------------------------
def generate_scenario(seed: int, index: int, cfg: GeneratorConfig = GeneratorConfig()) -> dict:
    """The scenario document (plain dict, the schema of SPEC section 5) of
    run ``index`` of the campaign with ``seed``."""
    ss = run_seed(seed, index)
    rng = np.random.default_rng(ss)
    sim_seed = int(ss.generate_state(1)[0] & 0x7FFFFFFF)
    n_people = int(rng.integers(0, cfg.max_people + 1))
    short = np.random.default_rng(short_seed(seed, index))
    humans, tags = [], []
    for i in range(n_people):
        h, t = _person(rng, cfg, i)
        u, h_short = short.random(), short.uniform(*cfg.short_height_m)     # both drawn whatever p_short
        if u < cfg.p_short:
            h["height_m"] = _r(h_short)
            t = [f"short {h['height_m']:g} m"] + t
        humans.append(h)
        tags.append(f"{h['id']}: " + ", ".join(t))
    task = TASKS[int(rng.choice(len(TASKS), p=TASK_P))]
    lighting, ltags = _lighting(rng, cfg)
    faults, commands, ftags = _faults(rng, cfg)
    desc = f"Campaign {seed} run {index}: {n_people} people; arm {task}" + "".join(f"; {x}" for x in tags + ltags + ftags)
    doc = {"version": 1, "name": f"{cfg.name_prefix}{seed}-{index:04d}", "description": desc,
           "zones": cfg.zones_ref, "duration_s": _r(cfg.duration_s), "seed": sim_seed, "fidelity": cfg.fidelity,
           "room": {"size_m": [_r(v) for v in cfg.room_size_m]}, "arm": {"task": task}, "humans": humans,
           "lighting": lighting, "faults": faults, "commands": commands, "expect": [dict(e) for e in EXPECT]}
    return doc


# ----------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------
def _flow(v) -> str:
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_flow(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_flow(x) for x in v) + "]"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, int):
        return str(v)
    s = str(v)
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def scenario_yaml(doc: dict, header: str = "") -> str:
    """The scenario as YAML in the style of scenarios/*.yaml (block at the
    top level, one flow mapping per list item, a person's path one waypoint
    a line)."""
    lines = [f"# {line}" for line in header.splitlines()] if header else []
    for k, v in doc.items():
        if k == "humans":
            if not v:
                lines.append("humans: []")
                continue
            lines.append("humans:")
            for h in v:
                first = True
                for hk, hv in h.items():
                    lead = "  - " if first else "    "
                    first = False
                    if hk == "path":
                        lines.append(f"{lead}path:")
                        lines.extend(f"      - {_flow(w)}" for w in hv)
                    else:
                        lines.append(f"{lead}{hk}: {_flow(hv)}")
        elif isinstance(v, list):
            if not v:
                lines.append(f"{k}: []")
            else:
                lines.append(f"{k}:")
                lines.extend(f"  - {_flow(x)}" for x in v)
        else:
            lines.append(f"{k}: {_flow(v)}")
    return "\n".join(lines) + "\n"
