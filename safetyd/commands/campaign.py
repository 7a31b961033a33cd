"""``safetyd campaign --n N --seed S [--fidelity F] [--zones Z] [--out DIR] [--jobs J] [--duration SECONDS]
[--full-speed-goal F] [--false-stops-goal R] [--short-people P]``

Generates N random scenarios from one seed, runs them in parallel over the
machine's cores, and writes OUT/summary.json, OUT/report.md (with figures),
the generated scenarios and the failing and worst cases as scenario files
that ``safetyd replay`` reruns exactly (docs/campaign.md).  Exit 0 when every
run meets its expectations and the campaign meets its goals (no protective
violation, and the availability bounds ``--full-speed-goal`` and
``--false-stops-goal``: docs/campaign.md), 1 otherwise, 2 for bad input.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from safetyd.errors import ConfigError, ConfigIssue


def add_parser(sub):
    p = sub.add_parser("campaign", help="run N random scenarios and summarise the safety figures (exit 0/1/2)")
    p.add_argument("--n", type=int, required=True, help="number of runs")
    p.add_argument("--seed", type=int, required=True, help="campaign seed: the same seed gives the same campaign")
    p.add_argument("--fidelity", choices=["pixels", "detections"], default="detections",
                   help="simulator fidelity (default: detections)")
    p.add_argument("--zones", default=None, help="zone file (default: zones/lab.yaml of this checkout)")
    p.add_argument("--out", default="safetyd-campaign", help="output folder (default: ./safetyd-campaign)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: the machine's cores)")
    p.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run (default: 20)")
    p.add_argument("--full-speed-goal", type=float, default=0.95, metavar="F",
                   help="pooled full-speed fraction the campaign must reach (default: 0.95)")
    p.add_argument("--false-stops-goal", type=float, default=1.0, metavar="R",
                   help="false stops per simulated hour the campaign may have (default: 1)")
    p.add_argument("--short-people", type=float, default=0.0, metavar="P",
                   help="probability that a person is short (a child, someone crouching: 0.9-1.4 m tall; default: 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _default_zones() -> str:
    here = Path(__file__).resolve().parents[2] / "zones" / "lab.yaml"
    return str(here if here.is_file() else Path("zones/lab.yaml"))


def _bad(key: str, message: str) -> ConfigError:
    return ConfigError([ConfigIssue("(command line)", 1, 1, key, message)])


def run(args) -> int:
    from safetyd.campaign.folder import execute
    from safetyd.campaign.summary import summary_lines
    from safetyd.config import load_zones

    if args.n < 1:
        raise _bad("--n", "need at least one run")
    if args.seed < 0:
        raise _bad("--seed", "seed must be >= 0")
    if args.jobs is not None and args.jobs < 1:
        raise _bad("--jobs", "need at least one job")
    if not 0.0 <= args.short_people <= 1.0:
        raise _bad("--short-people", "a probability: between 0 and 1")
    if not 3.0 <= args.duration <= 3600:
        raise _bad("--duration", "duration must be between 3 and 3600 s")
    from safetyd.campaign.summary import goals
    try:
        campaign_goals = goals(args.full_speed_goal, args.false_stops_goal)
    except ValueError as e:
        raise _bad("--full-speed-goal" if "full-speed" in str(e) else "--false-stops-goal", str(e)) from None
    zones = args.zones or _default_zones()
    load_zones(zones)                                  # bad zone file: exit 2 before anything runs
    from safetyd.commands.replay import make_out_dir
    make_out_dir(args.out, "--out")                    # and an unusable output folder
    jobs = args.jobs or os.cpu_count() or 1
    cmd = (f"safetyd campaign --n {args.n} --seed {args.seed} --fidelity {args.fidelity} --duration {args.duration:g}"
           + (f" --zones {args.zones}" if args.zones else "")
           + (f" --full-speed-goal {args.full_speed_goal:g}" if args.full_speed_goal != 0.95 else "")
           + (f" --false-stops-goal {args.false_stops_goal:g}" if args.false_stops_goal != 1.0 else "")
           + (f" --short-people {args.short_people:g}" if args.short_people else ""))
    with _Progress(args.n, disable=args.quiet) as progress:
        summary, _ = execute(args.n, args.seed, zones, args.out, duration_s=args.duration, fidelity=args.fidelity,
                             jobs=jobs, progress=progress, command=cmd, goals=campaign_goals,
                             p_short=args.short_people)
    for line in summary_lines(summary):
        print(line)
    print(f"-> {Path(args.out) / 'summary.json'}, {Path(args.out) / 'report.md'}")
    ok = summary["goals_hold"] and not summary["failed_runs"]
    return 0 if ok else 1


class _Progress:
    """A rich progress bar over runs, counting violations and false stops
    as they come in (stderr, only on a terminal)."""

    def __init__(self, total: int, disable: bool = False):
        self.total, self.disable = total, disable or not sys.stderr.isatty()
        self.violations = self.false_stops = 0

    def __enter__(self):
        if self.disable:
            return lambda done, total, rec: None
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        self._p = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                           TimeRemainingColumn(), transient=True)
        self._p.__enter__()
        self._task = self._p.add_task("campaign", total=self.total)
        return self.update

    def update(self, done: int, total: int, rec) -> None:
        self.violations += rec.metrics.get("protective_violations") or 0
        self.false_stops += rec.metrics.get("false_stops") or 0
        self._p.update(self._task, completed=done,
                       description=f"campaign: {self.violations} violations, {self.false_stops} false stops")

    def __exit__(self, *exc):
        if not self.disable:
            self._p.__exit__(*exc)
        return False
