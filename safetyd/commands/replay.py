"""``safetyd replay SCENARIO... [--zones Z] [--out DIR] [--fidelity F] [--seed N] [--record FILE.mcap]``

Runs scenarios in the simulator, closed loop, faster than real time, and
writes ``OUT/result.json`` (one scenario) or ``OUT/<name>/result.json``.
A ``.mcap`` recording instead of a scenario is a regression replay: the
daemon runs on the recorded inputs and must reproduce the recorded
decisions exactly (``--zones``, ``--out``, ``--fidelity`` and ``--seed``
apply to scenarios only: with recordings alone they are refused).  Exit 0
when every expectation holds and every recording is reproduced, 1 when some
fail, 2 for bad input (a truncated or foreign ``.mcap`` included).
"""

from __future__ import annotations

import sys
from pathlib import Path

from safetyd.errors import ConfigError, ConfigIssue


def add_parser(sub):
    p = sub.add_parser("replay", help="run scenarios in the simulator and check their expectations (exit 0/1/2)")
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario YAML files, or .mcap recordings")
    p.add_argument("--zones", help="zone file to use instead of the one each scenario names")
    p.add_argument("--out", help="output folder (default: ./safetyd-out)")
    p.add_argument("--fidelity", choices=["pixels", "detections"], help="override the scenarios' fidelity")
    p.add_argument("--seed", type=int, help="override the scenarios' seed")
    p.add_argument("--record", metavar="FILE.mcap", help="record inputs and decisions (one scenario only)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def run(args) -> int:
    from safetyd.progress import progress_bar
    from safetyd.scenario import load_scenario
    from safetyd import simulator

    recordings = [s for s in args.scenarios if s.lower().endswith(".mcap")]
    files = [s for s in args.scenarios if not s.lower().endswith(".mcap")]
    if args.record and len(files) != 1:
        raise ConfigError([ConfigIssue("(command line)", 1, 1, "--record", "record needs exactly one scenario")])
    if args.seed is not None and args.seed < 0:
        raise ConfigError([ConfigIssue("(command line)", 1, 1, "--seed", "seed must be >= 0")])
    if not files:          # a regression replay runs the recorded inputs as they are and writes no folder
        given = [o for o, v in (("--zones", args.zones), ("--out", args.out), ("--fidelity", args.fidelity),
                                ("--seed", args.seed)) if v is not None]
        if given:
            raise ConfigError([ConfigIssue("(command line)", 1, 1, given[0],
                                           f"{given[0]} applies to scenarios; a recording replays its own inputs, "
                                           "zone file and fidelity, and prints whether its decisions are reproduced")])
    if args.record:
        _check_record_path(args.record)
    loaded = [load_scenario(f, args.zones) for f in files]      # all inputs validated before anything runs
    if len(loaded) + len(recordings) > 1:                       # each writes OUT/<name>: one name, one folder
        first: dict[str, str] = {}
        for ls in loaded:
            name = ls.scenario.name
            if name in first:
                from safetyd.yamlfile import load_yaml
                line, col = load_yaml(ls.path).where(("name",))
                raise ConfigError([ConfigIssue(ls.path, line, col, "name", f"scenario name {name!r} is also "
                                               f"{first[name]}'s: both would write {Path(args.out or 'safetyd-out') / name}")])
            first[name] = ls.path
    for r in recordings:
        if not Path(r).is_file():
            raise ConfigError([ConfigIssue(r, 1, 1, "(file)", "cannot read: no such file")])
        with open(r, "rb") as fh:
            if fh.read(8) != b"\x89MCAP0\r\n":       # a truncated file fails later, when it is read
                raise ConfigError([ConfigIssue(r, 1, 1, "(file)", "not an MCAP recording (no MCAP magic)")])
    out_root = Path(args.out or "safetyd-out")
    outs = [out_root if len(loaded) + len(recordings) == 1 else out_root / ls.scenario.name for ls in loaded]
    for out in outs:                    # every output folder made (or refused) before anything runs
        make_out_dir(out, "--out")
    sim = simulator.load()
    failed = 0
    for ls, out in zip(loaded, outs):
        recorder = None
        if args.record:
            from safetyd.recording import Recorder
            recorder = Recorder(args.record, ls, args.fidelity, args.seed)
        try:
            with progress_bar(f"{ls.scenario.name}", disable=args.quiet) as bar:
                res = sim.run_scenario(ls, fidelity=args.fidelity, seed=args.seed, events_path=out / "events.jsonl",
                                       progress=bar, recorder=recorder)
        except BaseException as e:      # Ctrl-C or a failure: keep what was recorded, marked partial
            if recorder is not None:
                try:
                    recorder.close(interrupted=type(e).__name__)
                except Exception:
                    pass
            raise
        if recorder is not None:
            recorder.close()
        path = res.write(out)
        failed += 0 if res.passed else 1
        _print_result(res, path)
    for r in recordings:
        from safetyd.recording import regression_replay
        ok, message = regression_replay(r)
        print(("PASS " if ok else "FAIL ") + f"{r}: {message}")
        failed += 0 if ok else 1
    return 1 if failed else 0


def make_out_dir(path: str | Path, flag: str = "--out") -> Path:
    """Create an output folder (and its parents) up front; a path that cannot be one (an existing file, a
    file on the way, /proc, no permission) is bad input: one line naming it, exit 2, nothing run."""
    import os

    p = Path(path)
    try:
        if p.exists() and not p.is_dir():
            raise NotADirectoryError(0, "exists and is not a directory")
        p.mkdir(parents=True, exist_ok=True)
        if not os.access(p, os.W_OK | os.X_OK):
            raise PermissionError(0, "permission denied")
        probe = p / ".safetyd-write-check"      # (as root, access() says yes even where writing fails)
        probe.touch()
        probe.unlink()
    except OSError as e:
        raise ConfigError([ConfigIssue(str(p), 1, 1, flag, f"cannot use as the output folder: {e.strerror or e}")]) from None
    return p


def _check_record_path(record: str) -> None:
    """--record names a file that can be created, checked before anything runs."""
    import os

    p = Path(record)
    why = None
    if p.is_dir():
        why = "is a directory; give a file name (e.g. run.mcap)"
    elif not p.parent.is_dir():
        why = f"cannot write: no such directory {str(p.parent)!r}"
    elif not os.access(p.parent, os.W_OK | os.X_OK) or (p.exists() and not os.access(p, os.W_OK)):
        why = "cannot write: permission denied"
    if why:
        raise ConfigError([ConfigIssue(record, 1, 1, "--record", why)])


def _print_result(res, path: Path) -> None:
    from safetyd.report import fmt_value as _fmt

    m = res.metrics
    word = "PASS" if res.passed else "FAIL"
    print(f"{word} {res.scenario} (seed {res.seed}, {res.fidelity}): "
          f"min separation while moving {_fmt(m.get('min_separation_while_moving_m'))} m, "
          f"protective violations {_fmt(m.get('protective_violations'))}, false stops {_fmt(m.get('false_stops'))}, "
          f"full-speed fraction {_fmt(m.get('full_speed_fraction'))} -> {path}")
    for e in res.expectations:
        if not e["passed"]:
            print(f"  failed: {e['expect']} (value {_fmt(e['value'])})", file=sys.stderr)
