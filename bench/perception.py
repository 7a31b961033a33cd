"""Benchmark: this perception pipeline against OpenCV's background subtractors.

    .venv/bin/python bench/perception.py [--frames-scale S]

Renders three 640x480 sequences with sim/ (tests/perception_scenes.py):
``steady`` (two people walking, the arm sweeping), ``light`` (one person, the
light switched off 1.0 -> 0.35 at 5 s and on again at 9 s, a second person
walking in at 11 s) and ``frame0`` (two people in view from the first frame,
one standing still for 2.5 s).  On the same frames, in one process, with
``cv2.setNumThreads(1)``, it runs

- ``safetyd``: CameraPerception.process (the whole pipeline: ROI, arm mask,
  model, classification, frame level, morphology, components, ghost test,
  panorama patterns and matching),
- ``MOG2`` and ``MOG2-noshadow``: cv2.createBackgroundSubtractorMOG2() with
  its defaults, and with detectShadows=False (``apply`` only),
- ``KNN`` and ``KNN-noshadow``: the same for cv2.createBackgroundSubtractorKNN().

Timing: each method runs over the whole sequence in a pass of its own, and
the passes are repeated ``--rounds`` times (default 3) in a rotating order, so
that drifting machine load hits every method alike; the medians are over all
rounds.  Each method so runs as it would alone, with its own state in the
caches.  ``--interleave`` runs the methods frame by frame instead (the
layout of this script before 2026-12-19): then the four peers' per-pixel
models (MOG2 keeps ~30 MB for 640x480, KNN more; this machine's L3 is 32 MB)
evict this pipeline's model from the caches before every frame, and its
time includes misses it does not have in the daemon (docs/perception.md).
Scoring uses the first round's masks, outside the timed calls.  The peers' masks (255 = foreground; shadows, 127, count as
background) are given our ROI and our arm mask for free before scoring, so
the F-measure compares background subtraction, not egomotion.  F is pooled
over the frames from ``SCORE_FROM`` on (our initial window), against the
simulator's person masks.  "recover" is the number of frames after a light
step until the F-measure of a frame is back at 0.80 or more.

The last line is ``time ratio vs MOG2: R``: our median time per frame over
MOG2's (defaults), same frames, same process.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import perception_scenes as ps  # noqa: E402

from safetyd.camera.fisheye import FisheyeCamera  # noqa: E402
from safetyd.perception import CameraPerception  # noqa: E402

SCORE_FROM = 46
SEQUENCES = ("steady", "light", "frame0")
PEERS = {
    "MOG2": lambda: cv2.createBackgroundSubtractorMOG2(),
    "MOG2-noshadow": lambda: cv2.createBackgroundSubtractorMOG2(detectShadows=False),
    "KNN": lambda: cv2.createBackgroundSubtractorKNN(),
    "KNN-noshadow": lambda: cv2.createBackgroundSubtractorKNN(detectShadows=False),
}
METHODS = ("safetyd",) + tuple(PEERS)


def run_sequence(scene: ps.Scene, rounds: int = 3, interleave: bool = False):
    cam = FisheyeCamera.from_config(scene.camera_config)
    times = {m: [] for m in METHODS}
    masks = {m: [] for m in METHODS}                     # per frame, from the first round
    usable: list[np.ndarray] = []                        # per frame, our ROI less our arm mask: the peers' scoring area
    ours = None
    for r in range(rounds):
        keep = (masks, usable) if r == 0 else None
        if interleave:
            ours = _one_round(scene, cam, list(METHODS), times, keep)
        else:
            k = r % len(METHODS)                                 # rotate: each method goes first in turn; round 0
            for m in METHODS[k:] + METHODS[:k]:                  # starts with ours, whose masks the peers need
                ours = _one_round(scene, cam, [m], times, keep) or ours
    counts = {m: np.zeros(3) for m in METHODS}            # tp, fp, fn pooled
    per_frame_f = {m: [] for m in METHODS}
    for k, truth in enumerate(scene.masks):
        for name in METHODS:
            pred = masks[name][k]
            tp = np.count_nonzero(pred & truth)
            fp = np.count_nonzero(pred & ~truth)
            fn = np.count_nonzero(~pred & truth)
            per_frame_f[name].append(2 * tp / max(2 * tp + fp + fn, 1) if tp + fp + fn else 1.0)
            if k >= SCORE_FROM:
                counts[name] += (tp, fp, fn)
    f = {m: 2 * c[0] / max(2 * c[0] + c[1] + c[2], 1) for m, c in counts.items()}
    steps = [k for k in range(1, len(scene.light)) if abs(scene.light[k] - scene.light[k - 1]) > 0.2]
    recover = {}
    for m in METHODS:
        rec = []
        for s in steps:
            r = next((j - s for j in range(s, len(scene)) if per_frame_f[m][j] >= 0.8), None)
            rec.append(r)
        recover[m] = rec
    return f, recover, times, ours


def _one_round(scene: ps.Scene, cam: FisheyeCamera, methods: list[str], times: dict, keep: tuple | None):
    """One pass over the sequence with ``methods`` (fresh instances), frame
    by frame in that order; appends each call's time to ``times``.  With
    ``keep`` = (masks, usable), also each frame's mask (H, W) bool: ours, and
    our ROI less our arm mask into ``usable``; the peers' masks are taken on
    ``usable`` (so ours must have run first, in this round or this frame).
    Returns our CameraPerception if it ran, else None."""
    ours = CameraPerception(cam, scene.perception_config) if "safetyd" in methods else None
    peers = {m: PEERS[m]() for m in methods if m != "safetyd"}
    roi_full = ours.roi.to_full(ours.roi.mask, (cam.height, cam.width)) if ours is not None else None
    for k, (frame, links) in enumerate(zip(scene.frames, scene.links)):
        for m in methods:
            if m == "safetyd":
                t0 = time.perf_counter()
                ours.process(frame, links)
                times[m].append(time.perf_counter() - t0)
                if keep is not None:
                    keep[0][m].append(ours.last_foreground)
                    keep[1].append(roi_full & ~ours.last_arm_mask)
            else:
                t0 = time.perf_counter()
                out = peers[m].apply(frame.image)
                times[m].append(time.perf_counter() - t0)
                if keep is not None:
                    keep[0][m].append((out == 255) & keep[1][k])
    return ours


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3, help="timed passes over each sequence per method (default 3)")
    ap.add_argument("--interleave", action="store_true",
                    help="run the methods frame by frame, as before 2026-12-19 (each evicts the others' caches)")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    all_times = {m: [] for m in METHODS}
    table = []
    for name in SEQUENCES:
        scene = ps.render_scene(name)
        f, recover, times, ours = run_sequence(scene, args.rounds, args.interleave)
        for m in METHODS:
            all_times[m].extend(times[m])
        table.append((name, f, recover, ours.light_changes))
        print(f"rendered and ran {name}: {len(scene)} frames, light changes detected: {ours.light_changes}",
              file=sys.stderr)
    print("| method | F steady | F light | F frame0 | recover after light steps (frames) | median ms | p99 ms |")
    print("|---|---|---|---|---|---|---|")
    for m in METHODS:
        fs = {name: f[m] for name, f, _, _ in table}
        rec = next(r[m] for name, _, r, _ in table if name == "light")
        rec_s = ", ".join("never" if r is None else str(r) for r in rec)
        t = np.array(all_times[m]) * 1e3
        print(f"| {m} | {fs['steady']:.3f} | {fs['light']:.3f} | {fs['frame0']:.3f} | {rec_s} | "
              f"{np.median(t):.2f} | {np.percentile(t, 99):.2f} |")
    ratio = np.median(all_times["safetyd"]) / np.median(all_times["MOG2"])
    print(f"time ratio vs MOG2: {ratio:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
