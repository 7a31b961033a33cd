"""``safetyd check FILE...``: validate zone and scenario files."""

from __future__ import annotations

import sys
from pathlib import Path

from safetyd.errors import ConfigError


def add_parser(sub):
    p = sub.add_parser("check", help="validate zone and scenario files (exit 0 valid, 2 invalid)")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--coverage", metavar="DIR", default=None,
                   help="for each zone file, also report the floor no ready camera sees (every camera up, and each "
                        "one down) and draw it to DIR/<name>-coverage.png")
    p.add_argument("--pose-deg", metavar="Q", default=None,
                   help="the arm's joint angles for --coverage, comma-separated degrees (default: all zero)")
    return p


def check_file(path: str):
    """Validate one file, deciding zone or scenario by its content; the zone
    config for a zone file, None for a scenario."""
    from safetyd.yamlfile import load_yaml

    doc = load_yaml(path)
    data = doc.data
    if isinstance(data, dict) and ("humans" in data or "duration_s" in data or "expect" in data):
        from safetyd.scenario import load_scenario
        load_scenario(path)
        return None
    from safetyd.config import load_zones
    cfg = load_zones(path)
    from safetyd import coverage
    from safetyd.errors import ConfigError as _CE
    # a camera that sees none of the floor near the arm (what --coverage reports as unseen): when every camera
    # is such, nobody near the arm is ever seen (with the unseen space on, the arm stays stopped for good; off,
    # it would run blind): refused; one such camera among others may still serve (a corner camera): a warning
    blind = coverage.blind_cameras(cfg)
    w = cfg.coverage.watch_radius_m
    issues = [doc.issue(("cameras", i, "rpy_deg"),
                        f"camera {cfg.cameras[i].name!r} sees none of the floor within coverage.watch_radius_m "
                        f"({w:g} m) of the base axis (rpy_deg {cfg.cameras[i].rpy_deg}, fov_deg "
                        f"{cfg.cameras[i].fov_deg:g}): a standing person there is never in its clear view")
              for i in blind]
    if blind and len(blind) == len(cfg.cameras):
        raise _CE(issues)
    for issue in issues:
        print(f"warning: {issue} (other cameras see that floor)", file=sys.stderr)
    return cfg


def run(args) -> int:
    q = None
    if args.pose_deg is not None:
        try:
            q = [float(v) for v in args.pose_deg.split(",")]
        except ValueError:
            print(f"--pose-deg: expected comma-separated numbers, got {args.pose_deg!r}", file=sys.stderr)
            return 2
    bad = 0
    for f in args.files:
        try:
            cfg = check_file(f)
        except ConfigError as e:
            bad += 1
            for issue in e.issues:
                print(str(issue), file=sys.stderr)
            continue
        cases = None
        if args.coverage is not None and cfg is not None:
            from safetyd import coverage
            try:
                cases = coverage.coverage_cases(cfg, q)
            except ValueError as e:          # a pose of the wrong length or beyond the joint limits
                print(f"{f}: --pose-deg: {e}", file=sys.stderr)
                bad += 1
                continue
        print(f"{f}: ok")
        if cases is not None:
            _coverage(f, cfg, q, cases, Path(args.coverage))
    return 2 if bad else 0


def _coverage(path: str, cfg, q, cases, out: Path) -> None:
    from safetyd import coverage

    n = len(cfg.cameras)
    for case in cases:
        print("  " + coverage.describe(case, cfg.coverage.watch_radius_m))
    png = coverage.plot(cases, cfg, out / f"{Path(path).stem}-coverage.png")
    print(f"  coverage map: {png}  ({n} cameras; the arm at {'zero' if q is None else q} deg)")
