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
        self.sq: list[float] = []
        self.inside: list[bool] = []
        self.inside_zd: list[bool] = []
        self.frames = 0

    def add(self, truth: dict, tracks: tuple[Track, ...]) -> None:
        """truth: {object id: (x, y)} at the tracks' time."""
        objs = {k: np.asarray(v, float) for k, v in truth.items()
                if self.within is None or math.hypot(*v) <= self.within}
        hyps = [t for t in tracks if t.status in (TrackStatus.CONFIRMED, TrackStatus.COASTING)]
        ok = list(objs)
        D = np.full((len(ok), len(hyps)), np.nan)
        for i, k in enumerate(ok):
            for j, h in enumerate(hyps):
                d = float(np.linalg.norm(objs[k] - h.xy))
                if d <= self.max_d:
                    D[i, j] = d
        frame_id = self.acc.update(ok, [h.id for h in hyps], D)
        self.frames += 1
        ev = self.acc.mot_events.loc[frame_id]
        for _, row in ev[ev.Type.isin(["MATCH", "SWITCH"])].iterrows():
            h = next(t for t in hyps if t.id == row.HId)
            p = objs[row.OId]
            e = p - h.xy
            self.sq.append(float(e @ e))
            P = h.cov[:2, :2]
            self.inside.append(float(e @ np.linalg.solve(P, e)) <= 9.0)
            self.inside_zd.append(math.sqrt(float(e @ e)) <= h.z_d)

    def score(self) -> Score:
        mh = mm.metrics.create()
        s = mh.compute(self.acc, metrics=["recall", "num_switches", "num_objects", "num_matches"],
                       name="x")
        return Score(recall=float(s["recall"].iloc[0]), id_switches=int(s["num_switches"].iloc[0]),
                     rmse_m=math.sqrt(float(np.mean(self.sq))) if self.sq else math.inf,
                     frames=self.frames, objects=int(s["num_objects"].iloc[0]),
                     matches=int(s["num_matches"].iloc[0]),
                     coverage_3sigma=float(np.mean(self.inside)) if self.inside else 0.0,
                     coverage_zd=float(np.mean(self.inside_zd)) if self.inside_zd else 0.0)
