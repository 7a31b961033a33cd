"""The campaign's one-page report: ``OUT/report.md`` and its figures.

Four figures (matplotlib, Agg): the distribution of each run's smallest
separation while the arm moved (with S_min and S_p at full speed marked),
of every time to stop, of false stops per run, and of each run's full-speed
fraction.  The page states the pooled figures and the goals, and lists the
failures with their diagnosis and the worst cases with the file that reruns
each.
"""

from __future__ import annotations

from pathlib import Path

from safetyd.campaign.summary import summary_lines


def _figures(records, out: Path, s_min: float | None, sp_full: float | None) -> dict[str, str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs = {}

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        figs[name] = name

    seps = [r.metrics["min_separation_while_moving_m"] for r in records
            if r.metrics.get("min_separation_while_moving_m") is not None]
    fig, ax = plt.subplots(figsize=(5.5, 3.2))
    if seps:
        ax.hist(seps, bins=30, color="#4477aa")
    if s_min is not None:
        ax.axvline(s_min, color="r", ls="--", label=f"S_min = {s_min:.2f} m")
    if sp_full is not None:
        ax.axvline(sp_full, color="orange", ls=":", label=f"S_p(full speed) = {sp_full:.2f} m")
    ax.set_xlabel("smallest true separation while the arm moved (m), per run")
    ax.set_ylabel("runs")
    ax.legend(fontsize=8)
    save(fig, "min_separation.png")

    stops = [t for r in records for t in r.stop_times_s]
    brakes = [t for r in records for t in r.brake_times_s]
    fig, ax = plt.subplots(figsize=(5.5, 3.2))
    top = max(stops + brakes, default=0.5)
    bins = [top * k / 30 for k in range(31)]
    if brakes:
        ax.hist(brakes, bins=bins, color="#88ccee", label=f"STOP/FAULT decided while moving -> at rest ({len(brakes)})")
    if stops:
        ax.hist(stops, bins=bins, color="#228833", alpha=0.8, label=f"true protective-distance entry -> at rest ({len(stops)})")
    ax.set_xlabel("time to stop (s)")
    ax.set_ylabel("episodes")
    ax.legend(fontsize=7)
    save(fig, "time_to_stop.png")

    fs = [len(r.false_stops) for r in records]
    fig, ax = plt.subplots(figsize=(5.5, 3.2))
    top = max(fs, default=0)
    ax.hist(fs, bins=[k - 0.5 for k in range(top + 2)], color="#ee6677", rwidth=0.8)
    ax.set_xticks(range(top + 1))
    ax.set_xlabel("false stops in a run")
    ax.set_ylabel("runs")
    ax.set_yscale("log")
    save(fig, "false_stops.png")

    fr = [r.run_s / r.owed_full_speed_s for r in records if r.owed_full_speed_s > 1.0]
    fig, ax = plt.subplots(figsize=(5.5, 3.2))
    if fr:
        ax.hist(fr, bins=20, range=(0, 1), color="#aa3377")
    ax.axvline(0.95, color="k", ls="--", label="goal 0.95 (pooled)")
    ax.set_xlabel("full-speed fraction per run (runs owing > 1 s)")
    ax.set_ylabel("runs")
    ax.legend(fontsize=8)
    save(fig, "full_speed_fraction.png")
    return figs


def write_report(summary: dict, records, out: Path, command: str, s_min: float | None = None,
                 sp_full: float | None = None) -> Path:
    out = Path(out)
    figs = _figures(records, out, s_min, sp_full)
    L = [f"# Campaign report: {summary['runs']} runs, seed {summary['seed']}, {summary['fidelity']}", "",
         f"Reproduce: `{command}`", "", "```", *summary_lines(summary), "```", ""]
    L += ["| | |", "|---|---|",
          f"| ![]({figs['min_separation.png']}) | ![]({figs['time_to_stop.png']}) |",
          f"| ![]({figs['false_stops.png']}) | ![]({figs['full_speed_fraction.png']}) |", ""]
    if summary["failed_runs"]:
        L += ["## Failing runs", "", "| run | failed | where and why |", "|---|---|---|"]
        for f in summary["failed_runs"]:
            why = "<br>".join([f"violation t={v['t']:.2f}-{v['t_end']:.2f} s, sep {v['min_separation_m']} m, "
                               f"**{v['stage']}**: {v['why']}" for v in f["violations"]] +
                              [f"false stop t={x['t']:.2f} s ({x['reason']}), **{x['stage']}**: {x['why']}"
                               for x in f["false_stops"]])
            L.append(f"| {f['name']} | {', '.join(f['failed'])} | {why or '-'} |")
        L.append("")
    if summary.get("longest_lost_episodes"):
        L += ["## Longest losses of full speed (nobody truly within warning distance, not in RUN)", "",
              "| run | t (s) | lasted (s) | state | cause |", "|---|---|---|---|---|"]
        for e in summary["longest_lost_episodes"]:
            L.append(f"| {e['name']} | {e['t']:.2f} | {e['duration_s']:.2f} | {e['state']} {e['reason']} | "
                     f"**{e['stage']}**: {e['why']} |")
        L.append("")
    if summary["worst_cases"]:
        L += ["## Saved cases (`safetyd replay <file>` reruns each exactly)", "", "| case | run | value | file |",
              "|---|---|---|---|"]
        for c in summary["worst_cases"]:
            L.append(f"| {c['why']} | {c['name']} | {'-' if c['value'] is None else c['value']} | `{c['file']}` |")
        L.append("")
    p = out / "report.md"
    p.write_text("\n".join(L) + "\n")
    return p
