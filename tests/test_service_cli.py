"""``safetyd run`` refuses bad input with one line and exit 2, before starting anything."""

from __future__ import annotations

from pathlib import Path

from safetyd.cli import main

ROOT = Path(__file__).resolve().parent.parent


def test_run_without_sim_is_refused_in_one_line_with_exit_2(capsys):
    assert main(["run", "--config", str(ROOT / "zones" / "lab.yaml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["safetyd: run: no hardware driver in this build; use --sim SCENARIO to drive the simulator"]


def test_run_with_an_invalid_zone_file_names_file_line_col_and_exits_2(tmp_path, capsys):
    bad = tmp_path / "zones.yaml"
    bad.write_text((ROOT / "zones" / "lab.yaml").read_text().replace("fov_deg: 185", "fov_deg: 400", 1))
    assert main(["run", "--config", str(bad), "--sim", str(ROOT / "scenarios" / "approach-front.yaml")]) == 2
    err = capsys.readouterr().err
    line_no = next(i for i, l in enumerate(bad.read_text().splitlines(), 1) if "fov_deg: 400" in l)
    assert err.startswith(f"{bad}:{line_no}:")
    assert "cameras[0].fov_deg" in err and "Traceback" not in err


def test_run_needs_config(capsys):
    try:
        main(["run"])
    except SystemExit as e:
        assert e.code == 2
    else:
        raise AssertionError("argparse accepted a missing --config")
    assert "--config" in capsys.readouterr().err


def test_run_with_a_missing_scenario_exits_2(tmp_path, capsys):
    assert main(["run", "--config", str(ROOT / "zones" / "lab.yaml"), "--sim", str(tmp_path / "nope.yaml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope.yaml" in err[0]


def test_a_reader_that_goes_away_is_not_an_internal_error(monkeypatch, capsys):
    """`safetyd check ... | head -1`: the closed pipe made every later print raise BrokenPipeError,
    reported as "internal error"; it exits 141 (the shell's code for SIGPIPE), quietly."""
    import sys

    class Closed:
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

        def flush(self):
            pass

    monkeypatch.setattr(sys, "stdout", Closed())
    assert main(["check", "zones/lab.yaml"]) == 141
    assert "internal error" not in capsys.readouterr().err


def test_a_zone_file_that_is_not_utf8_is_bad_input_at_its_line_and_column(tmp_path, capsys):
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes(b"version: 1\n# caf\xe9\n")
    assert main(["check", str(bad)]) == 2
    assert f"{bad}:2:6: (file): not UTF-8 text: byte 0xe9" in capsys.readouterr().err
    bad.write_bytes(b"version: 1\n# \xc3\xa9 \xe9\n")          # a UTF-8 "é" before the bad byte
    assert main(["check", str(bad)]) == 2                 # the column counts characters: "# é " is 4
    assert f"{bad}:2:5: (file): not UTF-8 text: byte 0xe9" in capsys.readouterr().err


def _no_simulator(monkeypatch):
    import safetyd.remote_hardware as remote

    def refuse(*a, **kw):
        raise AssertionError("the simulator was started")

    monkeypatch.setattr(remote, "SimProcess", refuse)


def _run(*extra):
    return main(["run", "--config", str(ROOT / "zones" / "lab.yaml"), "--sim", str(ROOT / "scenarios" / "lab.yaml"),
                 *extra])


def test_an_event_log_that_is_a_directory_is_bad_input_before_the_simulator_starts(tmp_path, monkeypatch, capsys):
    """Review finding 8: IsADirectoryError was an internal error, exit 1, after the simulator started."""
    _no_simulator(monkeypatch)
    assert _run("--event-log", str(tmp_path)) == 2
    assert capsys.readouterr().err.strip().splitlines() == [f"safetyd: run: the event log {tmp_path} is a directory"]


def test_an_event_log_in_a_read_only_place_is_bad_input(tmp_path, monkeypatch, capsys):
    _no_simulator(monkeypatch)
    assert _run("--event-log", "/proc/safetyd-events.jsonl") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("safetyd: run: cannot write the event log /proc/safetyd-events.jsonl: ")


def test_a_simulator_socket_in_a_missing_directory_is_bad_input_before_the_simulator_starts(tmp_path, monkeypatch,
                                                                                             capsys):
    """Review finding 8: the simulator child died with a traceback, exit 1."""
    _no_simulator(monkeypatch)
    sock = tmp_path / "nowhere" / "sim.sock"
    assert _run("--event-log", str(tmp_path / "ev.jsonl"), "--sim-socket", str(sock)) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"safetyd: run: no directory {sock.parent} for the simulator socket {sock}"]


def test_a_port_in_use_ends_the_run_with_the_reason_in_its_event_log_line(tmp_path, monkeypatch, capsys):
    """Review finding 9: a port in use left a bare STARTUP -> STOP line in the event log, no reason."""
    import json
    import socket

    import numpy as np

    import safetyd.remote_hardware as remote
    from safetyd.types import JointState

    class Sim:
        pid, status_path = 0, str(tmp_path / "status.json")

        def __init__(self, *a, **kw):
            pass

        def alive(self):
            return True

        def stop(self):
            return 0

    class Hardware:
        camera_names = ("left", "right")

        def __init__(self, *a, **kw):
            self.clock = type("Clock", (), {"now": staticmethod(lambda: 1.0)})()
            self.sent = []

        def send(self, command):
            self.sent.append(command)

        def read_joints(self):
            return JointState(1.0, np.zeros(7), np.zeros(7))

        def close(self):
            pass

    monkeypatch.setattr(remote, "SimProcess", Sim)
    monkeypatch.setattr(remote, "RemoteHardware", Hardware)
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen(1)
    port = taken.getsockname()[1]
    zones = tmp_path / "zones.yaml"
    lab = (ROOT / "zones" / "lab.yaml").read_text()
    assert "service:" not in lab
    zones.write_text(lab + f"service: {{port: {port}}}\n")
    from safetyd.service.runner import Runner
    monkeypatch.setattr(Runner, "run", lambda self: 99)          # (never reached: no run without the port)
    ev = tmp_path / "ev.jsonl"
    try:
        assert main(["run", "--config", str(zones), "--sim", str(ROOT / "scenarios" / "lab.yaml"),
                     "--fidelity", "detections", "--event-log", str(ev)]) == 1
    finally:
        taken.close()
    why = f"cannot listen on 127.0.0.1:{port}: Address already in use"
    lines = [json.loads(l) for l in ev.read_text().splitlines()]
    assert [(e["kind"], e["to"], e["reason"], e["detail"]) for e in lines] == [("transition", "STOP", "shutdown", why)]
    assert f"error: {why}" in capsys.readouterr().err
