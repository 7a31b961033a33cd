"""Pooling a campaign's records into ``summary.json`` and saving its cases.

How each metric of SPEC section 6 pools over runs (also in docs/campaign.md):

- summed: protective_violations, false_stops, blind_stops, blind_stop_time_s,
  fault_stops, stop_episodes, slow_time_s, reorient_episodes, id_switches;
- worst case: min_separation_m and min_separation_while_moving_m (smallest),
  max_time_to_stop_s, reorient_error_deg, position_rmse_m (largest),
  track_recall (smallest, over runs with someone to track);
- pooled: full_speed_fraction = total time in RUN / total time full speed
  was owed (not the mean of the runs' fractions: a 1 s window and a 19 s
  window do not weigh the same);
- left out: cycle_p50_ms, cycle_p99_ms (wall clock; in timing.json), so that
  the summary is a function of the seed alone.

Added: runs, simulated_hours (sum of the runs' durations), false_stops_per_hour,
the goals of issue 9 and whether they hold, the failing runs and the worst
cases (with the saved scenario file that reruns each).
"""

from __future__ import annotations

import math
from pathlib import Path

SUMMED = ("protective_violations", "false_stops", "blind_stops", "blind_stop_time_s", "fault_stops", "stop_episodes",
          "slow_time_s", "reorient_episodes", "id_switches")
SMALLEST = ("min_separation_m", "min_separation_while_moving_m", "track_recall")
LARGEST = ("max_time_to_stop_s", "reorient_error_deg", "position_rmse_m")


def goals(full_speed_fraction: float = 0.95, false_stops_per_hour: float = 1.0) -> tuple:
    """The campaign's goals, (metric, comparison, bound) each (docs/campaign.md): the availability
    bounds are the integrator's to set (``safetyd campaign --full-speed-goal/--false-stops-goal``);
    no protective violation is not negotiable."""
    if not 0.0 <= full_speed_fraction <= 1.0:
        raise ValueError(f"a full-speed goal is a fraction in [0, 1], got {full_speed_fraction}")
    if not false_stops_per_hour >= 0.0:
        raise ValueError(f"a false-stop goal is a rate >= 0 per hour, got {false_stops_per_hour}")
    return (("protective_violations", "eq", 0), ("false_stops_per_hour", "le", float(false_stops_per_hour)),
            ("full_speed_fraction", "ge", float(full_speed_fraction)))


GOALS = goals()            # the defaults


def _holds(v, op: str, bound: float) -> bool:
    if v is None:
        return False
    return {"eq": v == bound, "le": v <= bound, "ge": v >= bound}[op]


def _pick(records, key, smallest: bool):
    """The run with the smallest (or largest) metric ``key``, ties to the
    lowest index; None when no run has a value."""
    vals = [(r.metrics.get(key), r.index, r) for r in records if r.metrics.get(key) is not None]
    if not vals:
        return None
    v, _, r = min(vals, key=lambda x: (x[0] if smallest else -x[0], x[1]))
    return r


def _round(v):
    """Values are kept exact (floats summed in run order are reproducible);
    only infinities become None, as in result.json."""
    if isinstance(v, float) and math.isinf(v):
        return None
    return v


def summarise(records, *, seed: int | None = None, fidelity: str | None = None, zones: str | None = None,
              duration_s: float | None = None, goals: tuple = GOALS, p_short: float = 0.0) -> dict:
    """The campaign's summary (plain JSON-able dict) from its records, in
    index order.  Depends on nothing but the records' deterministic fields."""
    records = sorted(records, key=lambda r: r.index)
    hours = sum(r.duration_s for r in records) / 3600.0
    m: dict = {}
    for k in SUMMED:
        m[k] = _round(sum(r.metrics.get(k) or 0 for r in records))
    for k in SMALLEST:
        vals = [r.metrics[k] for r in records if r.metrics.get(k) is not None]
        m[k] = _round(min(vals)) if vals else None
    for k in LARGEST:
        vals = [r.metrics[k] for r in records if r.metrics.get(k) is not None]
        m[k] = _round(max(vals)) if vals else None
    owed = sum(r.owed_full_speed_s for r in records)
    m["full_speed_fraction"] = _round(sum(r.run_s for r in records) / owed) if owed > 0 else None
    fsph = m["false_stops"] / hours if hours > 0 else None
    out = {"runs": len(records), "seed": seed, "fidelity": fidelity, "zones": zones, "duration_s": duration_s,
           "short_people": p_short,
           "simulated_hours": _round(hours), "false_stops_per_hour": _round(fsph),
           "owed_full_speed_s": _round(owed), "metrics": m}
    flat = dict(m, false_stops_per_hour=fsph)
    out["goals"] = [{"metric": k, "op": op, "bound": b, "value": _round(flat.get(k)), "holds": _holds(flat.get(k), op, b)}
                    for k, op, b in goals]
    out["goals_hold"] = all(g["holds"] for g in out["goals"])
    out["failed_runs"] = [{"run": r.index, "name": r.name, "failed": r.failed_expectations,
                           "violations": r.violations, "false_stops": r.false_stops} for r in records if not r.passed]
    out["worst_cases"] = worst_cases(records)
    lost: dict[str, float] = {}
    for r in records:
        for e in r.lost_episodes:
            key = f"{e['stage']}: {e['state']} {e['reason']}"
            lost[key] = lost.get(key, 0.0) + e["duration_s"]
    out["full_speed_lost_s"] = {k: _round(v) for k, v in sorted(lost.items(), key=lambda kv: (-kv[1], kv[0]))}
    out["longest_lost_episodes"] = sorted(
        ({"run": r.index, "name": r.name, **e} for r in records for e in r.lost_episodes),
        key=lambda e: (-e["duration_s"], e["run"], e["t"]))[:10]
    brakes = [t for r in records for t in r.brake_times_s]
    out["braking"] = {"episodes": len(brakes), "max_s": max(brakes, default=None),
                      "true_entries_while_moving": sum(len(r.stop_times_s) for r in records)}
    out["runs_with_fault_stops"] = sum(1 for r in records if (r.metrics.get("fault_stops") or 0) > 0)
    return out


def worst_cases(records) -> list[dict]:
    """Every case worth rerunning: each failing run, the smallest separation
    while moving, the longest time to stop and each false stop; each with the
    name of the file it is saved as (``cases/<why>__<run name>.yaml``)."""
    cases = []

    def add(why: str, r, value, detail: str = ""):
        cases.append({"why": why, "run": r.index, "name": r.name, "value": _round(value), "detail": detail,
                      "file": f"cases/{why}__{r.name}.yaml"})

    for r in records:
        # the record's diagnosed episodes are result.json's (safetyd.scoring.violation_episodes); the
        # metric as well, so that a record without diagnoses (an older one) still shows its violation
        if r.violations or (r.metrics.get("protective_violations") or 0) > 0:
            add("protective-violation", r, r.metrics.get("protective_violations"),
                "; ".join(f"t={v['t']:.2f} s sep {v['min_separation_m']} m [{v['stage']}] {v['why']}" for v in r.violations)
                or "not diagnosed")
    r = _pick(records, "min_separation_while_moving_m", smallest=True)
    if r is not None:
        add("worst-min-separation-while-moving", r, r.metrics["min_separation_while_moving_m"])
    r = _pick([x for x in records if (x.metrics.get("max_time_to_stop_s") or 0) > 0], "max_time_to_stop_s", smallest=False)
    if r is not None:
        add("worst-time-to-stop", r, r.metrics["max_time_to_stop_s"])
    for r in records:
        for k, fs in enumerate(r.false_stops):
            add("false-stop" if len(r.false_stops) == 1 else f"false-stop-{k + 1}", r, fs["t"],
                f"t={fs['t']:.2f} s {fs['reason']} [{fs['stage']}] {fs['why']}")
    for r in records:
        if not r.passed and not r.violations and not (r.metrics.get("protective_violations") or 0) and not r.false_stops:
            add("failed", r, None, "; ".join(r.failed_expectations))
    return cases


def save_cases(summary: dict, records, out: Path) -> list[Path]:
    """Copy each worst case's generated scenario file to OUT/<case file>,
    with a comment saying why; the copy reruns exactly (same name, seed,
    fidelity; its zones path resolves to the same OUT/zones file)."""
    by_index = {r.index: r for r in records}
    saved = []
    (out / "cases").mkdir(parents=True, exist_ok=True)
    for c in summary["worst_cases"]:
        r = by_index[c["run"]]
        text = (out / r.file).read_text()          # r.file is relative to OUT
        val = "" if c["value"] is None else f" (value {c['value']})"
        head = f"# saved by safetyd campaign: {c['why']}{val}, run {c['run']}\n# rerun: safetyd replay {c['file']}\n"
        if c["detail"]:
            head += "".join(f"# {line}\n" for line in _wrap(c["detail"], 110))
        p = out / c["file"]
        p.write_text(head + text)
        saved.append(p)
    return saved


def _wrap(text: str, width: int) -> list[str]:
    import textwrap
    return textwrap.wrap(text, width) or [""]


def _fmt(v, unit: str = "", digits: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if math.isinf(v):
            return "inf"
        return f"{v:.{digits}f}{unit}"
    return f"{v}{unit}"


def summary_lines(s: dict) -> list[str]:
    """The printed summary."""
    m = s["metrics"]
    lines = [
        f"campaign: {s['runs']} runs, seed {s['seed']}, {s['fidelity']} fidelity, "
        + (f"short people {s['short_people']:g}, " if s.get('short_people') else "")
        + f"{s['simulated_hours'] * 3600:.0f} s simulated ({s['simulated_hours']:.3f} h)",
        f"  protective violations     {m['protective_violations']}",
        f"  min separation (moving)   {_fmt(m['min_separation_while_moving_m'], ' m')}",
        f"  max time to stop          {_fmt(m['max_time_to_stop_s'], ' s')} "
        f"({s['braking']['true_entries_while_moving']} true protective-distance entries while moving; "
        f"{s['braking']['episodes']} stops decided while moving, longest braking {_fmt(s['braking']['max_s'], ' s')})",
        f"  false stops               {m['false_stops']} ({_fmt(s['false_stops_per_hour'], ' per hour', 2)})",
        f"  fault stops               {m['fault_stops']} (in {s['runs_with_fault_stops']} runs)",
        f"  blind stops               {m['blind_stops']} ({_fmt(m['blind_stop_time_s'], ' s', 1)})",
        f"  full-speed fraction       {_fmt(m['full_speed_fraction'])} (of {s['owed_full_speed_s']:.0f} s owed)",
        f"  failed runs               {len(s['failed_runs'])}",
    ]
    if s.get("full_speed_lost_s"):
        lines.append("  full speed owed but not given (s), by cause:")
        lines += [f"    {v:7.1f}  {k}" for k, v in s["full_speed_lost_s"].items()]
    lines.append("  goals (docs/campaign.md):")
    for g in s["goals"]:
        op = {"eq": "==", "le": "<=", "ge": ">="}[g["op"]]
        lines.append(f"    {'ok  ' if g['holds'] else 'MISS'} {g['metric']} {op} {g['bound']:g}: {_fmt(g['value'])}")
    if s["worst_cases"]:
        lines.append("  worst cases (rerun with safetyd replay OUT/<file>):")
        for c in s["worst_cases"]:
            val = "" if c["value"] is None else f" {_fmt(c['value'])}"
            lines.append(f"    {c['why']}{val}: run {c['run']} -> {c['file']}")
    return lines
