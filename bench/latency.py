"""Latency budget of the daemon's cycle: per stage and end to end (a benchmark, not a test).

    .venv/bin/python bench/latency.py [--quick] [--runs R] [--frames N] [--write-docs] [--profile]

Recording.  For each people count (0, 1, 5, 20) one sequence is rendered
with sim/ (sim.world.World, 15 fps, 640x480, the arm sweeping at full speed,
people walking seeded random paths between 1 m and 4.5 m of the base) from
eight up-looking fisheye cameras at once: the lab's two (x = -0.35 m "left",
x = +0.35 m "right", z = 0.45 m), two more on the y axis and four on the
diagonals.  The 1-, 2- and 4-camera configurations use the first 1, 2, 4 of
these, so every configuration sees the same frames.  The sequence (frames and
encoder readings) is kept in memory while its configurations are timed, then
dropped.

Timing.  For every (cameras, people) the recorded cycles are played into a
fresh ``safetyd.daemon.Daemon`` (the same class ``safetyd run`` drives)
through a playback Hardware: one cycle per frame time, every camera's frame
in every cycle, the encoders of that instant, an event log on disk with
fsync.  ``cv2.setNumThreads(1)`` and one BLAS thread: one core.  The first
``WARMUP`` cycles (the background model's initial window, 46 frames, plus a
few) are not timed.  Stages are timed by thin wrappers around the daemon's
stage objects (perception per camera, localisation, tracking update and
prediction, arm model, pose check, proximity and SSM inside the supervisor,
event log and command); "end to end" is ``Daemon.step`` from reading the
inputs to sending the command (wall clock; "end to end CPU" the same span's
CPU time), the latency a person's approach waits for; "whole cycle" adds the
work the daemon does after the command (the pose cross-check, whose result
enters the next cycle's decision).
Each configuration is run ``--runs`` times; the table shows the median over
runs of each run's median and p99.

Parallel cameras: the same cycles with ``perception_workers`` threads
(safetyd/perception/parallel.py) and with worker processes
(``perception_processes``, safetyd/perception/processes.py), speed-up =
serial / parallel end-to-end median, and a check that the decisions of both
are bit-identical to the serial run.

The last line is ``end to end, 2 cameras, 5 people: median M ms, p99 P ms``.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from safetyd.config import ZoneConfig, load_zones  # noqa: E402
from safetyd.types import Command, CommandMode, Frame, JointState  # noqa: E402

CAMERAS = (1, 2, 4, 8)
PEOPLE = (0, 1, 5, 20)
FPS = 15.0
WARMUP = 50                 # cycles not timed: the initial model's window (46 frames) and a few more
CAMERA_XY = ((-0.35, 0.0), (0.35, 0.0), (0.0, 0.35), (0.0, -0.35),
             (0.30, 0.30), (-0.30, 0.30), (-0.30, -0.30), (0.30, -0.30))
CAMERA_NAMES = ("left", "right", "c2", "c3", "c4", "c5", "c6", "c7")


# ----------------------------------------------------------------------
# recording
def zones_with(n_cameras: int) -> ZoneConfig:
    """The lab zone file with the first ``n_cameras`` of the eight bench cameras."""
    base = load_zones(str(ROOT / "zones" / "lab.yaml"))
    template = base.cameras[0]
    cams = [template.model_copy(update={"name": CAMERA_NAMES[i], "position_m": [CAMERA_XY[i][0], CAMERA_XY[i][1], 0.45]})
            for i in range(n_cameras)]
    return base.model_copy(update={"cameras": cams})


R_NEAR, R_FAR = 1.2, 4.8     # people walk between these distances from the base (uniform over the area)


def people(n: int, seed: int, duration_s: float):
    """n HumanSpecs walking seeded random paths (about 1 m/s) between waypoints spread uniformly
    over the annulus R_NEAR .. R_FAR around the base."""
    from sim.spec import HumanSpec
    rng = np.random.default_rng(seed)

    def waypoint():
        r, az = math.sqrt(rng.uniform(R_NEAR ** 2, R_FAR ** 2)), rng.uniform(-math.pi, math.pi)
        return np.array([r * math.cos(az), r * math.sin(az)])

    out = []
    for i in range(n):
        pts, t = [], 0.0
        xy = waypoint()
        while t <= duration_s + 1.0:
            pts.append((t, float(xy[0]), float(xy[1])))
            nxt = waypoint()
            t += float(np.linalg.norm(nxt - xy)) / rng.uniform(0.6, 1.4) + 1e-3
            xy = nxt
        rgb = tuple(int(v) for v in rng.integers(30, 220, size=3))
        out.append(HumanSpec(f"h{i}", height_m=float(rng.uniform(1.55, 1.9)), radius_m=0.22, rgb=rgb, path=tuple(pts)))
    return tuple(out)


@dataclass
class Recording:
    n_people: int
    frames: list[dict[str, Frame]]     # per cycle: camera name -> frame
    joints: list[JointState]           # per cycle: the encoder reading at the frame time
    render_s: float


def record(n_people: int, n_cycles: int, seed: int = 11) -> Recording:
    """Render ``n_cycles`` frame times of all eight cameras with ``n_people`` walking."""
    from sim.spec import WorldSpec
    from sim.world import World
    zones = zones_with(len(CAMERA_NAMES))
    spec = WorldSpec(zones=zones, humans=people(n_people, seed + n_people, n_cycles / FPS), arm_task="sweep",
                     seed=seed, frame_rate_hz=FPS)
    t0 = time.perf_counter()
    world = World(spec)
    frames, joints = [], []
    try:
        world.enable_frames(True)
        for k in range(1, n_cycles + 1):             # frame 0 is captured by the first physics step
            world.apply(Command(world.t, CommandMode.MOVE, 1.0))
            world.step_to(k / FPS)
            caps = world.take_captures()
            frames.append({c.frame.camera: c.frame for c in caps})
            joints.append(world.joint_state())
    finally:
        world.close()
    return Recording(n_people, frames, joints, time.perf_counter() - t0)


def cached_record(n_people: int, n_cycles: int, cache: str | None) -> Recording:
    """``record``, or its pickle from a previous run in ``cache`` (development only)."""
    if cache is None:
        return record(n_people, n_cycles)
    import pickle
    path = Path(cache) / f"latency-{n_people}-{n_cycles}-{R_NEAR}-{R_FAR}.pkl"
    if path.exists():
        with open(path, "rb") as f:
            return Recording(*pickle.load(f))
    rec = record(n_people, n_cycles)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        pickle.dump((rec.n_people, rec.frames, rec.joints, rec.render_s), f, protocol=5)
    return rec


class Playback:
    """Hardware protocol over a Recording, for a subset of its cameras."""

    def __init__(self, rec: Recording, cameras: tuple[str, ...]):
        self.rec = rec
        self.camera_names = cameras
        self.k = -1
        self.sent: list[Command] = []

    def read_frames(self) -> list[Frame]:
        f = self.rec.frames[self.k]
        return [f[n] for n in self.camera_names if n in f]

    def read_joints(self) -> JointState:
        return self.rec.joints[self.k]

    def send(self, command: Command) -> None:
        self.sent_at = (time.perf_counter(), time.thread_time())      # the end of "end to end"
        self.sent.append(command)


class PlaybackClock:
    def __init__(self, hw: Playback):
        self.hw = hw

    def now(self) -> float:
        return self.hw.rec.joints[max(self.hw.k, 0)].stamp


# ----------------------------------------------------------------------
# timing
STAGES = ("perception/camera", "localisation", "tracking", "arm model", "line of sight + unseen space",
          "pose check", "proximity", "SSM + state machine", "event log + command", "end to end", "end to end CPU", "whole cycle")


class StageTimer:
    """Sums wall time per stage over one cycle (perf_counter around the wrapped call)."""

    def __init__(self):
        self.cycle: dict[str, float] = {}

    def wrap(self, name: str, fn):
        cycle = self.cycle
        clock = time.perf_counter

        def timed(*a, **kw):
            t0 = clock()
            try:
                return fn(*a, **kw)
            finally:
                cycle[name] = cycle.get(name, 0.0) + (clock() - t0)
        return timed


def instrument(daemon, timer: StageTimer) -> None:
    """Wrap the daemon's stage objects (instance attributes only; the classes are untouched)."""
    for p in daemon.perception.values():
        p.process = timer.wrap("perception", p.process)
    daemon.localiser.locate = timer.wrap("localisation", daemon.localiser.locate)
    daemon.tracker.update = timer.wrap("tracking", daemon.tracker.update)
    daemon.tracker.tracks_at = timer.wrap("tracking", daemon.tracker.tracks_at)
    daemon.arm.link_states = timer.wrap("arm model", daemon.arm.link_states)
    daemon.line_of_sight.update = timer.wrap("line of sight + unseen space", daemon.line_of_sight.update)
    if daemon.unseen_space is not None:
        for name in ("update", "virtual_people"):
            setattr(daemon.unseen_space, name, timer.wrap("line of sight + unseen space",
                                                          getattr(daemon.unseen_space, name)))
    daemon._check_pose = timer.wrap("pose check", daemon._check_pose)
    daemon._decide = timer.wrap("supervisor", daemon._decide)
    daemon.log.write_all = timer.wrap("event log + command", daemon.log.write_all)
    daemon.hw.send = timer.wrap("event log + command", daemon.hw.send)


class _ModulePatch:
    """Times proximity.compute (called inside Supervisor.step) in this process only."""

    def __init__(self, timer: StageTimer):
        from safetyd import proximity
        self.mod, self.orig = proximity, proximity.compute
        proximity.compute = timer.wrap("proximity", self.orig)

    def undo(self) -> None:
        self.mod.compute = self.orig


@dataclass
class RunResult:
    stages: dict[str, np.ndarray]      # stage -> (timed cycles,) seconds
    decisions: list[tuple]             # every cycle's decision (for the parallel identity check)
    states: dict[str, int]             # timed cycles per state
    internal_errors: int               # internal_error fault events in the timed cycles (FAULT then latches)
    ready: float                       # share of the timed camera frames whose model was ready
    tracks: float                      # mean confirmed tracks per timed cycle
    blobs: float                       # mean blobs per camera per timed cycle


def run_config(rec: Recording, n_cameras: int, workers: int = 1, stages: bool = True,
               zones: ZoneConfig | None = None, processes: bool = False) -> RunResult:
    """One pass of the recorded cycles through a fresh Daemon; times of the timed cycles."""
    from safetyd.daemon import Daemon
    from safetyd.eventlog import EventLog
    cfg = zones if zones is not None else zones_with(n_cameras)
    hw = Playback(rec, tuple(c.name for c in cfg.cameras))
    clock = PlaybackClock(hw)
    tmp = tempfile.TemporaryDirectory(prefix="safetyd-latency-")
    log = EventLog(Path(tmp.name) / "events.jsonl")
    daemon = Daemon(cfg, hw, clock, log, perception_workers=workers, perception_processes=processes)
    timer = StageTimer()
    patch = None
    if stages:
        instrument(daemon, timer)
        patch = _ModulePatch(timer)
    rows: dict[str, list[float]] = {s: [] for s in STAGES}
    decisions, states, errors = [], {}, 0
    n_tracks, n_blobs, n_ready = [], [], []
    try:
        for k in range(len(rec.frames)):
            hw.k = k
            timer.cycle.clear()
            c0, t0 = time.thread_time(), time.perf_counter()
            res = daemon.step()
            t_whole = time.perf_counter() - t0
            t_cycle, c_cycle = hw.sent_at[0] - t0, hw.sent_at[1] - c0
            decisions.append((res.now, res.state.name, res.reason, res.command, res.separation_m,
                              res.protective_distance_m, tuple((t.id, float(t.xy[0]), float(t.xy[1])) for t in res.tracks),
                              res.outputs))
            if k < WARMUP:
                continue
            states[res.state.name] = states.get(res.state.name, 0) + 1
            errors += sum(e.reason == "internal_error" for e in res.events)
            n_ready.extend(o.health.ready for o in res.outputs)
            n_tracks.append(sum(t.status.value == "confirmed" for t in res.tracks))
            n_blobs.append(np.mean([len(o.blobs) for o in res.outputs]) if res.outputs else 0.0)
            c = timer.cycle
            rows["perception/camera"].append(c.get("perception", 0.0) / len(cfg.cameras))
            for s in ("localisation", "tracking", "arm model", "line of sight + unseen space", "pose check", "proximity",
                      "event log + command"):
                rows[s].append(c.get(s, 0.0))
            rows["SSM + state machine"].append(c.get("supervisor", 0.0) - c.get("proximity", 0.0))
            rows["end to end"].append(t_cycle)
            rows["end to end CPU"].append(c_cycle)
            rows["whole cycle"].append(t_whole)
    finally:
        if patch is not None:
            patch.undo()
        daemon._perception_pool.close()
        log.close()
        tmp.cleanup()
    return RunResult({s: np.array(v) for s, v in rows.items()}, decisions, states, errors,
                     float(np.mean(n_ready)) if n_ready else 0.0, float(np.mean(n_tracks)) if n_tracks else 0.0, float(np.mean(n_blobs)) if n_blobs else 0.0)


def summarise(runs: list[RunResult], stage: str) -> tuple[float, float]:
    """(median over runs of the run's median, median over runs of the run's p99), ms."""
    med = [float(np.median(r.stages[stage])) * 1e3 for r in runs]
    p99 = [float(np.percentile(r.stages[stage], 99)) * 1e3 for r in runs]
    return float(np.median(med)), float(np.median(p99))


# ----------------------------------------------------------------------
# pixels: the same recording scaled, for perception cost against image size
def scaled(rec: Recording, names: tuple[str, ...], f: float) -> tuple[Recording, ZoneConfig]:
    """The recording's frames resized by f (INTER_AREA / INTER_LINEAR) and a zone file whose cameras
    have the scaled intrinsics (image size, principal point, radius)."""
    cfg = zones_with(len(names))
    cams = [c.model_copy(update={"image_size": [round(c.image_size[0] * f), round(c.image_size[1] * f)],
                                 "center_px": [c.center_px[0] * f, c.center_px[1] * f],
                                 "radius_px": c.radius_px * f}) for c in cfg.cameras]
    interp = cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR
    frames = []
    for fr in rec.frames:
        out = {}
        for n in names:
            src = fr[n]
            img = cv2.resize(src.image, (cams[0].image_size[0], cams[0].image_size[1]), interpolation=interp)
            out[n] = Frame(src.camera, src.seq, src.stamp, img)
        frames.append(out)
    return Recording(rec.n_people, frames, rec.joints, 0.0), cfg.model_copy(update={"cameras": cams})


# ----------------------------------------------------------------------
# report
def fmt(m: float, p: float) -> str:
    return f"{m:.2f} / {p:.2f}"


def stage_table(results: dict[tuple[int, int], list[RunResult]]) -> list[str]:
    cols = [s for s in STAGES]
    lines = ["| cameras | people | " + " | ".join(cols) + " | cameras ready | tracks | states (timed cycles, run 1) |",
             "|---:|---:|" + "---:|" * len(cols) + "---:|---:|---|"]
    for (nc, npp), runs in sorted(results.items()):
        cells = [fmt(*summarise(runs, s)) for s in cols]
        r0 = runs[0]
        st = ", ".join(f"{k} {v}" for k, v in sorted(r0.states.items()))
        if r0.internal_errors:
            st += f" ({r0.internal_errors} internal_error fault event{'s' if r0.internal_errors > 1 else ''}, then latched)"
        lines.append(f"| {nc} | {npp} | " + " | ".join(cells) + f" | {r0.ready:.0%} | {r0.tracks:.1f} | {st} |")
    return lines


def fit_line(x, y) -> tuple[float, float, float]:
    """Least squares y = a + b x; returns (a, b, R^2)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    A = np.column_stack([np.ones_like(x), x])
    (a, b), *_ = np.linalg.lstsq(A, y, rcond=None)
    ss = float(((y - y.mean()) ** 2).sum())
    r2 = 1.0 - float(((y - (a + b * x)) ** 2).sum()) / ss if ss > 0 else 1.0
    return float(a), float(b), r2


def plot(results, path: Path, pixels: list[tuple[int, float, float]]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 4 if pixels else 3, figsize=(20 if pixels else 15, 4.2))
    for npp in PEOPLE:
        xs = [nc for nc in CAMERAS if (nc, npp) in results]
        ax[0].plot(xs, [summarise(results[(nc, npp)], "end to end")[0] for nc in xs], "o-", label=f"{npp} people")
        ax[0].plot(xs, [summarise(results[(nc, npp)], "end to end")[1] for nc in xs], ":", color=ax[0].lines[-1].get_color())
    ax[0].set(xlabel="cameras", ylabel="ms per cycle", title="end to end (solid: median, dotted: p99)")
    ax[0].axhline(5.0, color="k", lw=0.8, ls="--")
    ax[0].legend()
    stages = [s for s in STAGES if s not in ("end to end", "end to end CPU", "whole cycle")]
    for nc in CAMERAS:
        xs = [npp for npp in PEOPLE if (nc, npp) in results]
        ax[1].plot(xs, [summarise(results[(nc, npp)], "end to end")[0] for npp in xs], "o-", label=f"{nc} cameras")
    ax[1].set(xlabel="people", ylabel="ms per cycle", title="end to end median against people")
    ax[1].legend()
    if (2, 5) in results:
        per = [summarise(results[(2, 5)], s)[0] * (2 if s == "perception/camera" else 1) for s in stages]
        labels = ["perception (2 cams)" if s == "perception/camera" else s for s in stages]
        ax[2].barh(labels[::-1], per[::-1])
        ax[2].set(xlabel="ms (median)", title="2 cameras, 5 people: where the cycle goes")
    if pixels:
        ax[3].plot([p[0] / 1e6 for p in pixels], [p[1] for p in pixels], "o-", label="median")
        ax[3].plot([p[0] / 1e6 for p in pixels], [p[2] for p in pixels], "o:", label="p99")
        ax[3].set(xlabel="megapixels per frame", ylabel="ms per camera", title="perception against image size",
                  xlim=(0, None), ylim=(0, None))
        ax[3].legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_docs(path: Path, block: str) -> None:
    begin, end = "<!-- bench/latency.py: begin -->", "<!-- bench/latency.py: end -->"
    text = path.read_text() if path.exists() else f"# Performance\n\n{begin}\n{end}\n"
    i, j = text.index(begin) + len(begin), text.index(end)
    path.write_text(text[:i] + "\n" + block.rstrip() + "\n" + text[j:])


def profile(rec: Recording, n_cameras: int, top: int = 30) -> str:
    """cProfile of the timed cycles of one configuration (serial), top functions by own time."""
    import cProfile
    import io
    import pstats
    from safetyd.daemon import Daemon
    from safetyd.eventlog import EventLog
    cfg = zones_with(n_cameras)
    hw = Playback(rec, CAMERA_NAMES[:n_cameras])
    with tempfile.TemporaryDirectory() as tmp, EventLog(Path(tmp) / "e.jsonl") as log:
        d = Daemon(cfg, hw, PlaybackClock(hw), log)
        pr = cProfile.Profile()
        for k in range(len(rec.frames)):
            hw.k = k
            if k >= WARMUP:
                pr.enable()
            d.step()
            if k >= WARMUP:
                pr.disable()
    out = io.StringIO()
    st = pstats.Stats(pr, stream=out)
    st.sort_stats("tottime").print_stats(top)
    st.sort_stats("cumulative").print_stats(top)
    return out.getvalue()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="30 timed cycles, one run, parallel check at 2 cameras only")
    ap.add_argument("--frames", type=int, default=None, help="timed cycles per configuration (default 100, quick 30)")
    ap.add_argument("--runs", type=int, default=None, help="runs per configuration (default 3, quick 1)")
    ap.add_argument("--workers", type=int, default=2, help="threads for the parallel-cameras runs")
    ap.add_argument("--write-docs", action="store_true", help="write the tables into docs/performance.md and the plot")
    ap.add_argument("--profile", action="store_true", help="also print a cProfile of 2 cameras, 5 people")
    ap.add_argument("--cache", default=None, help="keep the rendered recordings in this folder (development)")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    n_timed = args.frames or (30 if args.quick else 100)
    runs = args.runs or (1 if args.quick else 3)
    par_cams = (2,) if args.quick else (2, 4, 8)
    load0 = os.getloadavg()
    t_start = time.perf_counter()
    results: dict[tuple[int, int], list[RunResult]] = {}
    parallel: dict[tuple[int, int], tuple[list[float], list[float], list[float], bool]] = {}
    pixels: list[tuple[int, float, float]] = []
    prof = ""
    render_s = 0.0
    for npp in PEOPLE:
        rec = cached_record(npp, WARMUP + n_timed, args.cache)
        render_s += rec.render_s
        print(f"rendered {npp} people: {len(rec.frames)} cycles x 8 cameras in {rec.render_s:.1f} s", file=sys.stderr)
        for r in range(runs):                     # runs interleaved across configurations: load hits all alike
            for nc in CAMERAS:
                results.setdefault((nc, npp), []).append(run_config(rec, nc))
        if npp == 5 or (args.quick and npp == 5):
            for nc in par_cams:
                ser, par, prc, same = [], [], [], True
                for r in range(runs):
                    a = run_config(rec, nc, workers=1, stages=False)
                    b = run_config(rec, nc, workers=args.workers, stages=False)
                    c = run_config(rec, nc, workers=args.workers, stages=False, processes=True)
                    ser.append(float(np.median(a.stages["end to end"])) * 1e3)
                    par.append(float(np.median(b.stages["end to end"])) * 1e3)
                    prc.append(float(np.median(c.stages["end to end"])) * 1e3)
                    # compared as text (repr is exact for floats): a NaN field (an unknown Blob.half_width)
                    # is equal to itself only as text once it has crossed a process boundary
                    same &= repr(a.decisions) == repr(b.decisions) == repr(c.decisions)
                parallel[(nc, npp)] = (ser, par, prc, same)
            if not args.quick:
                for f in (0.5, 1.0, 1.5):
                    srec, scfg = scaled(rec, CAMERA_NAMES[:2], f)
                    rs = [run_config(srec, 2, zones=scfg) for _ in range(runs)]
                    pixels.append((scfg.cameras[0].image_size[0] * scfg.cameras[0].image_size[1],
                                   *summarise(rs, "perception/camera")))
            if args.profile:
                prof = profile(rec, 2)
        del rec
    load1 = os.getloadavg()
    wall = time.perf_counter() - t_start

    lines = [f"`{' '.join(['.venv/bin/python', 'bench/latency.py'] + (argv if argv is not None else sys.argv[1:]))}`: "
             f"{n_timed} timed cycles per configuration after {WARMUP} warm-up cycles, {runs} run(s), "
             f"cv2.setNumThreads(1); machine load average {load0[0]:.1f} at the start, {load1[0]:.1f} at the end "
             f"({os.cpu_count()} cores); {wall:.0f} s in all ({render_s:.0f} s rendering).", "",
             "Per stage, ms, `median / p99` (median over runs of each run's median and p99); "
             "perception is per camera, every other stage per cycle; `end to end` is from reading the inputs to sending "
             "the command, `end to end CPU` the same span's CPU time, `whole cycle` adds the pose check that runs after "
             "the command:", ""]
    lines += stage_table(results)
    lines += ["", "Growth (end-to-end median, least squares over the table):", ""]
    for npp in PEOPLE:
        xs = [nc for nc in CAMERAS if (nc, npp) in results]
        a, b, r2 = fit_line(xs, [summarise(results[(nc, npp)], "end to end")[0] for nc in xs])
        lines.append(f"- {npp} people: {a:.2f} ms + {b:.2f} ms per camera (R^2 {r2:.3f})")
    for nc in CAMERAS:
        xs = [npp for npp in PEOPLE if (nc, npp) in results]
        a, b, r2 = fit_line(xs, [summarise(results[(nc, npp)], "end to end")[0] for npp in xs])
        lines.append(f"- {nc} cameras: {a:.2f} ms + {b:.3f} ms per person (R^2 {r2:.3f})")
    if pixels:
        a, b, r2 = fit_line([p[0] for p in pixels], [p[1] for p in pixels])
        lines += ["", "Perception per camera against image size (2 cameras, 5 people, the recording resized):", "",
                  "| pixels | median ms | p99 ms |", "|---:|---:|---:|"]
        lines += [f"| {p} | {m:.2f} | {q:.2f} |" for p, m, q in pixels]
        lines += ["", f"Fit: {a:.2f} ms + {b * 1e6:.2f} ms per megapixel (R^2 {r2:.3f})."]
    if parallel:
        lines += ["", f"Cameras in parallel, {args.workers} lanes: threads (`Daemon(perception_workers={args.workers})`) "
                  f"and processes (`perception_processes=True`: this process and {args.workers - 1} worker(s)), "
                  "5 people, end-to-end median ms per run:", "",
                  "| cameras | serial | threads | speed-up | processes | speed-up | decisions identical |",
                  "|---:|---|---|---:|---|---:|---|"]
        for (nc, npp), (ser, par, prc, same) in sorted(parallel.items()):
            sp = float(np.median(ser)) / float(np.median(par))
            sq = float(np.median(ser)) / float(np.median(prc))
            lines.append(f"| {nc} | {', '.join(f'{v:.2f}' for v in ser)} | {', '.join(f'{v:.2f}' for v in par)} | "
                         f"{sp:.2f} | {', '.join(f'{v:.2f}' for v in prc)} | {sq:.2f} | {'yes' if same else 'NO'} |")
    block = "\n".join(lines)
    print(block)
    if prof:
        print("\n" + prof)
    if args.write_docs:
        img = ROOT / "docs" / "img" / "latency.png"
        plot(results, img, pixels)
        write_docs(ROOT / "docs" / "performance.md", block + "\n\n![latency](img/latency.png)\n")
        print(f"wrote docs/performance.md and {img.relative_to(ROOT)}", file=sys.stderr)
    m, p = summarise(results[(2, 5)], "end to end")
    print(f"end to end, 2 cameras, 5 people: median {m:.2f} ms, p99 {p:.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
