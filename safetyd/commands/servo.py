"""``safetyd servo --features uv|rtheta [--height H] [--out DIR]``: the paper's
two-camera servoing simulation (§V).  Prints the largest distance of the
end-effector's path from the straight line and writes Figs. 3-9."""

from __future__ import annotations

import math
import sys
from pathlib import Path

PAPER_DEVIATION_M = {"uv": 0.42, "rtheta": 0.08}
_NAMES = {"uv": "(u, v)", "rtheta": "(r, theta)"}


def add_parser(sub):
    p = sub.add_parser("servo", help="the paper's two-camera fisheye servoing experiment; prints the path's "
                       "largest deviation from a straight line and writes the figures")
    p.add_argument("--features", required=True, choices=("uv", "rtheta"), help="image features to servo on")
    p.add_argument("--height", type=float, default=1.0, metavar="H",
                   help="end-effector height above the cameras, m (default 1.0)")
    p.add_argument("--out", default="servo-figures", metavar="DIR", help="folder for the figures (default servo-figures)")
    p.add_argument("--r-units", default="normalised", choices=("normalised", "pixels"),
                   help="scale of r: normalised (r = incidence in rad, default) or pixels (r = 2R alpha/pi)")
    return p


def run(args) -> int:
    H = args.height
    if not math.isfinite(H) or not (0.05 <= H <= 10.0):
        print(f"safetyd servo: --height {H!r}: must be between 0.05 and 10 m", file=sys.stderr)
        return 2
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"safetyd servo: --out {args.out}: exists and is not a folder", file=sys.stderr)
        return 2
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        print(f"safetyd servo: --out {args.out}: cannot create the folder ({e.strerror})", file=sys.stderr)
        return 2

    from safetyd.servo import figures
    from safetyd.servo.experiment import ExperimentConfig, run as run_experiment

    # both feature sets run: Fig. 5 compares them
    results = {f: run_experiment(ExperimentConfig(features=f, height=H, r_units=args.r_units))
               for f in (args.features, "rtheta" if args.features == "uv" else "uv")}
    res = results[args.features]
    figures.write_all(results, out)
    other = results["rtheta" if args.features == "uv" else "uv"]
    print(f"{_NAMES[args.features]} features, H = {H:g} m: largest distance of the end-effector path "
          f"from the straight line: {res.max_deviation:.3f} m (paper: {PAPER_DEVIATION_M[args.features]:.2f} m)")
    print(f"  final error {res.final_position_error * 1000:.2f} mm, {math.degrees(res.final_rotation_error):.3f} deg; "
          f"{_NAMES[other.config.features]} for comparison: {other.max_deviation:.3f} m; figures in {out}/")
    return 0
