"""``safetyd run --sim`` as a real subprocess under a fake systemd.

The test binds its own NOTIFY_SOCKET (a datagram socket, like systemd's) and
records every notification with its arrival time; it reads the daemon's log
lines, its HTTP endpoints, its event log, and the simulator's status file
(the true arm state).  Three daemon runs:

- lifecycle: READY, STATUS, WATCHDOG cadence, good and bad reloads, metrics
  and status agreeing with the event log, SIGTERM -> arm at rest, exit 0;
- hang: SIGUSR1 (test hook) -> no more watchdog pings, the arm's dead-man holds it;
- crash: SIGKILL -> the arm stops within its dead-man time, every event the
  daemon acknowledged (logged) is in the event log.

Fidelity ``detections`` keeps them cheap; ports are chosen by the OS.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
import urllib.request
from datetime import datetime, timezone
from pathlib import Path

import pytest

from safetyd.eventlog import read_events

ROOT = Path(__file__).resolve().parent.parent
WATCHDOG_USEC = 1_000_000           # pings due every 0.5 s
DEAD_MAN_S = 0.25
START_TIMEOUT_S = 40.0

ZONES_SERVICE = f"service: {{cycle_hz: 30, bind: 127.0.0.1, port: 0, event_log: events.jsonl, dead_man_s: {DEAD_MAN_S}}}\n"


def write_zones(path: Path, extra: str = "") -> Path:
    text = (ROOT / "zones" / "lab.yaml").read_text()
    # the daemon and the simulator run in real time beside another test worker on 2 cores: a 100 ms
    # scheduling stall there is the test machine, not the daemon, so the overrun limit is relaxed here
    assert "health: {frame_timeout_s:" in text
    text = text.replace("health: {frame_timeout_s:", "health: {max_cycle_s: 0.5, frame_timeout_s:")
    path.write_text(text + ZONES_SERVICE + extra)
    return path


def write_scenario(path: Path, humans: str) -> Path:
    path.write_text(f"""version: 1
name: service-test
zones: zones.yaml
duration_s: 120
seed: 11
fidelity: detections
arm: {{task: sweep}}
humans:
{humans}
""")
    return path


FAR_PERSON = """  - id: far
    path:
      - {t: 0.0, xy: [4.5, 4.0]}
"""

# waits far away while the daemon starts, then walks to 2.6 m (inside the warning distance, outside S_p)
PASSER_BY = """  - id: walker
    path:
      - {t: 0.0, xy: [4.5, 4.0]}
      - {t: 4.0, xy: [4.5, 4.0]}
      - {t: 7.0, xy: [2.6, 0.8]}
"""


class FakeNotifySocket:
    """A datagram socket like systemd's; ``messages`` holds (monotonic, {KEY: VALUE})."""

    def __init__(self, address: str):
        self.address = address
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind("\0" + address[1:] if address.startswith("@") else address)
        self.sock.settimeout(0.2)
        self.messages: list[tuple[float, dict]] = []
        self._run = True
        self._t = threading.Thread(target=self._loop, daemon=True)
        self._t.start()

    def _loop(self):
        while self._run:
            try:
                data = self.sock.recv(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            kv = dict(line.split("=", 1) for line in data.decode().split("\n") if "=" in line)
            self.messages.append((time.monotonic(), kv))

    def times(self, key: str) -> list[float]:
        return [t for t, kv in self.messages if key in kv]

    def wait_for(self, key: str, after: float = 0.0, timeout: float = START_TIMEOUT_S) -> tuple[float, dict]:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for t, kv in list(self.messages):
                if key in kv and t >= after:
                    return t, kv
            time.sleep(0.01)
        raise AssertionError(f"no {key} notification within {timeout} s; got {self.messages[-5:]}")

    def close(self):
        self._run = False
        self.sock.close()


class DaemonProcess:
    """``python -m safetyd.cli run`` with stderr read line by line (time, text)."""

    def __init__(self, tmp: Path, scenario: Path, zones: Path, notify: str, env_extra: dict | None = None):
        self.tmp = tmp
        self.events_path = tmp / "events.jsonl"
        self.sim_socket = str(tmp / "sim.sock")
        self.status_path = Path(self.sim_socket + ".status.json")
        env = dict(os.environ, NOTIFY_SOCKET=notify, WATCHDOG_USEC=str(WATCHDOG_USEC), SAFETYD_TEST_HOOKS="1",
                   PYTHONUNBUFFERED="1")
        env.pop("WATCHDOG_PID", None)
        env.pop("JOURNAL_STREAM", None)
        env.update(env_extra or {})
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "safetyd.cli", "run", "--config", str(zones), "--sim", str(scenario),
             "--sim-socket", self.sim_socket, "--event-log", str(self.events_path)],
            cwd=tmp, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self.lines: list[tuple[float, str]] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.sim_pid: int | None = None

    def _read(self):
        for line in self.proc.stderr:
            self.lines.append((time.monotonic(), line.rstrip("\n")))

    def text(self) -> str:
        return "\n".join(l for _, l in self.lines)

    def wait_line(self, pattern: str, after: float = 0.0, timeout: float = START_TIMEOUT_S) -> re.Match:
        rx = re.compile(pattern)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for t, line in list(self.lines):
                m = rx.search(line)
                if m and t >= after:
                    return m
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.01)
        raise AssertionError(f"no log line matching {pattern!r}; log:\n{self.text()[-3000:]}")

    @property
    def port(self) -> int:
        return int(self.wait_line(r"http: listening on 127\.0\.0\.1:(\d+)").group(1))

    def get(self, path: str) -> bytes:
        with urllib.request.urlopen(f"http://127.0.0.1:{self.port}{path}", timeout=5) as r:
            return r.read()

    def status(self) -> dict:
        return json.loads(self.get("/status"))

    def arm(self) -> dict:
        for _ in range(50):
            try:
                doc = json.loads(self.status_path.read_text())
                self.sim_pid = doc["pid"]
                return doc
            except (FileNotFoundError, json.JSONDecodeError):
                time.sleep(0.01)
        raise AssertionError(f"no simulator status file {self.status_path}")

    def event_lines(self) -> list[tuple[str, str, str, str, str]]:
        """The events the daemon acknowledged on its log, as (t, kind, from, to, reason)."""
        rx = re.compile(r"^event t=(\S+) kind=(\S+) from=(\S+) to=(\S+) reason=(\S+)")
        return [m.groups() for _, l in self.lines if (m := rx.match(l))]

    def kill_all(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        try:
            pid = self.sim_pid or json.loads(self.status_path.read_text())["pid"]
            os.kill(pid, signal.SIGKILL)
        except (FileNotFoundError, ProcessLookupError, json.JSONDecodeError, KeyError):
            pass


def logged(ev: dict) -> tuple[str, str, str, str, str]:
    return (f"{ev['t']:.6f}", ev["kind"], ev["from"], ev["to"], ev["reason"])


def metric(exposition: str, name: str, labels: str = "") -> float:
    m = re.search(rf"^{re.escape(name)}{re.escape(labels)} (\S+)$", exposition, re.M)
    assert m, f"{name}{labels} not in the exposition"
    return float(m.group(1))


def start(tmp: Path, humans: str, notify_name: str, env_extra=None):
    zones = write_zones(tmp / "zones.yaml")
    scenario = write_scenario(tmp / "scenario.yaml", humans)
    notify = FakeNotifySocket(notify_name)
    d = DaemonProcess(tmp, scenario, zones, notify_name, env_extra)
    return zones, notify, d


# --------------------------------------------------------------------------
# run 1: the whole life of the service
# --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def lifecycle(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lifecycle")
    zones, notify, d = start(tmp, FAR_PERSON, str(tmp / "notify.sock"))
    rec: dict = {"zones": zones, "notify": notify, "daemon": d,
                 "first_sha": hashlib.sha256(zones.read_bytes()).hexdigest()}
    try:
        t_ready, ready = notify.wait_for("READY")
        rec["ready"] = ready
        d.wait_line(r"event t=\S+ kind=transition from=STARTUP to=RUN")
        time.sleep(3.0)                                   # watchdog pings at a steady state
        rec["arm_before_stop"] = d.arm()
        # endpoints: a consistent snapshot is one where status, metrics and status show the same cycle
        for _ in range(20):
            s1, m, s2 = d.status(), d.get("/metrics").decode(), d.status()
            if s1["cycle"] == s2["cycle"] == metric(m, "safetyd_cycles_total"):
                break
        rec["snapshot"] = (s1, m, read_events(d.events_path))
        rec["healthz"] = d.get("/healthz")
        # good reload
        good_text = zones.read_text().replace("warning_margin_m: 1.0", "warning_margin_m: 0.8")
        assert good_text != zones.read_text()
        zones.write_text(good_text)
        rec["good_sha"] = hashlib.sha256(good_text.encode()).hexdigest()
        t_hup = time.monotonic()
        rec["t_hup_usec"] = time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000
        d.proc.send_signal(signal.SIGHUP)
        d.wait_line(r"config reloaded: ", after=t_hup, timeout=10)
        rec["reloading"] = notify.wait_for("RELOADING", after=t_hup, timeout=5)
        rec["ready_after_reload"] = notify.wait_for("READY", after=rec["reloading"][0], timeout=5)
        rec["status_after_good"] = d.status()
        # bad reload: a string where a number belongs
        bad_text = good_text.replace("human_speed_mps: 1.6", 'human_speed_mps: "fast"')
        assert bad_text != good_text
        zones.write_text(bad_text)
        t_bad = time.monotonic()
        d.proc.send_signal(signal.SIGHUP)
        rec["refused_line"] = d.wait_line(r"reload refused: (.*)", after=t_bad, timeout=10).group(1)
        c0 = d.status()["cycle"]
        time.sleep(1.2)
        rec["status_after_bad"] = d.status()
        rec["cycles_after_bad"] = rec["status_after_bad"]["cycle"] - c0
        rec["pings_after_bad"] = [t for t in notify.times("WATCHDOG") if t > t_bad + 0.1]
        rec["events_after_bad"] = read_events(d.events_path)
        # SIGTERM
        rec["t_term"] = time.monotonic()
        d.proc.send_signal(signal.SIGTERM)
        rec["exit_code"] = d.proc.wait(20)
        d._reader.join(5)
        rec["t_exit"] = time.monotonic()
        rec["arm_after_exit"] = d.arm()
        rec["events_final"] = read_events(d.events_path)
        rec["stopping"] = notify.wait_for("STOPPING", timeout=1)
        rec["t_ready"] = t_ready
        yield rec
    finally:
        d.kill_all()
        notify.close()


def test_ready_is_sent_once_the_cameras_stream_with_state_in_status(lifecycle):
    ready = lifecycle["ready"]
    assert ready["READY"] == "1"
    assert re.match(r"(STARTUP|RUN|SLOW|STOP) \(", ready["STATUS"]), ready
    status_msgs = [kv["STATUS"] for t, kv in lifecycle["notify"].messages if "STATUS" in kv and "READY" not in kv]
    assert any(re.match(r"RUN \(clear\) nearest \d+\.\d\d m, S_p \d+\.\d\d m, speed scale 1\.00", s)
               for s in status_msgs), status_msgs[:5]
    log = lifecycle["daemon"].text()
    assert re.search(r"ready: cameras streaming \(left, right\)", log)


def test_watchdog_pings_on_an_anchored_schedule_at_half_watchdog_usec(lifecycle):
    pings = [t for t in lifecycle["notify"].times("WATCHDOG") if lifecycle["t_ready"] <= t <= lifecycle["t_term"]]
    gaps = [b - a for a, b in zip(pings, pings[1:])]
    half = WATCHDOG_USEC / 2e6
    assert len(gaps) >= 6, gaps
    # the schedule is anchored: the mean interval is WATCHDOG_USEC/2 however late a single ping was
    assert abs((pings[-1] - pings[0]) / len(gaps) - half) <= 0.02 * half, gaps
    assert abs(statistics.median(gaps) - half) <= 0.05 * half, gaps
    # most intervals within +-20 % (measured: within +-1 % on a quiet machine; the other test worker can
    # delay one ping by a cycle, and the anchored schedule then makes the next interval short)
    assert sum(abs(g - half) <= 0.2 * half for g in gaps) >= 0.75 * len(gaps), gaps
    assert max(gaps) < 0.8 * 2 * half, gaps      # never close to the watchdog timeout itself


def test_good_reload_takes_effect_and_is_logged_with_its_sha256(lifecycle):
    log = lifecycle["daemon"].text()
    assert f"config reloaded: {lifecycle['zones']} sha256={lifecycle['good_sha']}" in log
    t, kv = lifecycle["reloading"]
    assert kv["RELOADING"] == "1"
    assert 0 <= int(kv["MONOTONIC_USEC"]) - lifecycle["t_hup_usec"] < 2_000_000
    assert lifecycle["ready_after_reload"][1]["READY"] == "1"
    assert lifecycle["status_after_good"]["config"]["sha256"] == lifecycle["good_sha"]
    cfg_events = [e for e in lifecycle["events_final"] if e["kind"] == "config"]
    assert [e["reason"] for e in cfg_events] == ["config_reloaded"]


def test_bad_reload_is_refused_with_its_location_and_the_daemon_keeps_running(lifecycle):
    where = lifecycle["refused_line"]
    m = re.match(r"(.+zones\.yaml):(\d+):(\d+): ssm\.human_speed_mps: ", where)
    assert m, where
    line_no = int(m.group(2))
    bad_lines = lifecycle["zones"].read_text().splitlines()
    assert 'human_speed_mps: "fast"' in bad_lines[line_no - 1]
    st = lifecycle["status_after_bad"]
    assert st["config"]["sha256"] == lifecycle["good_sha"]          # the last good configuration
    assert st["state"] == "RUN"
    assert lifecycle["cycles_after_bad"] >= 25                        # ~30 Hz for 1.2 s
    assert len(lifecycle["pings_after_bad"]) >= 2
    assert [e["reason"] for e in lifecycle["events_after_bad"] if e["kind"] == "config"] == ["config_reloaded"]


def test_metrics_and_status_endpoints_agree_with_the_event_log(lifecycle):
    status, expo, events = lifecycle["snapshot"]
    assert status["events_total"] == len(events) >= 1
    assert logged(status["last_event"]) == logged(events[-1])
    assert status["state"] == events[-1]["to"] == "RUN"
    assert metric(expo, "safetyd_events_total") == len(events)
    assert metric(expo, "safetyd_state", '{safetyd_state="RUN"}') == 1.0
    assert metric(expo, "safetyd_state", '{safetyd_state="STOP"}') == 0.0
    assert metric(expo, "safetyd_speed_scale") == status["speed_scale"] == 1.0
    assert metric(expo, "safetyd_separation_meters") == pytest.approx(status["separation_m"], abs=1e-9)
    assert 4.5 < status["separation_m"] < 6.5                        # the person 6 m from the base
    assert metric(expo, "safetyd_protective_distance_meters") == pytest.approx(status["protective_distance_m"])
    assert metric(expo, "safetyd_camera_ready", '{camera="left"}') == 1.0
    assert metric(expo, "safetyd_camera_healthy", '{camera="right"}') == 1.0
    assert metric(expo, "safetyd_cycle_seconds_count") == status["cycle"]
    assert metric(expo, "safetyd_pipeline_latency_seconds") == pytest.approx(status["latency_s"])
    assert status["cameras"]["left"]["ready"] is True
    info = re.search(r'safetyd_config_info\{path="[^"]+",sha256="([0-9a-f]{64})"\}', expo)
    assert info and info.group(1) == status["config"]["sha256"] == lifecycle["first_sha"]
    assert lifecycle["healthz"] == b"ok\n"


def test_the_first_event_of_a_run_says_which_run_it_is(lifecycle):
    first = lifecycle["events_final"][0]
    assert (first["kind"], first["from"], first["to"], first["reason"]) == ("start", "STARTUP", "STARTUP", "startup")
    m = re.fullmatch(r"safetyd \S+ pid (\d+) started (\S+); config (.+) sha256=([0-9a-f]{64})", first["detail"])
    assert m, first["detail"]
    assert m.group(3) == str(lifecycle["zones"]) and m.group(4) == lifecycle["first_sha"]
    started = datetime.fromisoformat(m.group(2))
    assert started.tzinfo is not None and abs((datetime.now(timezone.utc) - started).total_seconds()) < 600
    assert sum(e["kind"] == "start" for e in lifecycle["events_final"]) == 1


def test_sigterm_brings_the_arm_to_rest_then_exits_0(lifecycle):
    assert lifecycle["arm_before_stop"]["max_link_speed_mps"] > 0.05       # it was moving
    assert lifecycle["exit_code"] == 0
    last = lifecycle["events_final"][-1]
    assert (last["kind"], last["to"], last["reason"]) == ("transition", "STOP", "shutdown")
    arm = lifecycle["arm_after_exit"]
    assert arm["exiting"] is True and arm["held"] is True
    assert arm["max_link_speed_mps"] < 0.01
    t_stop, kv = lifecycle["stopping"]
    assert kv["STOPPING"] == "1" and lifecycle["t_term"] <= t_stop <= lifecycle["t_exit"]
    log = lifecycle["daemon"].text()
    assert re.search(r"arm at rest \(0\.00\d\d m/s\)", log)
    assert "Traceback" not in log


# --------------------------------------------------------------------------
# run 2: the loop hangs (test hook) -> pings stop, the arm's dead-man holds it
# --------------------------------------------------------------------------
def test_a_hung_loop_stops_watchdog_pings_and_the_dead_man_holds_the_arm(tmp_path):
    _, notify, d = start(tmp_path, FAR_PERSON, f"@safetyd-test-{os.getpid()}-{time.monotonic_ns()}")
    try:
        notify.wait_for("READY")
        d.wait_line(r"kind=transition from=STARTUP to=RUN")
        time.sleep(0.6)
        assert d.arm()["max_link_speed_mps"] > 0.05
        t_usr1 = time.monotonic()
        d.proc.send_signal(signal.SIGUSR1)
        d.wait_line(r"test hook: the control loop hangs now", timeout=5)
        samples = []
        end = time.monotonic() + 1.6
        while time.monotonic() < end:
            samples.append((time.monotonic(), d.arm()))
            time.sleep(0.01)
        pings_before = [t for t in notify.times("WATCHDOG") if t < t_usr1]
        pings_after = [t for t in notify.times("WATCHDOG") if t > t_usr1 + 0.1]
        assert len(pings_before) >= 2
        assert pings_after == [], pings_after
        assert d.proc.poll() is None                                   # hung, not dead
        tripped = [t for t, a in samples if a["dead_man_tripped"]]
        assert tripped, "the dead-man never tripped"
        # the signal is seen at the next cycle boundary (<= 1/30 s), the status file is rewritten every 20 ms
        print(f"hang: dead-man tripped {tripped[0] - t_usr1:.3f} s after SIGUSR1")
        assert tripped[0] - t_usr1 <= DEAD_MAN_S + 0.15
        at_rest = [t for t, a in samples if a["max_link_speed_mps"] < 0.01 and a["held"]]
        print(f"hang: arm at rest {at_rest[0] - t_usr1:.3f} s after SIGUSR1" if at_rest else "hang: never at rest")
        assert at_rest and at_rest[0] - t_usr1 <= DEAD_MAN_S + 0.15 + 0.3 * 1.5 + 0.2   # + stopping time T_s
        with pytest.raises(OSError):
            d.get("/healthz")   # 503 -> urllib raises HTTPError (an OSError)
    finally:
        d.kill_all()
        notify.close()


# --------------------------------------------------------------------------
# run 3: SIGKILL -> the arm stops within its dead-man time; acknowledged events are on disk
# --------------------------------------------------------------------------
def test_sigkill_the_arm_stops_within_the_dead_man_time_and_acknowledged_events_are_logged(tmp_path):
    _, notify, d = start(tmp_path, PASSER_BY, str(tmp_path / "notify.sock"))
    try:
        notify.wait_for("READY")
        d.wait_line(r"kind=transition from=STARTUP to=RUN")
        d.wait_line(r"kind=transition from=RUN to=SLOW", timeout=10)
        moving = d.arm()
        assert moving["max_link_speed_mps"] > 0.01 and not moving["held"]
        acknowledged = d.event_lines()
        t_kill = time.monotonic()
        d.proc.send_signal(signal.SIGKILL)
        samples = []
        end = time.monotonic() + 1.2
        while time.monotonic() < end:
            samples.append(d.arm())
            time.sleep(0.005)
        assert d.proc.wait(5) == -signal.SIGKILL
        held = [a["monotonic"] for a in samples if a["held"]]
        print(f"kill: held {held[0] - t_kill:.3f} s after SIGKILL" if held else "kill: never held")
        assert held and held[0] - t_kill <= DEAD_MAN_S, held[:1]
        at_rest = [a["monotonic"] for a in samples if a["held"] and a["max_link_speed_mps"] < 0.01]
        print(f"kill: at rest {at_rest[0] - t_kill:.3f} s after SIGKILL" if at_rest else "kill: never at rest")
        assert at_rest and at_rest[0] - t_kill <= DEAD_MAN_S + 0.3 * 1.5 + 0.2     # + stopping time T_s
        d._reader.join(5)
        acknowledged = d.event_lines()            # everything it printed before it died
        on_disk = [logged(e) for e in read_events(d.events_path)]
        assert len(acknowledged) >= 2
        assert set(acknowledged) <= set(on_disk), (acknowledged, on_disk)
        assert on_disk[: len(acknowledged)] == acknowledged
    finally:
        d.kill_all()
        notify.close()
