"""``safetyd demo``: the lab scenario at pixel fidelity, with a report folder."""

from __future__ import annotations

from pathlib import Path

DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "lab.yaml"


def add_parser(sub):
    p = sub.add_parser("demo", help="run the lab scenario at pixel fidelity and write a report folder")
    p.add_argument("--scenario", default=str(DEFAULT_SCENARIO), help="scenario to run (default: scenarios/lab.yaml)")
    p.add_argument("--out", default="safetyd-demo", help="report folder (default: ./safetyd-demo)")
    p.add_argument("--fidelity", choices=["pixels", "detections"], default=None)
    p.add_argument("--quiet", action="store_true")
    return p


def run(args) -> int:
    from safetyd import simulator
    from safetyd.progress import progress_bar
    from safetyd.report import fmt_value, write_report
    from safetyd.scenario import load_scenario

    from safetyd.commands.replay import make_out_dir

    loaded = load_scenario(args.scenario)
    out = make_out_dir(args.out, "--out")        # an unusable folder: exit 2 before the run
    sim = simulator.load()
    d = loaded.scenario.duration_s
    snaps = [round(d * f, 1) for f in (0.3, 0.5, 0.7)]
    with progress_bar(f"demo: {loaded.scenario.name}", disable=args.quiet) as bar:
        res = sim.run_scenario(loaded, fidelity=args.fidelity, events_path=out / "events.jsonl", progress=bar,
                               snapshot_times=snaps)
    summary = write_report(res, loaded.zones, out)
    m = res.metrics

    def f(k):
        return fmt_value(m.get(k))

    print(f"{'PASS' if res.passed else 'FAIL'} {res.scenario} (seed {res.seed}, {res.fidelity})")
    print(f"  min separation while moving: {f('min_separation_while_moving_m')} m   protective violations: "
          f"{f('protective_violations')}   false stops: {f('false_stops')}   full-speed fraction: {f('full_speed_fraction')}")
    print(f"  track recall: {f('track_recall')}   id switches: {f('id_switches')}   position RMSE: {f('position_rmse_m')} m"
          f"   cycle p50/p99: {f('cycle_p50_ms')}/{f('cycle_p99_ms')} ms")
    print(f"report: {out.resolve()}  (summary: {summary.name})")
    return 0
