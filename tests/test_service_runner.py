"""safetyd.service.runner with a fake daemon, a fake clock and a recording notifier (no processes)."""

from __future__ import annotations

import hashlib
import io
import math
import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from prometheus_client import CollectorRegistry

from safetyd.arm_model import ArmModel
from safetyd.config import load_zones_with_hash
from safetyd.daemon import CycleResult
from safetyd.service.http import ServiceMetrics
from safetyd.service.runner import LineLog, Runner, SignalFlags, HangTestHook, event_line
from safetyd.types import CameraHealth, Command, CommandMode, Event, JointState, Reason, State

ROOT = Path(__file__).resolve().parent.parent


class FakeTime:
    """The runner's clock.  before_sleep: called whenever the loop sleeps (the tests make a reload
    read by the worker thread finish there, so that the fake time stays deterministic)."""

    def __init__(self):
        self.t = 100.0
        self.before_sleep = None

    def monotonic(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        if self.before_sleep is not None:
            self.before_sleep()
        self.t += max(dt, 0.0)


class RecordingNotifier:
    enabled = True
    name = "fake"

    def __init__(self, interval: float | None, clock: FakeTime):
        self.watchdog_interval_s = interval
        self.clock = clock
        self.sent: list[tuple[float, str, tuple]] = []

    def __getattr__(self, what):
        if what in ("ready", "status", "watchdog", "reloading", "stopping"):
            return lambda *a: self.sent.append((self.clock.t, what, a)) or True
        raise AttributeError(what)

    def times(self, what: str) -> list[float]:
        return [t for t, w, _ in self.sent if w == what]


class FakeHardware:
    def __init__(self):
        self.commands: list[Command] = []

    def read_joints(self) -> JointState:
        return JointState(0.0, np.zeros(7), np.zeros(7))

    def send(self, c: Command) -> None:
        self.commands.append(c)


class FakeDaemon:
    """Steps in the runner's fake time; after request_reload, the next step
    reports the config event a real Daemon would."""

    def __init__(self, cfg, time_: FakeTime, stop_after_s: float, signals: SignalFlags, script=None):
        self.cfg = cfg
        self.time = time_
        self.clock = SimpleNamespace(now=lambda: time_.t - 100.0)
        self.arm = ArmModel.load("pa10")
        self.camera_health = {c.name: None for c in cfg.cameras}
        self.camera_last_stamp = {c.name: None for c in cfg.cameras}
        self.sup_state = SimpleNamespace(state=State.STARTUP)
        self.stop_at = time_.t + stop_after_s
        self.signals = signals
        self.script = script or {}
        self.overrun_inputs: list[bool] = []
        self.slow_steps: set[int] = set()
        self.steps = 0
        self.reloads: list = []
        self.resets: list[int] = []
        self.shutdowns = 0
        self._pending = None

    def request_reload(self, cfg) -> None:
        self._pending = cfg

    def request_reset(self) -> None:
        self.resets.append(self.steps)

    def shutdown(self, detail: str | None = None) -> Event:
        self.shutdowns += 1
        return Event(self.clock.now(), "transition", self.sup_state.state.name, "STOP", Reason.SHUTDOWN.value,
                     detail=detail or "")

    def log_start(self, detail: str) -> Event:
        self.started = detail
        return Event(self.clock.now(), "start", "STARTUP", "STARTUP", Reason.STARTUP.value, detail=detail)

    def step(self, cycle_overrun: bool = False) -> CycleResult:
        now = self.clock.now()
        self.overrun_inputs.append(cycle_overrun)
        events = []
        if self._pending is not None:
            self.cfg, self._pending = self._pending, None
            self.reloads.append(self.cfg)
            events.append(Event(now, "config", "RUN", "RUN", Reason.CONFIG_RELOADED.value))
        self.steps += 1
        for c in self.cfg.cameras:
            self.camera_health[c.name] = CameraHealth(c.name, now, self.steps, ready=True)
            self.camera_last_stamp[c.name] = now
        if self.steps == 2:
            events.append(Event(now, "transition", "STARTUP", "RUN", "clear"))
            self.sup_state = SimpleNamespace(state=State.RUN)
        action = self.script.get(self.steps)
        if action:
            action()
        if self.time.t >= self.stop_at:
            self.signals.stop = "SIGTERM"
        return CycleResult(now=now, state=self.sup_state.state, reason="clear", command=Command.hold(now), tracks=(),
                           separation_m=math.inf, protective_distance_m=0.8, warning_distance_m=1.8, speed_scale=1.0,
                           latency_s=0.05, pose_error_m=None, compute_s=0.5 if self.steps in self.slow_steps else 0.002,
                           events=tuple(events))


def _runner(tmp_path, interval=0.5, stop_after_s=3.0, script=None, zones_text=None):
    zpath = tmp_path / "zones.yaml"
    zpath.write_text(zones_text or (ROOT / "zones" / "lab.yaml").read_text())
    zones = load_zones_with_hash(zpath)
    ft = FakeTime()
    signals = SignalFlags()             # not installed: the test sets the flags itself
    daemon = FakeDaemon(zones.config, ft, stop_after_s, signals, script)
    notifier = RecordingNotifier(interval, ft)
    out = io.StringIO()
    log = LineLog(out, journald=False)
    metrics = ServiceMetrics(CollectorRegistry(), [c.name for c in zones.config.cameras])
    closed = []
    r = Runner(daemon, FakeHardware(), zones, event_log=SimpleNamespace(close=lambda: closed.append(1)),
               notifier=notifier, metrics=metrics, log=log, signals=signals, monotonic=ft.monotonic, sleep=ft.sleep)
    reloader = getattr(r, "reloader", None)
    if reloader is not None:
        ft.before_sleep = lambda: reloader.wait_idle(10.0)
    return SimpleNamespace(runner=r, daemon=daemon, notifier=notifier, out=out, metrics=metrics, zpath=zpath,
                           signals=signals, closed=closed, time=ft)


def test_watchdog_schedule_is_anchored_to_half_watchdog_usec(tmp_path):
    h = _runner(tmp_path, interval=0.5, stop_after_s=5.0)
    assert h.runner.run() == 0
    pings = h.notifier.times("watchdog")
    gaps = np.diff(pings)
    assert len(pings) >= 10
    # sent between cycles when due, not at the next cycle boundary: exact on a perfect clock, no drift
    assert np.all(np.abs(gaps - 0.5) <= 1e-9), gaps
    assert h.daemon.steps >= 5 * 30 - 1           # and the cycles still ran at 30 Hz


def test_no_watchdog_usec_means_no_pings(tmp_path):
    h = _runner(tmp_path, interval=None, stop_after_s=1.0)
    h.runner.run()
    assert h.notifier.times("watchdog") == []


def test_ready_once_cameras_stream_then_stop_sequence_on_sigterm(tmp_path):
    h = _runner(tmp_path, stop_after_s=1.0)
    assert h.runner.run() == 0
    kinds = [w for _, w, _ in h.notifier.sent if w != "watchdog"]
    assert kinds[0] == "ready" and kinds.count("ready") == 1
    assert kinds[-1] == "stopping"
    assert h.daemon.shutdowns == 1 and h.closed == [1]
    assert h.runner.events_total == 3              # the run's start, STARTUP -> RUN and the shutdown stop
    text = h.out.getvalue()
    assert "SIGTERM received: protective stop (RUN -> STOP, reason shutdown)" in text
    assert "arm at rest (0.0000 m/s)" in text
    assert "\x1b[" not in text                     # no colours


def test_good_reload_is_applied_at_the_next_cycle_and_logged_with_sha256(tmp_path):
    holder = {}
    good = (ROOT / "zones" / "lab.yaml").read_text().replace("warning_margin_m: 1.0", "warning_margin_m: 0.7")

    def hup():
        holder["h"].zpath.write_text(good)
        holder["h"].signals.reload = True

    h = holder["h"] = _runner(tmp_path, stop_after_s=1.0, script={5: hup})
    h.runner.run()
    assert [c.ssm.warning_margin_m for c in h.daemon.reloads] == [0.7]
    sha = hashlib.sha256(good.encode()).hexdigest()
    assert f"config reloaded: {h.zpath} sha256={sha}" in h.out.getvalue()
    kinds = [w for _, w, _ in h.notifier.sent if w not in ("watchdog", "status")]
    assert kinds[:3] == ["ready", "reloading", "ready"]
    assert h.runner.status_document()["config"]["sha256"] == sha


def test_bad_reload_is_refused_with_file_line_col_and_the_last_good_config_kept(tmp_path):
    holder = {}
    bad = (ROOT / "zones" / "lab.yaml").read_text().replace("radius_px: 235", "radius_px: -3", 1)

    def hup():
        holder["h"].zpath.write_text(bad)
        holder["h"].signals.reload = True

    h = holder["h"] = _runner(tmp_path, stop_after_s=1.0, script={5: hup})
    first_sha = h.runner.zones.sha256
    h.runner.run()
    assert h.daemon.reloads == []
    text = h.out.getvalue()
    line_no = next(i for i, l in enumerate(bad.splitlines(), 1) if "radius_px: -3" in l)
    assert f"error: reload refused: {h.zpath}:{line_no}:" in text
    assert "cameras[0].radius_px" in text
    assert f"keeping the last good configuration sha256={first_sha}" in text
    assert h.runner.zones.sha256 == first_sha
    assert h.daemon.steps >= 29                    # kept cycling for the whole second


def test_a_notify_failure_is_logged_not_raised(tmp_path):
    from safetyd.service.notify import NotifyError
    h = _runner(tmp_path, stop_after_s=0.5)

    def fail(*a):
        raise NotifyError("/run/nowhere", "WATCHDOG=1", "ConnectionRefusedError: Connection refused")

    h.notifier.watchdog = fail
    assert h.runner.run() == 0
    assert "error: notify 'WATCHDOG=1' to '/run/nowhere': ConnectionRefusedError" in h.out.getvalue()
    assert h.metrics.notify_errors._value.get() >= 1


def test_event_lines_are_one_line_key_value_with_microsecond_time():
    ev = Event(12.3456789, "transition", "RUN", "SLOW", "warning_distance", terms={"S_p": 0.812345, "v_h": 1.6},
               person=3, link="e2", detail="two\nlines")
    line = event_line(ev)
    assert "\n" not in line
    assert line.startswith("event t=12.345679 kind=transition from=RUN to=SLOW reason=warning_distance person=3 link=e2")
    assert " S_p=0.812345 v_h=1.6 " in line and line.endswith('detail="two\\nlines"')


def test_journald_lines_carry_syslog_priorities():
    out = io.StringIO()
    log = LineLog(out, journald=True)
    log.info("a")
    log.warning("b")
    log.error("c\nd")
    assert log.flush()
    assert out.getvalue() == "<6>a\n<4>warning: b\n<3>error: c d\n"


def test_a_stalled_log_stream_never_stalls_the_caller_and_what_it_drops_is_counted():
    """Review note: a journal that stalls (a full stderr pipe) blocked every log call in the control
    loop.  Lines are queued for a writer thread; a full queue drops and counts, and says so."""
    import threading as _threading
    import time as _time

    release = _threading.Event()

    class Stalled(io.StringIO):
        def write(self, text):
            release.wait()                           # the journal stops reading
            return super().write(text)

    out = Stalled()
    log = LineLog(out, journald=False)
    log.QUEUE_LINES = 50
    t0 = _time.perf_counter()
    for i in range(200):
        log.info(f"line {i}")
    assert _time.perf_counter() - t0 < 1.0           # 200 calls did not wait for the stream
    assert not log.flush(timeout_s=0.2)              # nothing written yet: flush gives up in time
    release.set()
    assert log.flush(timeout_s=5.0)
    lines = out.getvalue().splitlines()
    assert lines[0] == "line 0"                      # the writer's first batch (taken before the stall)
    # the queue holds 50, and the writer's first batch (taken before it stalled) at most 50 more
    assert 100 <= log.dropped_total <= 150
    assert f"warning: {log.dropped_total} log line(s) dropped: the log stream did not take them in time" in lines
    assert len(lines) == 200 - log.dropped_total + 1


def test_test_hooks_are_off_unless_asked_for():
    assert HangTestHook.from_environ({}) == HangTestHook(False, None)
    assert HangTestHook.from_environ({"SAFETYD_TEST_HOOKS": "1", "SAFETYD_TEST_HANG_AFTER_S": "2.5"}) == HangTestHook(True, 2.5)
    # a stray hang delay without SAFETYD_TEST_HOOKS=1 does nothing (review: it hung the production loop)
    assert HangTestHook.from_environ({"SAFETYD_TEST_HANG_AFTER_S": "2.5"}) == HangTestHook(False, None)
    for bad in ("soon", "nan", "-1", "inf"):
        with pytest.raises(ValueError, match="SAFETYD_TEST_HANG_AFTER_S"):
            HangTestHook.from_environ({"SAFETYD_TEST_HOOKS": "1", "SAFETYD_TEST_HANG_AFTER_S": bad})


def test_a_reload_of_a_file_that_is_not_utf8_is_refused_at_its_line_and_column(tmp_path):
    """Review finding: a Latin-1 byte made the reload raise UnicodeDecodeError out of the loop, which
    ended with no stop sequence; it is bad input, refused like any other."""
    holder = {}

    def hup():
        good = (ROOT / "zones" / "lab.yaml").read_bytes()
        holder["h"].zpath.write_bytes(good + b"# caf\xe9\n")
        holder["h"].signals.reload = True

    h = holder["h"] = _runner(tmp_path, stop_after_s=1.0, script={5: hup})
    first_sha = h.runner.zones.sha256
    assert h.runner.run() == 0
    assert h.daemon.reloads == [] and h.runner.zones.sha256 == first_sha
    n_lines = (ROOT / "zones" / "lab.yaml").read_bytes().count(b"\n")
    assert f"reload refused: {h.zpath}:{n_lines + 1}:6: (file): not UTF-8 text: byte 0xe9" in h.out.getvalue()
    assert h.daemon.steps >= 29                    # kept cycling for the whole second


def test_an_unexpected_error_outside_the_cycle_ends_in_the_stop_sequence(tmp_path):
    """Only Daemon.step was guarded: anything else in the loop that raised (publishing the cycle, a
    reload, a notification) left the process with no stop sequence."""
    h = _runner(tmp_path, stop_after_s=30.0)

    def broken(**kw):
        raise KeyError("boom")

    h.metrics.observe_cycle = broken
    assert h.runner.run() == 1
    assert h.daemon.shutdowns == 1 and h.notifier.times("stopping") and h.closed == [1]
    assert "internal error in the control loop (KeyError: 'boom'); stopping" in h.out.getvalue()


def test_sigusr2_asks_the_daemon_for_an_operator_reset_at_the_next_cycle(tmp_path):
    holder = {}

    def usr2():
        holder["h"].signals.reset = True

    h = holder["h"] = _runner(tmp_path, stop_after_s=0.5, script={4: usr2})
    h.runner.run()
    assert h.daemon.resets == [4]                   # requested before step 5, exactly once
    assert "SIGUSR2: operator reset requested" in h.out.getvalue()


def test_a_cycle_slower_than_max_cycle_s_is_an_overrun_input_of_the_next_cycle(tmp_path):
    h = _runner(tmp_path, stop_after_s=0.5)
    h.daemon.slow_steps = {3}                       # step 3 takes 0.5 s > health.max_cycle_s (0.10)
    h.runner.run()
    assert h.daemon.overrun_inputs[:5] == [False, False, False, True, False]
    assert "cycle overrun: 500 ms" in h.out.getvalue()


def test_a_cycle_that_raises_ends_in_the_stop_sequence_not_a_crash(tmp_path):
    """Daemon.step raises only when its event log cannot be written (it has held the arm first); the
    runner then runs its stop sequence (HOLD until at rest, STOPPING) and exits 1 (review finding: the
    exception left the process with no stop sequence)."""
    def full():
        raise OSError(28, "No space left on device")
    h = _runner(tmp_path, stop_after_s=30.0, script={5: full})
    assert h.runner.run() == 1
    assert h.daemon.steps == 5 and h.daemon.shutdowns == 1
    assert h.notifier.times("stopping") and h.closed == [1]
    text = h.out.getvalue()
    assert "the cycle failed (OSError: [Errno 28] No space left on device)" in text and "arm at rest" in text


def test_a_reload_whose_rebuild_held_the_arm_is_not_an_overrun(tmp_path):
    """Daemon.step sends HOLD before rebuilding the stages for a reload and reports the rebuild's time
    apart (reconfigure_s): the cycle that decided on inputs read after it is no overrun, and the
    schedule starts again from there (the "loop late" check would otherwise latch a FAULT)."""
    from dataclasses import replace as _replace

    h = _runner(tmp_path, stop_after_s=2.0)
    step = h.daemon.step

    def reload_cycle(cycle_overrun=False):
        res = step(cycle_overrun)
        if h.daemon.steps == 10:                     # this cycle rebuilt the stages in 1.3 s
            h.time.t += 1.3
            return _replace(res, compute_s=1.302, reconfigure_s=1.3)
        return res

    h.daemon.step = reload_cycle
    h.runner.run()
    assert not any(h.daemon.overrun_inputs)
    text = h.out.getvalue()
    assert "cycle overrun" not in text and "loop late" not in text
    assert "reload: the stages took 1300 ms to rebuild, the arm held meanwhile" in text


def test_time_lost_outside_the_cycle_is_an_overrun_too(tmp_path):
    """A stall between cycles (the process stopped or preempted, a slow reload) delays the next decision
    as a slow cycle does: the next step gets cycle_overrun (review finding: only step() was timed)."""
    h = _runner(tmp_path, stop_after_s=2.0)
    stall = lambda: setattr(h.time, "t", h.time.t + 0.35)      # noqa: E731 - 0.35 s > max_cycle_s 0.1
    h.daemon.script = {10: stall}
    h.runner.run()
    assert h.daemon.overrun_inputs[10] is True and not any(h.daemon.overrun_inputs[:10])
    assert not any(h.daemon.overrun_inputs[11:])
    assert "loop late: the next cycle starts" in h.out.getvalue()


def test_an_event_log_that_cannot_take_the_start_event_stops_the_run_before_any_cycle(tmp_path):
    h = _runner(tmp_path, stop_after_s=1.0)

    def unwritable(detail):
        raise OSError(28, "No space left on device")
    def unloggable_stop(detail=None):          # the shutdown's own event cannot be written either
        h.daemon.shutdowns += 1
        raise OSError(28, "No space left on device")
    h.daemon.log_start = unwritable
    h.daemon.shutdown = unloggable_stop
    assert h.runner.run() == 1               # (Daemon.shutdown sends HOLD before it raises: test_replay)
    assert h.daemon.steps == 0 and h.daemon.shutdowns == 1 and h.closed == [1]
    text = h.out.getvalue()
    assert "the run's start event cannot be logged (OSError: [Errno 28] No space left on device)" in text
    assert "the shutdown stop could not be logged" in text and "the arm is held all the same" in text


def test_the_start_event_names_the_version_process_time_and_configuration(tmp_path):
    h = _runner(tmp_path, stop_after_s=0.2)
    assert h.runner.run() == 0
    detail = h.daemon.started
    assert detail.startswith("safetyd 0.") and f"pid {os.getpid()} started 20" in detail
    assert detail.endswith(f"config {h.zpath} sha256={hashlib.sha256(h.zpath.read_bytes()).hexdigest()}")
    assert "event t=0.000000 kind=start from=STARTUP to=STARTUP reason=startup detail=" in h.out.getvalue()


def test_a_nan_velocity_while_stopping_is_not_at_rest_and_hold_is_sent_until_the_deadline(tmp_path):
    """Review finding: Python's max() skipped the NaN of one joint's velocity, so the stop sequence
    read "at rest (0.0000 m/s)" while the other joints moved at 1 rad/s and sent no more HOLDs."""
    h = _runner(tmp_path, stop_after_s=0.3)

    class MovingWithNaN(FakeHardware):
        def read_joints(self) -> JointState:
            qd = np.full(7, 1.0)
            qd[1] = math.nan
            return JointState(0.0, np.zeros(7), qd)

    h.runner.hw = hw = MovingWithNaN()
    assert h.runner.run() == 0
    stop = h.runner.zones.config
    period = 1.0 / stop.service.cycle_hz
    # HOLD every period from the stop to its deadline (2 x stopping time + 0.5 s), not zero times
    assert len(hw.commands) >= int((2.0 * stop.robot.stopping_time_s + 0.5) / period) - 1
    assert all(c.mode == CommandMode.HOLD for c in hw.commands)
    text = h.out.getvalue()
    assert "arm at rest" not in text and "arm speed unknown (no finite reading)" in text


def test_after_the_stop_the_status_last_event_is_the_event_the_log_ends_with(tmp_path):
    """Review finding: the runner counted an Event of its own, stamped with an earlier clock reading,
    not the one Daemon.shutdown wrote."""
    h = _runner(tmp_path, stop_after_s=0.3)
    ticks = iter(range(10**6))
    h.daemon.clock = SimpleNamespace(now=lambda: next(ticks) * 0.001)      # every reading later
    written = []
    shutdown = h.daemon.shutdown
    h.daemon.shutdown = lambda detail=None: written.append(shutdown(detail)) or written[-1]
    h.runner.run()
    assert h.runner.status_document()["last_event"] == written[0].to_json_dict()


def _slow_reads(monkeypatch, h_holder, release_step: int):
    """The zone file's read blocks until the daemon's step `release_step` (at most 3 s of real time):
    a file that takes long to parse.  Returns the record of what the read saw."""
    import threading

    import safetyd.service.runner as runner_mod

    seen = {"steps_at_return": [], "released": threading.Event()}
    real = runner_mod.load_zones_with_hash

    def slow(path):
        seen["released"].wait(3.0)
        seen["steps_at_return"].append(h_holder["h"].daemon.steps)
        return real(path)

    monkeypatch.setattr(runner_mod, "load_zones_with_hash", slow)
    return seen


@pytest.mark.parametrize("valid", [True, False])
def test_a_slow_reload_is_read_off_the_loop_which_cycles_on_the_old_config(tmp_path, monkeypatch, valid):
    """Review finding 1: the zone file was read in the control loop (60 zones: 187 ms, "loop late" and
    a latched FAULT cycle_overrun for a refused reload; the last command stood meanwhile).  The read is
    a worker's: the loop goes on cycling on the configuration in effect, on time, pinging the watchdog,
    and takes the result at the start of a cycle."""
    holder = {}
    lab = (ROOT / "zones" / "lab.yaml").read_text()
    text = (lab.replace("warning_margin_m: 1.0", "warning_margin_m: 0.7") if valid
            else lab.replace("radius_px: 235", "radius_px: -3", 1))
    seen = _slow_reads(monkeypatch, holder, release_step=20)

    def hup():
        holder["h"].zpath.write_text(text)
        holder["h"].signals.reload = True

    h = holder["h"] = _runner(tmp_path, interval=0.1, stop_after_s=1.5,
                              script={5: hup, 20: lambda: seen["released"].set()})
    # the loop waits for the worker only once the read may end (keeps the fake time deterministic)
    reloader = getattr(h.runner, "reloader", None)
    h.time.before_sleep = lambda: seen["released"].is_set() and reloader is not None and reloader.wait_idle(10.0)
    first_sha = h.runner.zones.sha256
    assert h.runner.run() == 0
    assert seen["steps_at_return"] == [20]          # 14 cycles ran while the file was being read
    assert not any(h.daemon.overrun_inputs)
    out = h.out.getvalue()
    assert "loop late" not in out and "cycle overrun" not in out
    pings = h.notifier.times("watchdog")
    assert max(b - a for a, b in zip(pings, pings[1:])) <= 0.1 + 1e-9      # the watchdog kept its schedule
    if valid:
        assert [c.ssm.warning_margin_m for c in h.daemon.reloads] == [0.7]
        assert h.runner.zones.sha256 == hashlib.sha256(text.encode()).hexdigest() != first_sha
    else:
        assert h.daemon.reloads == [] and h.runner.zones.sha256 == first_sha
        assert f"keeping the last good configuration sha256={first_sha}" in out
    assert h.daemon.steps >= 44                     # 1.5 s at 30 Hz


def test_two_reloads_are_applied_in_order_and_the_last_file_wins(tmp_path):
    holder = {}
    lab = (ROOT / "zones" / "lab.yaml").read_text()
    first = lab.replace("warning_margin_m: 1.0", "warning_margin_m: 0.7")
    second = lab.replace("warning_margin_m: 1.0", "warning_margin_m: 0.6")

    def hup(text):
        holder["h"].zpath.write_text(text)
        holder["h"].signals.reload = True

    h = holder["h"] = _runner(tmp_path, stop_after_s=1.0, script={5: lambda: hup(first), 7: lambda: hup(second)})
    assert h.runner.run() == 0
    assert [c.ssm.warning_margin_m for c in h.daemon.reloads] == [0.7, 0.6]
    sha = hashlib.sha256(second.encode()).hexdigest()
    assert h.runner.zones.sha256 == sha and h.runner.status_document()["config"]["sha256"] == sha
    out = h.out.getvalue()
    sha1 = hashlib.sha256(first.encode()).hexdigest()
    assert out.count("config reloaded: ") == 2
    assert out.index(f"config reloaded: {h.zpath} sha256={sha1}") < out.index(f"config reloaded: {h.zpath} sha256={sha}")


def test_a_closed_hardware_link_ends_the_run_with_the_stop_sequence_and_exit_1(tmp_path):
    """Review finding 3: after one reply later than its limit the link is closed for good; the daemon
    stayed in FAULT for ever, watchdog pinging, /healthz 200, and no reset could bring it back.  Now
    the run ends as when the simulator dies (stop sequence, the reason in the event, exit 1) so that
    systemd's Restart=on-failure starts it again."""
    holder = {}
    why = "simulator link: TimeoutError: message incomplete at its deadline (0 of 4 bytes)"

    def cut():
        holder["h"].runner.hw.link_closed = why

    h = holder["h"] = _runner(tmp_path, stop_after_s=30.0, script={5: cut})
    shutdowns = []
    h.daemon.shutdown = lambda **kw: shutdowns.append(kw) or Event(0.0, "transition", "RUN", "STOP", "shutdown",
                                                                      detail=kw.get("detail", ""))
    assert h.runner.hardware_link_error() is None
    assert h.runner.run() == 1
    assert h.daemon.steps == 5
    assert shutdowns == [{"detail": f"hardware link closed: {why}"}]
    assert h.notifier.times("stopping") and h.closed == [1]
    out = h.out.getvalue()
    assert f"error: the hardware link is closed ({why}); stopping" in out
    assert "hardware link closed: protective stop (RUN -> STOP, reason shutdown)" in out
    assert h.runner.hardware_link_error() == why


@pytest.mark.parametrize("valid", [True, False])
def test_a_reload_during_start_up_sends_status_only_never_ready_or_reloading(tmp_path, valid):
    """Review finding 4: a SIGHUP while the cameras were not streaming yet sent READY=1 (after the
    reload) before start-up was complete."""
    holder = {}
    lab = (ROOT / "zones" / "lab.yaml").read_text()
    text = (lab.replace("warning_margin_m: 1.0", "warning_margin_m: 0.7") if valid
            else lab.replace("radius_px: 235", "radius_px: -3", 1))

    def silent_cameras():
        d = holder["h"].daemon
        d.camera_health = {n: None for n in d.camera_health}

    def hup():
        silent_cameras()
        holder["h"].zpath.write_text(text)
        holder["h"].signals.reload = True

    script = {k: silent_cameras for k in range(1, 15)}
    script[3] = hup
    h = holder["h"] = _runner(tmp_path, stop_after_s=1.0, script=script)
    assert h.runner.run() == 0
    sent = [(w, a) for _, w, a in h.notifier.sent if w != "watchdog"]
    first_ready = next(i for i, (w, _) in enumerate(sent) if w == "ready")
    assert [w for w, _ in sent].count("ready") == 1 and "reloading" not in [w for w, _ in sent]
    before = [a[0] for w, a in sent[:first_ready]]
    assert before[0] == f"reloading {h.zpath} while starting"
    assert before[1].startswith("config reloaded, sha256 " if valid else "reload refused (1 error(s) in ")
    assert h.runner.ready and h.daemon.steps >= 29


def test_a_reload_naming_a_camera_the_hardware_does_not_serve_is_refused_by_name(tmp_path):
    """Review finding 5: renaming `left` to `left2` was accepted; the daemon then waited in STARTUP for
    a camera that never delivers, with no log line."""
    holder = {}
    renamed = (ROOT / "zones" / "lab.yaml").read_text().replace("name: left", "name: left2", 1)

    def hup():
        holder["h"].zpath.write_text(renamed)
        holder["h"].signals.reload = True

    h = holder["h"] = _runner(tmp_path, stop_after_s=1.0, script={5: hup})
    h.runner.hw.camera_names = ("left", "right")
    first_sha = h.runner.zones.sha256
    assert h.runner.run() == 0
    assert h.daemon.reloads == [] and h.runner.zones.sha256 == first_sha
    out = h.out.getvalue()
    assert (f"error: reload refused: {h.zpath}: camera(s) left2 not served by the hardware "
            "(it serves left, right)") in out
    assert f"keeping the last good configuration sha256={first_sha}" in out
    assert ("ready", ("reload refused (camera(s) left2 not served by the hardware); "
                      f"running on sha256 {first_sha[:12]}",)) in [(w, a) for _, w, a in h.notifier.sent]
    assert h.metrics.reloads.labels("refused")._value.get() == 1


def test_status_and_metrics_say_stop_from_the_start_of_the_stop_sequence(tmp_path):
    """Review finding 6: for 0.33 s after SIGTERM /status said SLOW, speed_scale 1.0, while the event log
    held the shutdown stop and the arm braked."""
    h = _runner(tmp_path, stop_after_s=1.0)
    seen = []
    read = h.runner.hw.read_joints

    def read_while_stopping():           # the stop sequence reads the arm until it is at rest
        exposition = h.metrics.exposition().decode()
        seen.append((dict(h.runner.status_document()), exposition))
        return read()

    h.runner.hw.read_joints = read_while_stopping
    assert h.runner.run() == 0
    doc, exposition = seen[0]
    assert (doc["state"], doc["reason"], doc["speed_scale"]) == ("STOP", "shutdown", 0.0)
    assert doc["command"] == {"mode": "hold", "speed_scale": 0.0}
    assert doc["last_event"]["reason"] == "shutdown" and doc["events_total"] == 3
    assert 'safetyd_state{safetyd_state="STOP"} 1.0' in exposition
    assert "safetyd_speed_scale 0.0" in exposition


def test_commands_the_hardware_did_not_take_are_counted_and_logged_at_most_every_5_s(tmp_path):
    """Review finding 9: RemoteHardware.send_errors and last_error were never logged or exported."""
    holder = {}

    def fail_send():
        hw = holder["h"].runner.hw
        hw.send_errors = getattr(hw, "send_errors", 0) + 1
        hw.last_error = "BrokenPipeError: [Errno 32] Broken pipe"

    script = {k: fail_send for k in range(5, 65)}       # 60 cycles, 2 s, each with a lost command
    h = holder["h"] = _runner(tmp_path, stop_after_s=3.0, script=script)
    h.runner.hw.send_errors = 0
    assert h.runner.run() == 0
    assert h.metrics.send_errors._value.get() == 60
    out = h.out.getvalue()
    line = ("error: commands not delivered to the hardware: 1 so far (last: BrokenPipeError: [Errno 32] Broken pipe); "
            "its dead-man timeout holds the arm")
    assert line in out and out.count("commands not delivered to the hardware") == 1
    assert "safetyd_hardware_send_errors_total 60.0" in h.metrics.exposition().decode()
