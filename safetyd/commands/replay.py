"""``safetyd replay``: not yet available in this build."""

from __future__ import annotations

import sys


def add_parser(sub):
    p = sub.add_parser("replay", help="(not yet available)")
    p.add_argument("rest", nargs="*")
    return p


def run(args) -> int:
    print("safetyd: 'replay' is not available in this build yet", file=sys.stderr)
    return 2
