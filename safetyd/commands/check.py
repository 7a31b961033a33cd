"""``safetyd check FILE...``: validate zone and scenario files."""

from __future__ import annotations

import sys

from safetyd.errors import ConfigError


def add_parser(sub):
    p = sub.add_parser("check", help="validate zone and scenario files (exit 0 valid, 2 invalid)")
    p.add_argument("files", nargs="+", metavar="FILE")
    return p


def check_file(path: str) -> None:
    """Validate one file, deciding zone or scenario by its content."""
    from safetyd.yamlfile import load_yaml

    doc = load_yaml(path)
    data = doc.data
    if isinstance(data, dict) and ("humans" in data or "duration_s" in data or "expect" in data):
        from safetyd.scenario import load_scenario
        load_scenario(path)
    else:
        from safetyd.config import load_zones
        load_zones(path)


def run(args) -> int:
    bad = 0
    for f in args.files:
        try:
            check_file(f)
            print(f"{f}: ok")
        except ConfigError as e:
            bad += 1
            for issue in e.issues:
                print(str(issue), file=sys.stderr)
    return 2 if bad else 0
