"""Closed-loop replay: determinism, exit codes, recordings and regression replay."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from safetyd.recording import Recorder, read_recording, regression_replay
from safetyd.scenario import load_scenario
from sim.replay import run_scenario

DATA = Path(__file__).parent / "data"


def _decisions(res):
    return [(c.now, c.state.name, c.reason, c.command.mode.value, c.command.speed_scale, c.separation_m)
            for c in res.cycles]


def test_same_scenario_and_seed_give_the_same_decisions_bit_for_bit():
    ls = load_scenario(DATA / "short.yaml")
    a = run_scenario(ls)
    b = run_scenario(ls)
    assert _decisions(a) == _decisions(b)
    assert a.transitions == b.transitions and len(a.transitions) >= 2
    c = run_scenario(ls, seed=4)
    assert _decisions(c) != _decisions(a)          # the seed matters


def test_result_has_every_spec_metric_and_the_expectation_values():
    res = run_scenario(load_scenario(DATA / "short.yaml"))
    j = res.to_json()
    for k in ("min_separation_m", "min_separation_while_moving_m", "protective_violations", "max_time_to_stop_s",
              "false_stops", "blind_stops", "fault_stops", "full_speed_fraction", "reorient_error_deg",
              "track_recall", "id_switches", "position_rmse_m", "cycle_p50_ms", "cycle_p99_ms"):
        assert k in j["metrics"]
    assert j["expectations"][0] == {"expect": "protective_violations == 0", "passed": True, "value": 0}
    assert j["transitions"][0]["from"] == "STARTUP"


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "safetyd.cli", *args], capture_output=True, text=True)


def test_replay_exit_codes(tmp_path):
    r = _cli("replay", str(DATA / "must-fail.yaml"), "--out", str(tmp_path / "f"), "--quiet")
    assert r.returncode == 1, r.stderr
    assert "failed: never in STOP" in r.stderr
    out = json.loads((tmp_path / "f" / "result.json").read_text())
    assert out["passed"] is False and out["expectations"][1]["passed"] is True
    bad = tmp_path / "bad.yaml"
    bad.write_text((DATA / "short.yaml").read_text().replace("duration_s: 6", "duration_s: -6"))
    r = _cli("replay", str(bad), "--out", str(tmp_path / "b"))
    assert r.returncode == 2 and "duration_s" in r.stderr and "Traceback" not in r.stderr


def test_recording_regression_replay_reproduces_and_names_the_first_difference(tmp_path):
    ls = load_scenario(DATA / "short.yaml")
    rec = tmp_path / "run.mcap"
    recorder = Recorder(rec, ls)
    res = run_scenario(ls, recorder=recorder)
    recorder.close()
    zones, meta, cycles = read_recording(rec)
    assert meta["scenario"] == "short" and len(cycles) == len(res.cycles)
    # the perception outputs come back as they were, the blobs' half widths (finite or NaN) included
    ran = [b.half_width for c in res.cycles for o in c.outputs for b in o.blobs]
    back = [b.half_width for c in cycles for o in c.outputs for b in o.blobs]
    assert len(back) == len(ran) > 50 and any(math.isnan(v) for v in ran) and any(math.isfinite(v) for v in ran)
    assert all(a == b or (math.isnan(a) and math.isnan(b)) for a, b in zip(ran, back))
    ok, msg = regression_replay(rec)
    assert ok, msg
    # a recording whose decisions differ (another seed's run under this one's inputs) must fail
    ls2 = load_scenario(DATA / "short.yaml")
    tampered = tmp_path / "tampered.mcap"
    r2 = Recorder(tampered, ls2)
    run_scenario(ls2, recorder=_SwapDecisions(r2, res))
    r2.close()
    ok, msg = regression_replay(tampered)
    assert not ok and "first difference at cycle" in msg


class _SwapDecisions:
    """Records this run's inputs with a mismatching decision at one cycle."""

    def __init__(self, rec, other):
        self.rec, self.k = rec, 0

    def cycle(self, res):
        import dataclasses
        if self.k == 40:
            res = dataclasses.replace(res, reason="tampered")
        self.rec.cycle(res)
        self.k += 1

    def event(self, ev):
        self.rec.event(ev)


def test_cli_records_and_replays_a_recording(tmp_path):
    rec = tmp_path / "short.mcap"
    r = _cli("replay", str(DATA / "short.yaml"), "--out", str(tmp_path / "o"), "--record", str(rec), "--quiet")
    assert r.returncode == 0, r.stderr
    assert rec.stat().st_size > 1000
    r = _cli("replay", str(rec))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "reproduced exactly" in r.stdout
    # a truncated or foreign file is bad input (exit 2, named), not "decisions differ" (exit 1)
    truncated, junk = tmp_path / "truncated.mcap", tmp_path / "junk.mcap"
    truncated.write_bytes(rec.read_bytes()[:rec.stat().st_size // 2])
    junk.write_text("hello\n")
    for bad, why in ((truncated, "not a readable MCAP recording"), (junk, "no MCAP magic")):
        r = _cli("replay", str(bad))
        assert r.returncode == 2 and f"{bad}:1:1: (file): " in r.stderr and why in r.stderr, r.stdout + r.stderr
    # options that apply to scenarios are refused with a recording alone, not silently ignored
    for opt in (["--seed", "3"], ["--out", str(tmp_path / "r3")], ["--fidelity", "pixels"]):
        r = _cli("replay", str(rec), *opt)
        assert r.returncode == 2 and f"{opt[0]} applies to scenarios" in r.stderr, r.stderr
    assert not (tmp_path / "r3").exists()


def test_an_event_log_that_cannot_be_written_holds_the_arm_before_failing():
    from safetyd.daemon import Daemon
    from safetyd.types import CommandMode
    from sim.hardware import SimHardware
    from sim.replay import SimClock, world_spec
    from sim.world import World

    ls = load_scenario(DATA / "short.yaml")
    world = World(world_spec(ls))
    sent = []

    class Hw(SimHardware):
        def send(self, command):
            sent.append(command)
            super().send(command)

    class BrokenLog:      # takes STARTUP->STOP (1.6 s) and STOP->SLOW (4.7 s), then the disk is full
        calls = 0

        def write_all(self, events):
            BrokenLog.calls += 1
            if BrokenLog.calls > 2:
                raise OSError(28, "No space left on device")

    hw = Hw(world, detections=True)
    clock = SimClock()
    d = Daemon(ls.zones, hw, clock, BrokenLog(), use_detections=True)
    with pytest.raises(OSError):
        for k in range(12 * 30):                 # SLOW->RUN, once the person has left, cannot be logged
            clock.t = k / 30
            world.step_to(clock.t)
            d.step()
    assert any(c.mode == CommandMode.MOVE and c.speed_scale > 0 for c in sent)   # it was moving
    assert sent[-1].mode == CommandMode.HOLD and sent[-1].speed_scale == 0.0
    world.close()


class _ListLog:
    """An event log that keeps the events in memory."""

    def __init__(self):
        self.events = []

    def write_all(self, events):
        self.events.extend(events)


def _short_daemon(zones=None):
    """(daemon, world, clock, log): tests/data/short.yaml's world at detections fidelity and a daemon on it,
    with the scenario's zone file or ``zones``; step both with ``_advance``."""
    from safetyd.daemon import Daemon
    from sim.hardware import SimHardware
    from sim.replay import SimClock, world_spec
    from sim.world import World

    ls = load_scenario(DATA / "short.yaml")
    world = World(world_spec(ls))
    clock, log = SimClock(), _ListLog()
    d = Daemon(zones or ls.zones, SimHardware(world, detections=True), clock, log, use_detections=True)
    return d, world, clock, log


def _advance(d, world, clock, k):
    """Cycle k (30 Hz): the world to its time, then one daemon step."""
    clock.t = k / 30
    world.step_to(clock.t)
    return d.step()


def test_a_reload_that_changes_the_cameras_restarts_them_in_startup_not_in_fault():
    from safetyd.types import State

    d, world, clock, log = _short_daemon()
    zones = d.cfg
    perception = zones.perception.model_copy(update={"k_sigma": zones.perception.k_sigma + 0.5})
    new = zones.model_copy(update={"perception": perception})  # a camera-side change: models rebuilt
    states = []
    for k in range(10 * 30):
        if k == 4 * 30:
            assert d.sup_state.state != State.STARTUP
            d.request_reload(new)
        states.append((k / 30, _advance(d, world, clock, k).state))
    world.close()
    after = [s for t, s in states if t >= 4.0]
    assert State.FAULT not in after
    assert after[0] == State.STARTUP                              # held while the new cameras start
    assert after[-1] != State.STARTUP                             # and out again once they are ready
    restart = [e for e in log.events if e.kind == "transition" and e.to_state == "STARTUP"]
    assert len(restart) == 1 and restart[0].reason == "config_reloaded"


def test_a_reload_holds_the_arm_before_it_rebuilds_the_stages_and_reports_the_time_it_took():
    """Review finding: with --perception-processes a reload that changes the cameras starts workers
    inside the cycle (1.2-1.4 s measured), while the last command (RUN) stood; the runner then latched
    a cycle_overrun FAULT.  Now HOLD goes first, and the rebuild's time is reported apart."""
    import time as _time

    from safetyd.types import CommandMode, State

    d, world, clock, _ = _short_daemon()
    order = []
    send, configure = d.hw.send, d._configure
    d.hw.send = lambda c: (order.append(c.mode), send(c))[1]

    def slow_configure(cfg):
        order.append("configure")
        _time.sleep(0.2)                                   # a rebuild longer than health.max_cycle_s
        return configure(cfg)

    d._configure = slow_configure
    k = 0
    while True:                                            # to a cycle that commands motion
        res = _advance(d, world, clock, k)
        assert res.reconfigure_s == 0.0
        k += 1
        if res.command.mode == CommandMode.MOVE:
            break
        assert k < 10 * 30
    order.clear()
    perception = d.cfg.perception.model_copy(update={"k_sigma": d.cfg.perception.k_sigma + 0.5})
    d.request_reload(d.cfg.model_copy(update={"perception": perception}))
    res = _advance(d, world, clock, k)
    world.close()
    assert order[:2] == [CommandMode.HOLD, "configure"]      # held before the rebuild, not after
    assert 0.2 <= res.reconfigure_s <= res.compute_s
    assert res.state == State.STARTUP                      # new cameras: the arm stays held while they start


@pytest.mark.parametrize("held", ["FAULT", "STOP awaiting reset"])
def test_a_camera_reload_does_not_release_a_latched_fault_or_a_stop_that_awaits_reset(held):
    from dataclasses import replace

    from safetyd.types import State

    d, world, clock, _ = _short_daemon()
    for k in range(2 * 30):
        _advance(d, world, clock, k)
    st = State.FAULT if held == "FAULT" else State.STOP
    d.sup_state = replace(d.sup_state, state=st, needs_reset=held != "FAULT")
    perception = d.cfg.perception.model_copy(update={"k_sigma": d.cfg.perception.k_sigma + 0.5})
    d.request_reload(d.cfg.model_copy(update={"perception": perception}))
    res = _advance(d, world, clock, 2 * 30)
    world.close()
    assert res.state == st                       # not STARTUP, from which it would run again by itself


def test_a_handed_over_track_with_no_unseen_space_to_take_it_faults_the_daemon():
    """The tracker hands orphans over only when the daemon has an unseen space (coverage enabled); if one
    ever came without it, the person must not be dropped unaccounted: the cycle fails, and the supervisor
    latches FAULT (internal_error)."""
    from safetyd.types import State

    zones = load_scenario(DATA / "short.yaml").zones
    zones = zones.model_copy(update={"coverage": zones.coverage.model_copy(update={"enabled": False})})
    d, world, clock, log = _short_daemon(zones)
    assert d.unseen_space is None and not d.tracker.hand_over_to_unseen
    states = []
    for k in range(4 * 30):
        if k == 3 * 30:
            d.tracker._handed_over.append(((1.0, 0.0), 2.0))
        states.append(_advance(d, world, clock, k).state)
    world.close()
    assert State.FAULT not in states[:3 * 30] and states[-1] == State.FAULT
    fault = [e for e in log.events if e.to_state == "FAULT"]
    assert fault and fault[0].reason == "internal_error" and "handed over" in fault[0].detail


def test_the_pose_check_runs_after_the_command_and_its_mismatch_faults_the_next_cycle():
    """The encoder/vision cross-check is a diagnostic, off the path from a person to the stop: it runs once
    the cycle's command is sent, and a disagreement it finds latches FAULT in the next cycle's decision; a
    pose check that raises does the same (internal_error), never a cycle that moves on unchecked."""
    import numpy as np

    from safetyd.types import Frame, State

    for failure in ("mismatch", "raises"):
        d, world, clock, log = _short_daemon()
        sent, order = [], []
        send = d.hw.send
        d.hw.send = lambda c: (sent.append(c), order.append("send"), send(c))
        d.hw.read_frames = lambda: [Frame("left", 0, clock.t, np.zeros((4, 4, 3), np.uint8))]
        checks = []

        def check(frames, k_fail=3 * 30):
            order.append("check")
            checks.append(len(sent))
            if len(checks) == k_fail:
                if failure == "raises":
                    raise RuntimeError("mark estimator diverged")
                return 0.5                                  # 0.5 m > health.max_pose_error_m
            return 0.001
        d._check_pose = check
        states = [_advance(d, world, clock, k) for k in range(3 * 30 + 2)]
        world.close()
        # every cycle checks after its command, but the one whose decision latched the raised check's FAULT
        assert order[:2] == ["send", "check"] and order.count("check") == 3 * 30 + (2 if failure == "mismatch" else 1)
        assert checks[:3 * 30] == list(range(1, 3 * 30 + 1))  # check k came after command k
        assert State.FAULT not in [r.state for r in states[:3 * 30]]
        fault = states[3 * 30]                                # the cycle after the failing check
        assert states[3 * 30 - 1].state != State.FAULT and fault.state == State.FAULT
        reason = "pose_mismatch" if failure == "mismatch" else "internal_error"
        assert [e.reason for e in log.events if e.to_state == "FAULT"][:1] == [reason]
        if failure == "mismatch":
            assert fault.pose_error_m == 0.5 and states[3 * 30 - 1].pose_error_m == 0.001


def test_the_arm_does_not_start_before_the_cameras_have_confirmed_the_encoders():
    """An encoder offset present from power-on, with the mark never found: before, the pose check gave no
    estimate, nothing aged out (no estimate had ever agreed) and the arm ran on wrong joint angles.  Now,
    once the pose check has had frames for health.max_pose_check_age_s (2 s) without an estimate, the
    arm is held (STOP pose_unverified); the first agreeing estimate releases it."""
    import numpy as np

    from safetyd.types import CommandMode, Frame, State

    for first_estimate_k in (None, 6 * 30):
        d, world, clock, log = _short_daemon()
        d.hw.read_frames = lambda: [Frame("left", 0, clock.t, np.zeros((4, 4, 3), np.uint8))]
        sent = []
        send = d.hw.send
        d.hw.send = lambda c: (sent.append(c), send(c))
        checks = []
        d._check_pose = lambda frames: (checks.append(1), None if first_estimate_k is None
                                        or len(checks) < first_estimate_k else 0.001)[1]
        states = [_advance(d, world, clock, k) for k in range(9 * 30)]
        world.close()
        moving = [k for k, c in enumerate(sent) if c.mode == CommandMode.MOVE and c.speed_scale > 0]
        held = [r for r in states if r.reason == "pose_unverified"]
        assert held and held[0].now == pytest.approx(2.0 + 1 / 30, abs=0.05)   # 2 s after the first frames
        assert all(r.state in (State.STARTUP, State.STOP) for r in held)
        if first_estimate_k is None:
            assert moving == [] and states[-1].state == State.STOP and states[-1].reason == "pose_unverified"
        else:                       # released after the first estimate and the release dwell
            release = first_estimate_k / 30 + d.cfg.restart.release_dwell_s
            assert moving and moving[0] > first_estimate_k
            assert max(r.now for r in held) == pytest.approx(release, abs=0.1)


def test_a_shutdown_whose_event_cannot_be_logged_still_holds_the_arm():
    """SIGTERM's protective stop is logged before the HOLD, like every transition; a log that cannot be
    written must not leave the arm on its last MOVE (review finding: shutdown raised before the HOLD)."""
    from safetyd.types import CommandMode

    d, world, clock, log = _short_daemon()
    sent = []
    send = d.hw.send
    d.hw.send = lambda c: (sent.append(c), send(c))
    k = 0
    while not (sent and sent[-1].mode == CommandMode.MOVE and sent[-1].speed_scale > 0):
        _advance(d, world, clock, k)
        k += 1
        assert k < 30 * 30, "the arm never moved"

    def full(event):
        raise OSError(28, "No space left on device")
    log.write = full
    with pytest.raises(OSError):
        d.shutdown()
    world.close()
    assert sent[-1].mode == CommandMode.HOLD and sent[-1].speed_scale == 0.0


@pytest.mark.parametrize("reload", ["same file", "cameras changed"])
def test_a_reload_keeps_a_pose_mismatch_already_found(reload):
    """The pose check of cycle k runs after k's command; a SIGHUP reload at the start of k+1 must not
    drop what it found (review finding: the pending result was reset with the stages), nor may a
    reload that restarts the cameras in STARTUP forget a mismatch the supervisor already knows."""
    import numpy as np

    from safetyd.types import Frame, State

    d, world, clock, log = _short_daemon()
    d.hw.read_frames = lambda: [Frame("left", 0, clock.t, np.zeros((4, 4, 3), np.uint8))]
    n = [0]

    def check(frames):
        n[0] += 1
        return 0.5 if n[0] == 60 else None                  # one mismatch, then no estimate at all
    d._check_pose = check
    cfg = d.cfg
    if reload == "cameras changed":
        cfg = cfg.model_copy(update={"perception": cfg.perception.model_copy(
            update={"k_sigma": cfg.perception.k_sigma + 0.5})})
    states = []
    for k in range(75):
        if k == 60:
            d.request_reload(cfg)
        states.append(_advance(d, world, clock, k).state)
    world.close()
    assert State.FAULT not in states[:60] and states[60:] == [State.FAULT] * 15
    assert [e.reason for e in log.events if e.to_state == "FAULT"][:1] == ["pose_mismatch"]


def test_between_cycles_computes_the_true_separation_at_each_step_only_where_s_min_is_within_reach():
    """sim.replay.BetweenCycles at the world's own steps: the same separation truth_sample gives, at
    every step when S_min is within reach of the last one known, and nothing computed otherwise."""
    import math

    from sim.replay import BetweenCycles, truth_sample, world_spec
    from sim.world import World

    ls = load_scenario(DATA / "short.yaml")
    d, world, clock, _ = _short_daemon()
    res = _advance(d, world, clock, 0)
    probe = World(world_spec(ls))                      # a twin stepped alone, for the reference values
    always = BetweenCycles(world, s_min_m=1e9, person_mps=3.0, arm_mps=1.0)
    always.note(0.0, 1.0, may_move=True)
    never = BetweenCycles(world, s_min_m=-1.0, person_mps=3.0, arm_mps=1.0)
    never.note(0.0, 100.0, may_move=True)             # 101 m out of reach at 5 m/s for 20 s
    held = BetweenCycles(world, s_min_m=1e9, person_mps=3.0, arm_mps=1.0)
    held.note(0.0, 1.0, may_move=False)               # at rest and sent HOLD: stays at rest, not computed
    for b in (always, never, held):
        world.add_step_listener(b)
    ref = math.inf
    for k in range(1, 31):
        world.step_to(k / 30)
        for j in range(1, 9):                          # the twin at every one of the world's 240 Hz steps
            probe.step_to((k - 1) / 30 + j / 240)
            ref = min(ref, truth_sample(probe, ls.zones, res, []).min_separation_m)
    assert math.isfinite(always.min_sep) and always.min_sep == pytest.approx(ref, abs=1e-12)
    assert never.min_sep == math.inf and held.min_sep == math.inf
    world.close()
    probe.close()


# --- output folders and scenario names (review 2026-12-22): checked before anything runs

_SCENARIO = str(Path(__file__).resolve().parent.parent / "scenarios" / "approach-side.yaml")


@pytest.mark.parametrize("command", [["replay", "--quiet", _SCENARIO], ["demo", "--quiet"],
                                     ["campaign", "--n", "1", "--seed", "1", "--duration", "3", "--quiet"]])
@pytest.mark.parametrize("where, why", [("afile", "exists and is not a directory"), ("afile/sub", "Not a directory"),
                                        ("/proc/safetyd-x", "No such file or directory")])
def test_an_unusable_output_folder_is_one_line_and_exit_2(tmp_path, command, where, why):
    """--out an existing file, a file on the way, /proc/x: internal error (FileExistsError, NotADirectoryError,
    FileNotFoundError), exit 1, in replay, campaign and demo."""
    (tmp_path / "afile").write_text("")
    out = where if where.startswith("/") else str(tmp_path / where)
    r = _cli(*command, "--out", out)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip() == f"{out}:1:1: --out: cannot use as the output folder: {why}"


def test_two_scenarios_with_one_name_are_refused_before_running(tmp_path):
    """replay s/base.yaml s/base.yaml: two PASS lines with one path, the second overwrote the first."""
    r = _cli("replay", "--quiet", "--out", str(tmp_path / "o"), _SCENARIO, _SCENARIO)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == (f"{_SCENARIO}:2:1: name: scenario name 'approach-side' is also {_SCENARIO}'s: both "
                                f"would write {tmp_path / 'o' / 'approach-side'}")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("name", ["../../evil", "", "a/b", "..", "."])
def test_a_scenario_name_that_is_not_a_safe_folder_name_is_refused(tmp_path, name):
    from safetyd.errors import ConfigError
    text = Path(_SCENARIO).read_text()
    import re
    p = tmp_path / "s.yaml"
    p.write_text(re.sub(r"(?m)^name: .*$", f"name: {name!r}".replace("'", '"'), text).replace(
        "zones: ../zones/", f"zones: {Path(_SCENARIO).parent.parent / 'zones'}/"))
    with pytest.raises(ConfigError) as e:
        load_scenario(p)
    assert [str(i) for i in e.value.issues] == [
        f"{p}:2:1: name: name {name!r}: use letters, digits, '-', '_' and '.' only (not empty, not '.' or '..'): it "
        "names the scenario's output folder"]
