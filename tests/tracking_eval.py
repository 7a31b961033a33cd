"""Test helper: score tracks against true positions with motmetrics.

Distances are plain floor-plane distances (motmetrics' IoU helper breaks on
numpy 2); a pair farther apart than ``max_d_m`` cannot match.  Only
confirmed and coasting tracks are hypotheses (tentative ones are not yet
claimed to be people).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import motmetrics as mm
import numpy as np

from safetyd.types import Track, TrackStatus


@dataclass
class Score:
    recall: float
    id_switches: int
    rmse_m: float
    frames: int
    objects: int
    matches: int
    coverage_3sigma: float          # matched truths inside the track's 3-sigma ellipse
    coverage_zd: float              # matched truths within Z_d of the track
    per_object_recall: dict = field(default_factory=dict)

    def line(self) -> str:
        return (f"recall={self.recall:.3f} id_switches={self.id_switches} rmse={self.rmse_m:.3f} m "
                f"cover3sigma={self.coverage_3sigma:.3f} coverZd={self.coverage_zd:.3f} "
                f"(frames={self.frames}, objects={self.objects})")


class Scorer:
    def __init__(self, max_d_m: float = 1.0, within_m: float | None = None):
        self.acc = mm.MOTAccumulator(auto_id=True)
        self.max_d = max_d_m
        self.within = within_m
        self.frames: list[tuple[dict, dict]] = []     # per frame: truths {oid: xy}, hyps {hid: Track}
        self._oid: dict = {}

    def add(self, truth: dict, tracks: tuple[Track, ...]) -> None:
        """truth: {object id: (x, y)} at the tracks' time."""
        objs = {self._oid.setdefault(k, len(self._oid) + 1): np.asarray(v, float) for k, v in truth.items()
                if self.within is None or math.hypot(*v) <= self.within}
        hyps = {t.id: t for t in tracks if t.status in (TrackStatus.CONFIRMED, TrackStatus.COASTING)}
        D = np.full((len(objs), len(hyps)), np.nan)
        for i, p in enumerate(objs.values()):
            for j, h in enumerate(hyps.values()):
                d = float(np.linalg.norm(p - h.xy))
                if d <= self.max_d:
                    D[i, j] = d
        self.acc.update(list(objs), list(hyps), D)
        self.frames.append((objs, hyps))

    def score(self) -> Score:
        mh = mm.metrics.create()
        s = mh.compute(self.acc, metrics=["recall", "num_switches", "num_objects", "num_matches"],
                       name="x")
        ev = self.acc.mot_events
        ev = ev[ev.Type.isin(["MATCH", "SWITCH"])]
        sq, inside, inside_zd = [], [], []
        for (frame, _), row in ev.iterrows():
            objs, hyps = self.frames[frame]
            h = hyps[int(row.HId)]
            e = objs[int(row.OId)] - h.xy
            sq.append(float(e @ e))
            inside.append(float(e @ np.linalg.solve(h.cov[:2, :2], e)) <= 9.0)
            inside_zd.append(math.sqrt(float(e @ e)) <= h.z_d)
        return Score(recall=float(s["recall"].iloc[0]), id_switches=int(s["num_switches"].iloc[0]),
                     rmse_m=math.sqrt(float(np.mean(sq))) if sq else math.inf,
                     frames=len(self.frames), objects=int(s["num_objects"].iloc[0]),
                     matches=int(s["num_matches"].iloc[0]),
                     coverage_3sigma=float(np.mean(inside)) if inside else 0.0,
                     coverage_zd=float(np.mean(inside_zd)) if inside_zd else 0.0)


# ----------------------------------------------------------------------
# runs on the simulator's ``detections`` fidelity
@dataclass
class SimRun:
    score: Score
    history: list           # [(t, {person id: (x, y)}, tracks, number of blobs this cycle)]
    tracker: object
    cameras: list


def run_sim(zones_path: str, humans, duration_s: float, *, seed: int = 0, cfg=None,
            cycle_hz: float = 30.0, within_m: float | None = 5.0, max_d_m: float = 1.0,
            arm_task="sweep", score_from_s: float = 1.5, faults=(), detection_noise=None,
            pass_now: bool = True) -> SimRun:
    """World + sim.detections -> Localiser -> Tracker, scored every cycle
    against the world's true positions (people inside the room)."""
    from safetyd.camera import FisheyeCamera
    from safetyd.config import load_zones
    from safetyd.localisation import Localiser
    from safetyd.tracking import Tracker
    from safetyd.types import Command, CommandMode
    from sim.detections import SimDetections
    from sim.spec import DetectionNoise, WorldSpec
    from sim.world import World

    zones = load_zones(zones_path)
    cfg = cfg or zones.tracking
    spec = WorldSpec(zones=zones, humans=tuple(humans), arm_task=arm_task, seed=seed,
                     faults=tuple(faults), detection_noise=detection_noise or DetectionNoise())
    world = World(spec)
    try:
        det = SimDetections(world)
        cams = [FisheyeCamera.from_config(c) for c in zones.cameras]
        loc = Localiser(cams, cfg)
        trk = Tracker(cfg, room_size_m=spec.room_size_m)
        sc = Scorer(max_d_m=max_d_m, within_m=within_m)
        history = []
        n = int(round(duration_s * cycle_hz))
        for k in range(1, n + 1):
            t = k / cycle_hz
            world.apply(Command(stamp=t, mode=CommandMode.MOVE, speed_scale=1.0))
            world.step_to(t)
            blobs = [b for o in det.read_perception() for b in o.blobs]
            trk.update(loc.locate(blobs), now=t if pass_now else None)
            tracks = trk.tracks_at(t)
            # the people's true positions (world.ground_truth() would also compute the arm's links)
            truth = {b.spec.id: (float(b.xy[0]), float(b.xy[1])) for b in world.people.bodies if b.in_room}
            history.append((t, truth, tracks, len(blobs)))
            if t >= score_from_s:
                sc.add(truth, tracks)
        return SimRun(sc.score(), history, trk, cams)
    finally:
        world.close()
