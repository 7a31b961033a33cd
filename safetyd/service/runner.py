"""The real-time loop of ``safetyd run``: one ``Daemon.step()`` per period, signals, notifications.

    every 1/cycle_hz seconds (anchored, so the rate does not drift):
        pending SIGHUP?   ask the reload worker to read and validate the zone file (a thread:
                          the cycles go on with the configuration in effect meanwhile)
        reload read?      take its result (one per cycle, in order): refused, or handed to the
                          daemon, which switches at the start of this cycle's step
        pending SIGTERM?  protective stop, flush the event log, STOPPING=1, exit 0
        pending SIGUSR2?  operator reset request (the supervisor decides)
        daemon.step()     sense -> decide -> events fsync'ed -> command
        publish           metrics, status document, one log line per event
        READY=1           once every required camera streams
        WATCHDOG=1        from this loop (between cycles, on time), every WATCHDOG_USEC/2:
                          a hung loop stops the pings

Signal handlers only set flags (``SignalFlags``); all work happens in the
loop, between cycles.

Test aid (documented in docs/service.md, off unless asked for): with
``SAFETYD_TEST_HOOKS=1`` in the environment, SIGUSR1 makes the loop hang
for good: no more cycles, commands or watchdog pings, exactly what a
deadlocked control loop looks like from outside (only SIGKILL ends it).
``SAFETYD_TEST_HANG_AFTER_S=N`` does the same N seconds after start.
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Callable, TextIO

import numpy as np

from safetyd import __version__
from safetyd.config import LoadedZones, load_zones_with_hash
from safetyd.service.http import ServiceMetrics, finite_or_none
from safetyd.service.notify import Notifier, NotifyError
from safetyd.service.reload import ReloadResult, ZoneReloader
from safetyd.types import Command, CommandMode, Event, Reason, State

AT_REST_MPS = 0.01            # SPEC section 6: an arm link slower than this is at rest
STATUS_EVERY_S = 1.0          # STATUS= refresh while nothing changes
NOTIFY_ERROR_EVERY_S = 5.0    # repeated notify failures are logged at most this often
SEND_ERROR_EVERY_S = 5.0      # commands the hardware did not take: logged at most this often


# --------------------------------------------------------------------------
# log lines
# --------------------------------------------------------------------------
class LineLog:
    """Plain lines for journald: one message per line, no colours, no time
    stamps (the journal adds them).  When stderr is connected to the journal
    (``$JOURNAL_STREAM``), every line starts with its syslog priority
    (``<6>`` info, ``<4>`` warning, ``<3>`` error), which journald strips and
    records as the priority.

    The control loop never waits for the stream: lines go to a queue that a
    writer thread empties, so a journal that stalls (a full stderr pipe
    blocks its writer) cannot stall the cycles.  A line that finds the queue
    full (QUEUE_LINES) is dropped and counted, and the next line written says
    how many were.  These are diagnostics: the record is the event log, whose
    every line is fsync'ed before its command.  ``flush`` waits, for a
    bounded time, until what was queued is written (the end of a run)."""

    PRIORITY = {"info": 6, "warning": 4, "error": 3}
    QUEUE_LINES = 10_000

    def __init__(self, stream: TextIO | None = None, journald: bool | None = None):
        self.stream = stream if stream is not None else sys.stderr
        self.journald = bool(os.environ.get("JOURNAL_STREAM")) if journald is None else journald
        self.dropped_total = 0
        self._queue: list[str] = []
        self._dropped = 0
        self._unwritten = 0                  # queued, or taken by the writer and not yet written
        self._cv = threading.Condition()
        self._writer = threading.Thread(target=self._write_loop, name="safetyd-log", daemon=True)
        self._writer.start()

    def _line(self, level: str, msg: str) -> None:
        text = " ".join(str(msg).split("\n"))
        prefix = f"<{self.PRIORITY[level]}>" if self.journald else ""
        word = "" if level == "info" else f"{level}: "
        with self._cv:
            if len(self._queue) >= self.QUEUE_LINES:
                self._dropped += 1
                self.dropped_total += 1
                return
            self._queue.append(f"{prefix}{word}{text}\n")
            self._unwritten += 1
            self._cv.notify_all()

    def _write_loop(self) -> None:
        while True:
            with self._cv:
                while not self._queue:
                    self._cv.wait()
                lines, self._queue = self._queue, []
                dropped, self._dropped = self._dropped, 0
            text = "".join(lines)
            if dropped:
                prefix = f"<{self.PRIORITY['warning']}>" if self.journald else ""
                text += f"{prefix}warning: {dropped} log line(s) dropped: the log stream did not take them in time\n"
            try:
                self.stream.write(text)
                self.stream.flush()
            except Exception:  # noqa: BLE001 - a closed or broken stderr: these lines are lost, the writer lives on
                pass
            with self._cv:
                self._unwritten -= len(lines)
                self._cv.notify_all()

    def flush(self, timeout_s: float = 2.0) -> bool:
        """Wait until every line queued so far is written, at most timeout_s; whether it was."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while self._unwritten > 0:
                left = deadline - time.monotonic()
                if left <= 0.0:
                    return False
                self._cv.wait(left)
        return True

    def info(self, msg: str) -> None:
        self._line("info", msg)

    def warning(self, msg: str) -> None:
        self._line("warning", msg)

    def error(self, msg: str) -> None:
        self._line("error", msg)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (int, str)):
        return str(v)
    return json.dumps(v, default=str, separators=(",", ":"))


def event_line(ev: Event) -> str:
    """One event as one key=value line; ``t`` to the microsecond, as in the log."""
    s = f"event t={ev.t:.6f} kind={ev.kind} from={ev.from_state} to={ev.to_state} reason={ev.reason}"
    if ev.person is not None:
        s += f" person={ev.person}"
    if ev.link is not None:
        s += f" link={ev.link}"
    for k, v in (ev.terms or {}).items():
        s += f" {k}={_fmt(v)}"
    if ev.detail:
        s += f" detail={json.dumps(ev.detail)}"
    return s


def _jsonable(x):
    """Status values: floats finite or None, numpy scalars to Python."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return finite_or_none(float(x))
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    return x


# --------------------------------------------------------------------------
# signals and test hooks
# --------------------------------------------------------------------------
@dataclass
class HangTestHook:
    """Test aids, off by default.  hang_on_sigusr1: SIGUSR1 hangs the loop.
    hang_after_s: hang this many seconds after the loop starts."""

    hang_on_sigusr1: bool = False
    hang_after_s: float | None = None

    @classmethod
    def from_environ(cls, environ: Mapping[str, str] | None = None) -> "HangTestHook":
        """Both hooks need SAFETYD_TEST_HOOKS=1 (a stray SAFETYD_TEST_HANG_AFTER_S alone does nothing);
        with it, a SAFETYD_TEST_HANG_AFTER_S that is not a finite number >= 0 raises ValueError."""
        env = os.environ if environ is None else environ
        if env.get("SAFETYD_TEST_HOOKS") != "1":
            return cls()
        after = env.get("SAFETYD_TEST_HANG_AFTER_S")
        if not after:
            return cls(hang_on_sigusr1=True)
        try:
            s = float(after)
        except ValueError:
            s = math.nan
        if not (math.isfinite(s) and s >= 0.0):
            raise ValueError(f"SAFETYD_TEST_HANG_AFTER_S={after!r} is not a number of seconds >= 0")
        return cls(hang_on_sigusr1=True, hang_after_s=s)


class SignalFlags:
    """SIGHUP -> reload, SIGTERM/SIGINT -> stop, SIGUSR2 -> operator reset request,
    SIGUSR1 -> hang (test hook only)."""

    def __init__(self):
        self.reload = False
        self.stop: str | None = None
        self.hang = False
        self.reset = False

    def install(self, hooks: HangTestHook) -> "SignalFlags":
        signal.signal(signal.SIGHUP, self._on_hup)
        signal.signal(signal.SIGTERM, self._on_stop)
        signal.signal(signal.SIGINT, self._on_stop)
        signal.signal(signal.SIGUSR2, self._on_usr2)
        signal.signal(signal.SIGUSR1, self._on_usr1 if hooks.hang_on_sigusr1 else signal.SIG_IGN)
        return self

    def _on_usr2(self, *_):
        self.reset = True

    def _on_hup(self, *_):
        self.reload = True

    def _on_stop(self, signum, _frame):
        self.stop = signal.Signals(signum).name

    def _on_usr1(self, *_):
        self.hang = True


# --------------------------------------------------------------------------
# the loop
# --------------------------------------------------------------------------
class Runner:
    """Runs ``daemon`` in real time until a stop signal; returns the exit code.

    daemon: ``safetyd.daemon.Daemon``.  hardware: the same object the daemon
    holds (the shutdown path keeps commanding HOLD through it).  zones: the
    configuration the daemon was built from (path and sha256).
    child: optional process handle with ``alive()`` and ``poll()`` (the
    simulator); when it exits the daemon stops with exit code 1, and so it
    does when the hardware's link is closed for good (``hardware.link_closed``).
    """

    def __init__(self, daemon, hardware, zones: LoadedZones, *, event_log, notifier: Notifier,
                 metrics: ServiceMetrics, log: LineLog, signals: SignalFlags, hooks: HangTestHook | None = None,
                 child=None, monotonic: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep):
        self.daemon = daemon
        self.hw = hardware
        self.zones = zones
        self.event_log = event_log
        self.notifier = notifier
        self.metrics = metrics
        self.log = log
        self.signals = signals
        self.hooks = hooks or HangTestHook()
        self.child = child
        self.mono = monotonic
        self.sleep = sleep
        self.ready = False
        self.cycles = 0
        self.events_total = 0
        self.last_event: dict | None = None
        self._pending: LoadedZones | None = None
        self._next_ping = -math.inf
        self._last_status_sent = -math.inf
        self._last_status_text = ""
        self._last_cycle = monotonic()
        self._notify_errors = 0
        self._send_errors_seen = 0
        self._last_send_error_log = -math.inf
        self._last_notify_error_log = -math.inf
        self._started = monotonic()
        self._status: dict = {"state": State.STARTUP.name, "ready": False, "cycle": 0, "events_total": 0}
        self.http_address: tuple[str, int] | None = None
        # the zone file is read and validated on this worker's thread, never in the loop
        self.reloader = ZoneReloader(zones.path, load=load_zones_with_hash)
        metrics.set_config(zones.path, zones.sha256)

    # status for the HTTP threads ---------------------------------------
    def status_document(self) -> dict:
        return self._status

    def last_cycle_monotonic(self) -> float:
        return self._last_cycle

    def hardware_link_error(self) -> str | None:
        """Why the hardware link is closed for good (``link_closed``), or None while it is up."""
        why = getattr(self.hw, "link_closed", None)
        return None if why is None else str(why)

    # --------------------------------------------------------------------
    def run(self) -> int:
        cfg = self.zones.config
        self.log.info(f"config {self.zones.path} sha256={self.zones.sha256}")
        wd = self.notifier.watchdog_interval_s
        self.log.info(f"control loop at {cfg.service.cycle_hz:g} Hz; watchdog "
                      + (f"ping every {wd:.3f} s" if wd else "off (no WATCHDOG_USEC)")
                      + ("; notify socket " + str(self.notifier.name) if self.notifier.enabled else "; not under systemd"))
        try:
            start = self.daemon.log_start(
                f"safetyd {__version__} pid {os.getpid()} started "
                f"{datetime.now(timezone.utc).isoformat(timespec='milliseconds')}; "
                f"config {self.zones.path} sha256={self.zones.sha256}")
        except Exception as e:  # noqa: BLE001 - no event log: no run (the arm stays held)
            self.log.error(f"the run's start event cannot be logged ({type(e).__name__}: {e})")
            return self._shutdown("event log not writable", 1)
        self._count_event(start)
        self.log.info(event_line(start))
        try:
            return self._loop()
        except Exception as e:  # noqa: BLE001 - anything the loop did not expect ends in the stop sequence
            self.log.error(f"internal error in the control loop ({type(e).__name__}: {e}); stopping")
            return self._shutdown("internal error", 1)

    def _loop(self) -> int:
        """The cycles, until a stop signal or a failure (the exit code)."""
        next_t = self.mono()
        self._overran = False
        while True:
            if self.signals.hang or (self.hooks.hang_after_s is not None
                                     and self.mono() - self._started >= self.hooks.hang_after_s):
                self._hang_forever()
            if self.signals.stop:
                return self._shutdown(f"{self.signals.stop} received", 0)
            if self.signals.reload:
                self.signals.reload = False
                self._request_reload()
            self._take_reload()
            if self.signals.reset:
                self.signals.reset = False
                self.log.info("SIGUSR2: operator reset requested (the supervisor accepts it only when inputs "
                              "are healthy and nobody is within protective distance)")
                self.daemon.request_reset()
            # a cycle that took longer than health.max_cycle_s is an input of the next one (FAULT)
            try:
                res = self.daemon.step(cycle_overrun=self._overran)
            except Exception as e:      # noqa: BLE001 - only an event log that cannot be written gets here
                self.log.error(f"the cycle failed ({type(e).__name__}: {e}); the arm was held: stopping")
                return self._shutdown("cycle failure", 1)
            max_cycle = self.zones.config.health.max_cycle_s
            # a reload's rebuild held the arm (Daemon.step sent HOLD first) and the cycle then decided on
            # inputs read after it: only the rest of the cycle counts, and the schedule starts again here
            busy = res.compute_s - res.reconfigure_s
            self._overran = busy > max_cycle
            if self._overran:
                self.log.warning(f"cycle overrun: {busy * 1e3:.0f} ms > health.max_cycle_s")
            if res.reconfigure_s > 0.0:
                next_t = self.mono()
                if res.reconfigure_s > max_cycle:
                    self.log.info(f"reload: the stages took {res.reconfigure_s * 1e3:.0f} ms to rebuild, "
                                  "the arm held meanwhile")
            self._publish(res)
            self._count_send_errors()
            self._watchdog()
            if self.child is not None and not self.child.alive():
                self.log.error(f"the simulator exited with code {self.child.poll()}; stopping")
                return self._shutdown("simulator gone", 1)
            link = self.hardware_link_error()
            if link is not None:
                # closed for good (a late, cut-off or malformed reply): no cycle can read the cell again,
                # so the run ends like one whose simulator died, and systemd's Restart= starts it again
                self.log.error(f"the hardware link is closed ({link}); stopping")
                return self._shutdown("hardware link closed", 1, detail=f"hardware link closed: {link}")
            period = 1.0 / self.zones.config.service.cycle_hz
            next_t += period
            now = self.mono()
            if now - next_t > max_cycle and not self._overran:
                # time lost outside the cycle (the process stopped or preempted, a slow notification;
                # a reload's read is the worker's, never the loop's) delays the next decision as much as a slow cycle does
                self._overran = True
                self.log.warning(f"loop late: the next cycle starts {(now - next_t) * 1e3:.0f} ms after its time "
                                 "> health.max_cycle_s")
            if now > next_t + period:          # more than a whole period late: count it, re-anchor
                self.metrics.overruns.inc()
                next_t = now
            else:
                self._sleep_until(next_t)

    def _sleep_until(self, t_wake: float) -> None:
        """Sleep to the next cycle; a watchdog ping due before it is sent on
        time from here (still this loop: a hung cycle never gets here)."""
        while True:
            now = self.mono()
            if self.notifier.watchdog_interval_s is not None and self._next_ping <= t_wake:
                if self._next_ping > now:
                    self.sleep(self._next_ping - now)
                self._watchdog()
                continue
            if t_wake > now:
                self.sleep(t_wake - now)
            return

    # --------------------------------------------------------------------
    def _publish(self, res) -> None:
        self.cycles += 1
        self._last_cycle = self.mono()
        d = self.daemon
        for ev in res.events:
            self._count_event(ev)
            self.log.info(event_line(ev))
            if ev.kind == "config":
                self._config_event(ev)
        self.metrics.observe_cycle(state=res.state, speed_scale=res.speed_scale, separation_m=res.separation_m,
                                   protective_m=res.protective_distance_m, warning_m=res.warning_distance_m,
                                   n_tracks=len(res.tracks), compute_s=res.compute_s, latency_s=res.latency_s)
        self.metrics.observe_cameras(d.camera_health, d.camera_last_stamp, res.now)
        if not self.ready and self._cameras_streaming():
            self.ready = True
            names = ", ".join(c.name for c in d.cfg.cameras)
            self.log.info(f"ready: cameras streaming ({names}); state {res.state.name}")
            self._notify("ready", self._status_text(res))
            self._last_status_sent = self.mono()
        elif self.ready:
            text = self._status_text(res)
            if (text.split(" ", 1)[0] != self._last_status_text.split(" ", 1)[0]
                    or self.mono() - self._last_status_sent >= STATUS_EVERY_S):
                self._notify("status", text)
                self._last_status_sent = self.mono()
                self._last_status_text = text
        self._status = self._status_doc(res)

    def _count_send_errors(self) -> None:
        """Commands the hardware could not take (``hardware.send_errors``, ``last_error``): counted in
        safetyd_hardware_send_errors_total, logged at most every SEND_ERROR_EVERY_S."""
        total = getattr(self.hw, "send_errors", None)
        if not isinstance(total, int) or total <= self._send_errors_seen:
            return
        self.metrics.send_errors.inc(total - self._send_errors_seen)
        self._send_errors_seen = total
        now = self.mono()
        if now - self._last_send_error_log >= SEND_ERROR_EVERY_S:
            self.log.error(f"commands not delivered to the hardware: {total} so far "
                           f"(last: {getattr(self.hw, 'last_error', None)}); its dead-man timeout holds the arm")
            self._last_send_error_log = now

    def _count_event(self, ev: Event) -> None:
        self.events_total += 1
        self.last_event = ev.to_json_dict()
        self.metrics.observe_event(ev)

    def _cameras_streaming(self) -> bool:
        d = self.daemon
        required = [c.name for c in d.cfg.cameras if c.required] or [c.name for c in d.cfg.cameras]
        return all(d.camera_health.get(n) is not None for n in required)

    @staticmethod
    def _status_text(res) -> str:
        sep = res.separation_m
        sep_s = f"{sep:.2f} m" if math.isfinite(sep) else "none"
        return (f"{res.state.name} ({res.reason}) nearest {sep_s}, S_p {res.protective_distance_m:.2f} m, "
                f"speed scale {res.speed_scale:.2f}")

    def _status_doc(self, res) -> dict:
        d = self.daemon
        cams = {}
        configured = {c.name for c in d.cfg.cameras}
        for name, h in d.camera_health.items():
            if name not in configured:         # (the daemon keeps none; a camera the file no longer names)
                continue
            s = d.camera_last_stamp.get(name)
            cams[name] = {"ready": bool(h and h.ready), "rebuilding": bool(h and h.rebuilding),
                          "frozen": bool(h and h.frozen), "dark": bool(h and h.dark),
                          "age_s": None if s is None else max(0.0, res.now - s)}
        doc = {
            "t": res.now, "cycle": self.cycles, "ready": self.ready, "state": res.state.name, "reason": res.reason,
            "speed_scale": res.speed_scale, "separation_m": res.separation_m,
            "protective_distance_m": res.protective_distance_m, "warning_distance_m": res.warning_distance_m,
            "latency_s": res.latency_s, "cycle_compute_s": res.compute_s, "tracks": len(res.tracks),
            "command": {"mode": res.command.mode.value, "speed_scale": res.command.speed_scale},
            "terms": res.terms, "cameras": cams, "events_total": self.events_total, "last_event": self.last_event,
            "config": {"path": self.zones.path, "sha256": self.zones.sha256},
            "http": None if self.http_address is None else f"{self.http_address[0]}:{self.http_address[1]}",
        }
        return _jsonable(doc)

    # --------------------------------------------------------------------
    def _notify(self, what: str, *args) -> None:
        try:
            getattr(self.notifier, what)(*args)
            if what == "watchdog" and self.notifier.enabled:
                self.metrics.watchdog_pings.inc()
        except NotifyError as e:
            self._notify_errors += 1
            self.metrics.notify_errors.inc()
            now = self.mono()
            if now - self._last_notify_error_log >= NOTIFY_ERROR_EVERY_S:
                self.log.error(f"{e} ({self._notify_errors} notify failures so far)")
                self._last_notify_error_log = now

    def _watchdog(self) -> None:
        iv = self.notifier.watchdog_interval_s
        if iv is None:
            return
        now = self.mono()
        if now >= self._next_ping:
            self._notify("watchdog")
            # anchored schedule: the mean interval is exactly iv
            self._next_ping = self._next_ping + iv if math.isfinite(self._next_ping) else now + iv
            if self._next_ping <= now:
                self._next_ping = now + iv

    # --------------------------------------------------------------------
    def _request_reload(self) -> None:
        """SIGHUP: the file is read and validated by the reload worker, off the loop."""
        if self.ready:
            self._notify("reloading")
        else:               # systemd has no READY=1 yet: RELOADING=1 (and the READY=1 after it) would give one
            self._notify("status", f"reloading {self.zones.path} while starting")
        self.log.info(f"SIGHUP: reloading {self.zones.path} (read and validated off the control loop; "
                      "the cycles go on with the configuration in effect)")
        self.reloader.request()

    def _take_reload(self) -> None:
        """At the start of a cycle: the oldest finished read of the zone file, if any."""
        res: ReloadResult | None = self.reloader.take()
        if res is None:
            return
        if res.zones is None:
            for line in res.errors:
                self.log.error(f"reload refused: {line}")
            self._refused(res.why)
            return
        new = res.zones
        served = getattr(self.hw, "camera_names", None)      # the cameras the hardware said it serves
        if served is not None:
            missing = [c.name for c in new.config.cameras if c.name not in served]
            if missing:
                names = ", ".join(missing)
                self.log.error(f"reload refused: {new.path}: camera(s) {names} not served by the hardware "
                               f"(it serves {', '.join(served) or 'none'})")
                self._refused(f"camera(s) {names} not served by the hardware")
                return
        old = self.zones.config.service
        for key in ("bind", "port", "event_log", "dead_man_s"):
            if getattr(new.config.service, key) != getattr(old, key):
                self.log.warning(f"service.{key} changed to {getattr(new.config.service, key)!r}: "
                                 f"takes effect at the next start (keeping {getattr(old, key)!r})")
        self._pending = new
        self.daemon.request_reload(new.config)     # applied at the start of this cycle's step

    def _refused(self, why: str) -> None:
        self.metrics.reloads.labels("refused").inc()
        self.log.warning(f"keeping the last good configuration sha256={self.zones.sha256}")
        self._after_reload(f"reload refused ({why}); running on sha256 {self.zones.sha256[:12]}")

    def _after_reload(self, text: str) -> None:
        """READY=1 ends a reload for systemd, but only once start-up is complete (the first READY=1
        says the cameras stream): before that, STATUS= only."""
        self._notify("ready" if self.ready else "status", text)

    def _config_event(self, ev: Event) -> None:
        new, self._pending = self._pending, None
        if new is None:
            return
        if ev.reason == Reason.CONFIG_RELOADED.value:
            self.zones = new
            self.metrics.reloads.labels("applied").inc()
            self.metrics.set_config(new.path, new.sha256)
            self.log.info(f"config reloaded: {new.path} sha256={new.sha256}")
            self._after_reload(f"config reloaded, sha256 {new.sha256[:12]}")
        else:
            self.log.error(f"reload not applied: {ev.detail}")
            self._refused("not applied")

    # --------------------------------------------------------------------
    def _hang_forever(self) -> None:
        self.log.warning("test hook: the control loop hangs now (no cycles, commands or watchdog pings); "
                         "only SIGKILL ends it")
        while True:
            time.sleep(3600)

    def _publish_stop(self) -> None:
        """/status and /metrics say STOP (shutdown), speed scale 0, HOLD, from the start of the stop
        sequence (the HOLD is commanded): not the last cycle's state while the arm brakes."""
        self.metrics.state.state(State.STOP.name)
        self.metrics.speed_scale.set(0.0)
        self._status = dict(self._status, state=State.STOP.name, reason=Reason.SHUTDOWN.value, speed_scale=0.0,
                            command={"mode": CommandMode.HOLD.value, "speed_scale": 0.0},
                            events_total=self.events_total, last_event=_jsonable(self.last_event))

    def _shutdown(self, why: str, code: int, detail: str | None = None) -> int:
        """Protective stop (logged, fsync'ed, then HOLD), STOPPING=1, HOLD
        until the arm is at rest (or its stopping time has passed twice over),
        close the event log."""
        d = self.daemon
        before = d.sup_state.state.name
        t_stop = d.clock.now()
        try:
            # logged, then HOLD; HOLD even when the log cannot be written
            stop = d.shutdown(detail=detail)
        except Exception as e:        # noqa: BLE001 - the arm is held below all the same
            self.log.error(f"{why}: the shutdown stop could not be logged ({type(e).__name__}: {e}); "
                           "the arm is held all the same")
            code = code or 1
        else:
            self._count_event(stop)   # the very event the log ends with (/status last_event)
            t_stop = stop.t
        self._publish_stop()
        self.log.info(f"{why}: protective stop ({before} -> STOP, reason shutdown)")
        self._notify("stopping", "stopping: protective stop")
        cfg = self.zones.config
        period = 1.0 / cfg.service.cycle_hz
        deadline = self.mono() + 2.0 * cfg.robot.stopping_time_s + 0.5
        speed = math.inf
        while True:
            try:
                j = self.hw.read_joints()
                links = d.arm.link_states(j.positions, j.velocities)
                ends = np.array([(np.linalg.norm(l.va), np.linalg.norm(l.vb)) for l in links], float)
                # a NaN reading is not "at rest" (Python's max() skips a NaN that does not come first)
                speed = float(ends.max(initial=0.0)) if np.isfinite(ends).all() else math.inf
            except Exception as e:      # noqa: BLE001 - whatever it is, the stop sequence goes on
                self.log.warning(f"cannot read the arm while stopping ({type(e).__name__}: {e}); "
                                 "its dead-man timeout holds it")
                break
            if speed < AT_REST_MPS or self.mono() > deadline:
                break
            self.hw.send(Command.hold(d.clock.now()))
            self._watchdog()
            self.sleep(period)
        if speed < AT_REST_MPS:
            self.log.info(f"arm at rest ({speed:.4f} m/s) {d.clock.now() - t_stop:.3f} s after the stop")
        elif math.isfinite(speed):
            self.log.warning(f"arm still at {speed:.3f} m/s {d.clock.now() - t_stop:.3f} s after the stop")
        else:
            self.log.warning(f"arm speed unknown (no finite reading) {d.clock.now() - t_stop:.3f} s after the stop; "
                             "HOLD was sent throughout")
        close = getattr(self.event_log, "close", None)
        if close is not None:
            try:
                close()
            except Exception as e:  # noqa: BLE001 - every event was fsync'ed as it was written
                self.log.error(f"closing the event log: {type(e).__name__}: {e}")
                code = code or 1
        self.log.info(f"event log closed ({self.events_total} events this run); exit {code}")
        self.log.flush()
        self._publish_stop()
        return code
