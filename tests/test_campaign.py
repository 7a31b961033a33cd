"""Campaigns: the generator's coverage and determinism, the pooled summary,
and a small closed-loop campaign (detections fidelity) with no protective
violation that reproduces itself across job counts and replays its worst
case exactly."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from safetyd.campaign import GeneratorConfig, RunRecord, generate_scenario, run_seed, scenario_yaml, summarise
from safetyd.campaign.folder import execute, load_records, write_scenarios
from safetyd.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "zones" / "lab.yaml"
N_SMALL, SEED_SMALL, DURATION_SMALL = 20, 20240, 8.0


# ----------------------------------------------------------------------
# Generator (no simulator)
# ----------------------------------------------------------------------
def _leg_speeds(h: dict) -> list[float]:
    p = h["path"]
    return [math.hypot(b["xy"][0] - a["xy"][0], b["xy"][1] - a["xy"][1]) / (b["t"] - a["t"]) for a, b in zip(p, p[1:])]


def test_generated_scenarios_load_and_cover_the_brief(tmp_path):
    files = write_scenarios(20, 5, LAB, tmp_path, duration_s=20.0)       # validated by load_scenario as written
    docs = [generate_scenario(5, i) for i in range(120)]
    assert len(files) == 20 and all(Path(f).stem == d["name"] for f, d in zip(files, docs))
    counts = {len(d["humans"]) for d in docs}
    assert counts == {0, 1, 2, 3, 4}
    speeds = [v for d in docs for h in d["humans"] for v in _leg_speeds(h)]
    assert max(speeds) <= 2.0 + 0.01 and max(speeds) > 1.8          # up to 2 m/s, and some that fast
    assert sum(v == 0 for v in speeds) > 20                           # pauses
    kinds = {f["kind"] for d in docs for f in d["faults"]}
    assert kinds == {"dropout", "freeze", "noise", "blackout", "encoder_bias"}
    assert sum(bool(d["lighting"]) for d in docs) > 10
    assert {d["arm"]["task"] for d in docs} == {"sweep", "pick_place", "idle"}
    # every fault is followed by a reset press 0.5-1 s after it ends (when the run lasts that long)
    for d in docs:
        for f in d["faults"]:
            end = f["t"] + f["duration_s"]
            if end + 1.0 < d["duration_s"]:
                assert any(0.5 - 1e-6 <= c["t"] - end <= 1.0 + 1e-6 for c in d["commands"]), d["name"]
    # some people pass behind the arm: within 2 m of it, near the x axis (where the column hides them from a camera)
    behind = [w for d in docs for h in d["humans"] for w in h["path"]
              if 0.7 <= math.hypot(*w["xy"]) <= 2.0 and abs(w["xy"][1]) < 0.3]
    assert len(behind) > 20
    assert all(d["expect"][0] == {"metric": "protective_violations", "eq": 0} for d in docs)


def test_run_i_does_not_depend_on_n_and_seeds_differ():
    ss = np.random.SeedSequence(99).spawn(8)
    assert ss[7].generate_state(2).tolist() == run_seed(99, 7).generate_state(2).tolist()
    assert generate_scenario(99, 7) == generate_scenario(99, 7)
    assert generate_scenario(99, 7) != generate_scenario(99, 6)
    assert generate_scenario(99, 7) != generate_scenario(100, 7)
    assert generate_scenario(99, 7)["seed"] != generate_scenario(99, 6)["seed"]


def test_short_people_change_only_heights_and_come_at_their_rate():
    from dataclasses import replace

    cfg = replace(GeneratorConfig(), p_short=0.3)
    n_people = n_short = unchanged = 0
    for i in range(300):
        a, b = generate_scenario(3, i), generate_scenario(3, i, cfg)
        assert len(a["humans"]) == len(b["humans"])
        for ha, hb in zip(a["humans"], b["humans"]):
            n_people += 1
            if hb["height_m"] != ha["height_m"]:
                n_short += 1
                assert 0.9 <= hb["height_m"] <= 1.4
                assert f"short {hb['height_m']:g} m" in b["description"]
            assert {k: v for k, v in hb.items() if k != "height_m"} == {k: v for k, v in ha.items() if k != "height_m"}
        a2 = dict(a, humans=None, description=None)
        assert a2 == dict(b, humans=None, description=None)       # lights, faults, seed, arm: the same draws
        unchanged += a == b
    assert 0.25 < n_short / n_people < 0.35                        # binomial(~600, 0.3): 3 sigma is 0.056
    assert unchanged > 0.2 * 300                                   # runs without a short person are identical
    assert generate_scenario(3, 5, replace(cfg, p_short=0.0)) == generate_scenario(3, 5)


def test_scenario_yaml_round_trips_through_the_schema(tmp_path):
    cfg = GeneratorConfig(duration_s=12.0)
    (tmp_path / "zones").mkdir()
    (tmp_path / "zones" / "lab.yaml").write_text(LAB.read_text())
    (tmp_path / "s").mkdir()
    for i in range(10):
        d = generate_scenario(3, i, cfg)
        p = tmp_path / "s" / "x.yaml"
        p.write_text(scenario_yaml(d, header="a\nb"))
        sc = load_scenario(p).scenario
        assert sc.duration_s == 12.0 and sc.seed == d["seed"] and len(sc.humans) == len(d["humans"])
        assert [(w.t, list(w.xy)) for h in sc.humans for w in h.path] == \
               [(w["t"], w["xy"]) for h in d["humans"] for w in h["path"]]
        assert len(sc.faults) == len(d["faults"]) and len(sc.commands) == len(d["commands"])


# ----------------------------------------------------------------------
# Summary (hand-made records)
# ----------------------------------------------------------------------
def _rec(i, **m) -> RunRecord:
    base = {"protective_violations": 0, "false_stops": 0, "fault_stops": 0, "min_separation_while_moving_m": None,
            "max_time_to_stop_s": 0.0}
    base.update(m)
    return RunRecord(index=i, name=f"r{i}", file=f"scenarios/r{i}.yaml", seed=i, duration_s=10.0, description="",
                     passed=not (base["protective_violations"] or base["false_stops"]), failed_expectations=[],
                     metrics=base, owed_full_speed_s=m.pop("owed", 0.0) if "owed" in m else 8.0,
                     run_s=8.0 if i != 1 else 2.0, owed_lost_s={}, stop_times_s=[], brake_times_s=[0.2] * i, lost_episodes=[],
                     false_stops=[{"t": 3.0, "reason": "protective_distance", "stage": "x", "why": "y"}] * base["false_stops"])


def test_summary_sums_worst_cases_and_pools_full_speed():
    recs = [_rec(0, min_separation_while_moving_m=0.8, max_time_to_stop_s=0.2),
            _rec(1, min_separation_while_moving_m=0.4, false_stops=1, fault_stops=2),
            _rec(2, min_separation_while_moving_m=0.4, max_time_to_stop_s=0.35)]
    s = summarise(list(reversed(recs)), seed=1)
    m = s["metrics"]
    assert s["runs"] == 3 and s["simulated_hours"] == pytest.approx(30 / 3600)
    assert m["false_stops"] == 1 and m["fault_stops"] == 2 and m["protective_violations"] == 0
    assert m["min_separation_while_moving_m"] == 0.4 and m["max_time_to_stop_s"] == 0.35
    assert m["full_speed_fraction"] == pytest.approx(18 / 24)         # pooled time, not the mean of 1, 0.25, 1
    assert s["false_stops_per_hour"] == pytest.approx(120.0)
    goals = {g["metric"]: g["holds"] for g in s["goals"]}
    assert goals == {"protective_violations": True, "false_stops_per_hour": False, "full_speed_fraction": False}
    why = {c["why"]: c["run"] for c in s["worst_cases"]}
    assert why == {"worst-min-separation-while-moving": 1, "worst-time-to-stop": 2, "false-stop": 1}  # ties: lowest run
    assert [f["run"] for f in s["failed_runs"]] == [1]
    assert s["braking"] == {"episodes": 3, "max_s": 0.2, "true_entries_while_moving": 0}


def test_a_run_owes_full_speed_exactly_as_result_json_does():
    # the campaign pools each run's owed time and lost causes; they must follow result.json's
    # full_speed_fraction (safetyd.scoring.owes_full_speed), zones included: a person truly in a
    # fixed zone is owed no full speed (SPEC section 3 requires SLOW or STOP there)
    from types import SimpleNamespace

    from safetyd.campaign.run import record_of
    from safetyd.config import load_zones
    from safetyd.scoring import TruthSample, score

    def sample(k, state, reason="clear", in_zone=False):
        return TruthSample(t=k / 10, state=state, reason=reason, speed_scale=1.0, min_separation_m=3.0,
                           arm_speed_mps=0.0, protective_distance_m=0.5, warning_distance_m=2.0,
                           recent_disturbance=False, in_zone=in_zone)

    samples = [sample(0, "STARTUP")] + [sample(k, "RUN") for k in range(1, 5)] + \
        [sample(k, "SLOW", "warning_zone", in_zone=True) for k in range(5, 9)] + \
        [sample(k, "SLOW", "warning_zone") for k in range(9, 11)] + [sample(k, "RUN") for k in range(11, 15)]
    metrics = score(samples, 0.12)
    res = SimpleNamespace(samples=samples, cycles=[], metrics=metrics, seed=1, passed=True, expectations=[],
                          transitions=[])
    loaded = SimpleNamespace(zones=load_zones(LAB), scenario=SimpleNamespace(name="r", duration_s=1.4, description=""))
    rec = record_of(0, "r.yaml", loaded, res, 0.0)
    # owed: the 8 RUN samples and the 2 SLOW ones nobody is truly in a zone for; not the 4 in the zone
    assert rec.owed_full_speed_s == pytest.approx(1.0) and rec.run_s == pytest.approx(0.8)
    assert rec.run_s / rec.owed_full_speed_s == pytest.approx(metrics["full_speed_fraction"])
    assert rec.owed_lost_s == {"SLOW warning_zone": pytest.approx(0.2)}
    assert [(e["t"], e["duration_s"]) for e in rec.lost_episodes] == [(0.9, 0.2)]


def _record_of_samples(samples, name="c9-0001"):
    from types import SimpleNamespace

    from safetyd.campaign.run import record_of
    from safetyd.config import load_zones
    from safetyd.scoring import score

    cfg = load_zones(LAB)
    metrics = score(samples, cfg.ssm.intrusion_distance_m + cfg.robot.position_uncertainty_m)
    res = SimpleNamespace(samples=samples, cycles=[], metrics=metrics, seed=1,
                          passed=metrics["protective_violations"] == 0,
                          expectations=[{"expect": "protective_violations == 0",
                                         "passed": metrics["protective_violations"] == 0}], transitions=[])
    loaded = SimpleNamespace(zones=cfg, scenario=SimpleNamespace(name=name, duration_s=2.0, description=""))
    return record_of(1, f"scenarios/{name}.yaml", loaded, res, 0.0), metrics


def test_a_violation_found_between_cycles_is_diagnosed_and_a_worst_case():
    """The review's s07: a fast link passes a person between two samples (BetweenCycles finds 0.05 m
    while moving, both samples show 0.20 m).  result.json counted it; the campaign's diagnosis (and
    so the summary's worst cases and the report's failing runs) did not: they now use the same test
    (safetyd.scoring.is_violation), and its separation is the one between the samples."""
    from safetyd.campaign.summary import summarise
    from safetyd.scoring import TruthSample

    def smp(k, between=math.inf):
        return TruthSample(t=k / 30, state="SLOW", reason="warning_distance", speed_scale=0.5, min_separation_m=0.20,
                           arm_speed_mps=0.8, protective_distance_m=0.9, warning_distance_m=2.06,
                           recent_disturbance=False, between_min_separation_m=between,
                           between_min_moving_separation_m=between)

    samples = [smp(k, 0.05 if k == 31 else math.inf) for k in range(60)]
    rec, metrics = _record_of_samples(samples)
    assert metrics["protective_violations"] == 1
    assert len(rec.violations) == metrics["protective_violations"]
    v = rec.violations[0]
    assert v["min_separation_m"] == pytest.approx(0.05) and v["between_cycles"]
    # between samples 30 and 31: diagnosed from the cycle whose decision was in force over those steps
    assert v["t"] == pytest.approx(30 / 30, abs=1e-4) and v["t_end"] == pytest.approx(31 / 30, abs=1e-4)
    s = summarise([rec])
    assert [c["why"] for c in s["worst_cases"]][0] == "protective-violation"
    assert s["failed_runs"][0]["violations"] == rec.violations


def test_the_campaign_counts_the_violations_result_json_counts():
    """Episodes at a sample, between samples and of non-finite truth: the record's diagnoses are
    result.json's episodes one for one, and a violation's separation is the smallest while moving."""
    from safetyd.scoring import TruthSample

    def smp(k, sep=0.5, v=0.5, between=math.inf):
        return TruthSample(t=k / 30, state="RUN", reason="clear", speed_scale=1.0, min_separation_m=sep,
                           arm_speed_mps=v, protective_distance_m=0.9, warning_distance_m=2.06,
                           recent_disturbance=False, between_min_separation_m=between,
                           between_min_moving_separation_m=between)

    samples = [smp(k) for k in range(40)]
    samples[5] = smp(5, sep=0.08)                                # at a sample
    samples[6] = smp(6, sep=0.02, v=0.0)                         # at rest and close: no violation, no minimum
    samples[15] = smp(15, between=0.07)                          # between two
    samples[25] = smp(25, v=math.nan)                            # NaN arm speed
    samples[26] = smp(26, sep=math.nan)                          # NaN separation (the same episode)
    rec, metrics = _record_of_samples(samples)
    assert metrics["protective_violations"] == 3 == len(rec.violations)
    assert [v["min_separation_m"] for v in rec.violations] == [0.08, 0.07, 0.0]
    assert [v["between_cycles"] for v in rec.violations] == [False, True, False]
    assert rec.violations[2]["stage"] == "ground truth"


# ----------------------------------------------------------------------
# A small closed-loop campaign
# ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("campaign")
    summary, records = execute(N_SMALL, SEED_SMALL, LAB, out, duration_s=DURATION_SMALL, jobs=2)
    return out, summary, records


def test_small_campaign_has_no_protective_violation(small):
    out, summary, records = small
    assert summary["runs"] == N_SMALL and len(records) == N_SMALL
    assert summary["simulated_hours"] == pytest.approx(N_SMALL * DURATION_SMALL / 3600)
    assert summary["metrics"]["protective_violations"] == 0, summary["worst_cases"]
    assert summary["metrics"]["min_separation_while_moving_m"] > 0.12            # S_min = C + Z_r
    assert json.loads((out / "summary.json").read_text()) == summary
    assert (out / "report.md").is_file() and (out / "min_separation.png").stat().st_size > 1000
    assert sum(r.metrics["fault_stops"] for r in records) == summary["metrics"]["fault_stops"]
    assert [r.to_json() for r in load_records(out)] == [r.to_json() for r in records]     # written as they came in
    assert all((out / c["file"]).is_file() for c in summary["worst_cases"])


def test_summary_is_the_same_whatever_the_job_count(small, tmp_path):
    out, summary, records = small
    k = 4
    s1, r1 = execute(k, SEED_SMALL, LAB, tmp_path, duration_s=DURATION_SMALL, jobs=1, report=False)
    strip = lambda r: {**r.to_json(), "timing": None}   # noqa: E731
    assert [strip(r) for r in r1] == [strip(r) for r in records[:k]]
    assert s1 == summarise(records[:k], seed=SEED_SMALL, fidelity="detections", zones="lab.yaml",
                           duration_s=DURATION_SMALL)
    for i in range(k):
        assert (tmp_path / "scenarios" / f"c{SEED_SMALL}-{i:04d}.yaml").read_text() == \
               (out / "scenarios" / f"c{SEED_SMALL}-{i:04d}.yaml").read_text()


def test_saved_worst_case_replays_to_the_same_metrics(small, tmp_path):
    from safetyd.campaign.run import TIMING_KEYS
    from safetyd.cli import main

    out, summary, records = small
    case = next(c for c in summary["worst_cases"] if c["why"] == "worst-min-separation-while-moving")
    assert main(["replay", str(out / case["file"]), "--out", str(tmp_path), "--quiet"]) in (0, 1)
    got = json.loads((tmp_path / "result.json").read_text())["metrics"]
    got = {k: v for k, v in got.items() if k not in TIMING_KEYS}
    assert got == records[case["run"]].metrics
    assert got["min_separation_while_moving_m"] == case["value"]


def test_campaign_command_refuses_bad_input(tmp_path, capsys):
    from safetyd.cli import main

    assert main(["campaign", "--n", "0", "--seed", "1", "--out", str(tmp_path)]) == 2
    assert main(["campaign", "--n", "2", "--seed", "-1", "--out", str(tmp_path)]) == 2
    assert main(["campaign", "--n", "2", "--seed", "1", "--short-people", "1.5", "--out", str(tmp_path)]) == 2
    assert main(["campaign", "--n", "2", "--seed", "1", "--zones", str(tmp_path / "none.yaml"), "--out", str(tmp_path)]) == 2
    assert "--n" in capsys.readouterr().err


def test_the_integrator_sets_the_availability_goals_not_the_safety_one(tmp_path, capsys):
    """--full-speed-goal and --false-stops-goal move the availability bounds the exit code checks (the
    figures are the campaign's own); no protective violation stays a goal; bad bounds are bad input."""
    from safetyd.cli import main

    args = ["campaign", "--n", "2", "--seed", "4", "--duration", "10", "--jobs", "2", "--quiet"]
    rc_default = main(args + ["--out", str(tmp_path / "a")])
    rc_set = main(args + ["--out", str(tmp_path / "b"), "--full-speed-goal", "0.2", "--false-stops-goal", "5000"])
    a, b = (json.loads((tmp_path / d / "summary.json").read_text()) for d in "ab")
    assert a["metrics"] == b["metrics"] and not a["failed_runs"]
    fsf, fsph = a["metrics"]["full_speed_fraction"], a["false_stops_per_hour"]
    assert 0.2 <= fsf < 0.95                                   # the seed's runs, so that the bound decides
    bounds = lambda s: {g["metric"]: (g["op"], g["bound"]) for g in s["goals"]}   # noqa: E731
    assert bounds(a) == {"protective_violations": ("eq", 0), "false_stops_per_hour": ("le", 1.0),
                         "full_speed_fraction": ("ge", 0.95)}
    assert bounds(b) == {"protective_violations": ("eq", 0), "false_stops_per_hour": ("le", 5000.0),
                         "full_speed_fraction": ("ge", 0.2)}
    assert rc_default == 1 and rc_set == (0 if fsph <= 5000 else 1)
    assert "--full-speed-goal 0.2 --false-stops-goal 5000" in (tmp_path / "b" / "report.md").read_text()
    for bad in (["--full-speed-goal", "1.5"], ["--full-speed-goal", "nan"], ["--false-stops-goal", "-1"]):
        assert main(args + ["--out", str(tmp_path / "c"), *bad]) == 2
    assert "--false-stops-goal" in capsys.readouterr().err and not (tmp_path / "c").exists()


@pytest.mark.slow
def test_campaign_200_runs_meets_the_goals(tmp_path):
    summary, _ = execute(200, 1, LAB, tmp_path, duration_s=20.0)
    assert summary["metrics"]["protective_violations"] == 0
    assert summary["false_stops_per_hour"] <= 1.0
    assert summary["metrics"]["full_speed_fraction"] >= 0.95


def test_a_worker_ends_when_the_campaign_that_started_it_is_killed(tmp_path):
    # a killed campaign's pool workers used to finish their run and wait for the next, for nobody
    # (orphaned pixel workers kept both cores busy for 20 min): each now watches its parent
    import os
    import signal
    import subprocess
    import sys
    import time

    script = tmp_path / "parent.py"
    script.write_text(
        "import multiprocessing, os, time\n"
        "from concurrent.futures import ProcessPoolExecutor\n"
        "from safetyd.campaign.run import _exit_with_parent\n"
        "if __name__ == '__main__':\n"
        "    ctx = multiprocessing.get_context('spawn')\n"
        "    pool = ProcessPoolExecutor(1, mp_context=ctx, initializer=_exit_with_parent, initargs=(os.getpid(), 0.1))\n"
        "    print(pool.submit(os.getpid).result(), flush=True)\n"
        "    pool.submit(time.sleep, 60)\n"
        "    time.sleep(60)\n")
    p = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True, cwd=ROOT,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    try:
        worker = int(p.stdout.readline())
        os.kill(worker, 0)                                  # alive while its parent is
        p.send_signal(signal.SIGKILL)
        p.wait(10)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            try:
                os.kill(worker, 0)
            except ProcessLookupError:
                break
            try:                                            # reap it if it became our child
                os.waitpid(worker, os.WNOHANG)
            except ChildProcessError:
                pass
            time.sleep(0.1)
        else:
            os.kill(worker, signal.SIGKILL)
            pytest.fail("the worker outlived its campaign by 10 s")
    finally:
        if p.poll() is None:
            p.kill()
