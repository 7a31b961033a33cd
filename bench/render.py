"""Speed of the simulated world (a benchmark, not a test).

    .venv/bin/python bench/render.py [--zones zones/lab.yaml] [--frames 60]

Prints, per cube-face size: frames per second of rendering one 640x480
fisheye camera (raw render, and with lighting + sensor noise), of the whole
two-camera lab (every camera, one frame time), the time of one arm step
(240 Hz: the controller and the kinematic integration; pybullet only renders), and the cost of one detections-fidelity
frame (ground truth to blobs, both cameras).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from safetyd.config import load_zones  # noqa: E402
from safetyd.types import Command, CommandMode  # noqa: E402
from sim.detections import SimDetections  # noqa: E402
from sim.spec import HumanSpec, WorldSpec  # noqa: E402
from sim.world import World  # noqa: E402

PEOPLE = (HumanSpec("h1", path=((0.0, 2.5, 0.5), (10.0, 0.9, 0.3))),
          HumanSpec("h2", rgb=(40, 60, 180), path=((0.0, -1.5, 2.0), (10.0, 1.5, -2.0))))


def _timed(fn, n: int) -> tuple[float, float]:
    """(wall s, CPU s of this process) per call."""
    fn()
    t, c = time.perf_counter(), time.process_time()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n, (time.process_time() - c) / n


def _advance(w: World) -> None:
    w.apply(Command(w.t, CommandMode.MOVE, 1.0))
    w.step_to(w.t + w.dt)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--zones", default=str(ROOT / "zones" / "lab.yaml"))
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--faces", default="128,160,192,256")
    ap.add_argument("--supersample", type=int, default=1, help="WorldSpec.supersample (antialiasing)")
    args = ap.parse_args()
    zones = load_zones(args.zones)
    names = [c.name for c in zones.cameras]
    print(f"zones: {args.zones} ({len(names)} cameras), {args.frames} frames each, 640x480 output, "
          f"supersample {args.supersample}")
    print("(fps from wall time; CPU ms per call in brackets: robust to other load on the machine)")
    print(f"{'face px':>8} {'1 cam raw fps':>18} {'1 cam fps':>18} {'all cams fps':>18}")
    for face in (int(f) for f in args.faces.split(",")):
        w = World(WorldSpec(zones=zones, humans=PEOPLE, arm_task="sweep", face_px=face,
                            supersample=args.supersample))
        w.apply(Command(0.0, CommandMode.MOVE, 1.0))
        w.step_to(1.0)
        cam = names[0]
        step = _timed(lambda: _advance(w), 50)

        def minus_step(r):
            return r[0] - step[0], r[1] - step[1]

        # the arm moves a physics step between renders, so no render is a cache hit
        raw = minus_step(_timed(lambda: (_advance(w), w.renderers[cam].render(w.client)), args.frames))
        one = minus_step(_timed(lambda: (_advance(w), w.render(cam), w._person_ids(cam)), args.frames))
        every = minus_step(_timed(lambda: (_advance(w), [(w.render(n), w._person_ids(n)) for n in names]),
                                  args.frames))
        print(f"{face:>8} " + " ".join(f"{1 / r[0]:>9.1f} [{1e3 * r[1]:5.1f}ms]" for r in (raw, one, every)))
        w.close()
    w = World(WorldSpec(zones=zones, humans=PEOPLE, arm_task="sweep", face_px=64))
    det = SimDetections(w)
    for k in range(1, 46):                      # past the detections' 1 s startup
        w.apply(Command(k / 30, CommandMode.MOVE, 1.0))
        w.step_to(k / 30)
    step = _timed(lambda: _advance(w), 2000)
    det_frame = _timed(lambda: det._on_frame(w._next_frame, w.t + 1.0), 200)
    det.read_perception()
    gt = _timed(lambda: (w._cache.clear(), w.ground_truth()), 500)
    print(f"arm step (240 Hz: controller + kinematic integration; pybullet only renders): {1e3 * step[0]:.3f} ms [{1e3 * step[1]:.3f} ms CPU]"
          f" -> {1 / (240 * step[0]):.1f}x real time for the arm alone")
    print(f"ground_truth(): {1e3 * gt[0]:.2f} ms [{1e3 * gt[1]:.2f}]; detections fidelity, one frame time"
          f" of all cameras (2 people): {1e3 * det_frame[0]:.2f} ms [{1e3 * det_frame[1]:.2f}]")
    w.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
