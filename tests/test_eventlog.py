"""Event log: append-only JSON lines, fsync before return, torn tail tolerated, survives SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from safetyd.eventlog import EventLog, EventLogError, encode, read_events, read_log
from safetyd.types import Event

ROOT = Path(__file__).resolve().parents[1]


def ev(i: int, **kw) -> Event:
    return Event(t=0.1 * i, kind="transition", from_state="RUN", to_state="SLOW", reason="warning_distance",
                 terms={"S": 1.5, "S_p": 0.9, "seq": i}, person=3, link="e2", **kw)


def test_events_round_trip_with_every_field(tmp_path):
    path = tmp_path / "events.jsonl"
    with EventLog(path) as log:
        log.write(ev(1))
        log.write({"t": 2.0, "kind": "config", "from": "RUN", "to": "RUN", "reason": "config_reloaded",
                   "terms": {}, "person": None, "link": None, "detail": "sha256 abc"})
    got = read_events(path)
    assert got[0] == {"t": 0.1, "kind": "transition", "from": "RUN", "to": "SLOW", "reason": "warning_distance",
                      "terms": {"S": 1.5, "S_p": 0.9, "seq": 1}, "person": 3, "link": "e2", "detail": ""}
    assert got[1]["kind"] == "config" and got[1]["detail"] == "sha256 abc"


def test_log_is_append_only_across_reopen(tmp_path):
    path = tmp_path / "events.jsonl"
    with EventLog(path) as log:
        log.write(ev(1))
    with EventLog(path) as log:
        log.write(ev(2))
    assert [e["terms"]["seq"] for e in read_events(path)] == [1, 2]


def test_each_write_is_on_disk_and_fsynced_before_it_returns(tmp_path):
    path = tmp_path / "events.jsonl"
    seen = []

    def fsync(fd: int) -> None:
        # at fsync time the bytes are already written to the file (no user-space buffer)
        seen.append(path.read_bytes().count(b"\n") if path.exists() else -1)
        os.fsync(fd)

    log = EventLog(path, fsync=fsync)
    assert seen == [0]                      # the new file's directory entry
    log.write(ev(1))
    log.write_all([ev(2), ev(3)])           # one fsync for a cycle's batch
    log.write_all([])
    assert seen == [0, 1, 3]
    log.close()


def test_non_finite_and_numpy_values_are_written_as_valid_json(tmp_path):
    path = tmp_path / "events.jsonl"
    e = Event(1.0, "transition", "STOP", "RUN", "clear",
              terms={"S": float("inf"), "x": np.float64(0.5), "n": np.int64(3), "v": np.array([1.0, np.nan])})
    line = encode(e)
    json.loads(line)                        # strict JSON, no NaN tokens
    with EventLog(path) as log:
        log.write(e)
    got = read_events(path)[0]["terms"]
    assert got == {"S": "inf", "x": 0.5, "n": 3, "v": [1.0, "nan"]}


def test_reader_drops_a_torn_last_line(tmp_path):
    path = tmp_path / "events.jsonl"
    with EventLog(path) as log:
        log.write(ev(1))
        log.write(ev(2))
    with open(path, "ab") as f:
        f.write(encode(ev(3))[:25])         # the crash tore the third line
    r = read_log(path)
    assert [e["terms"]["seq"] for e in r.events] == [1, 2] and r.torn_tail


def test_a_torn_last_line_is_cut_off_when_the_log_is_opened_again(tmp_path):
    """A restart after a crash mid-write appends after the torn line's start, not onto it (review
    finding: the next event merged into it and the whole file became unreadable)."""
    path = tmp_path / "events.jsonl"
    with EventLog(path) as log:
        log.write(ev(1))
        log.write(ev(2))
    torn = encode(ev(3))[:25]
    with open(path, "ab") as f:
        f.write(torn)
    with EventLog(path) as log:
        assert log.repaired_bytes == len(torn)
        log.write(ev(4))
    r = read_log(path)
    assert [e["terms"]["seq"] for e in r.events] == [1, 2, 4] and not r.torn_tail


def test_events_that_cannot_be_written_are_echoed_to_stderr(tmp_path, capsys):
    """A full disk: the events taken back are the run's only record of why it stopped (review 16, service
    finding 9): they go to stderr, the journal under systemd, whole."""
    def full(fd):
        raise OSError(28, "No space left on device")
    with EventLog(tmp_path / "events.jsonl") as log:
        log.write(ev(1))
        capsys.readouterr()
        log._fsync = full
        with pytest.raises(OSError):
            log.write_all([ev(2), ev(3)])
    err = capsys.readouterr().err
    head, *lines = err.splitlines()
    assert head == (f"event log {tmp_path / 'events.jsonl'}: not written (OSError: [Errno 28] No space left on "
                    "device); the events were:")
    assert [json.loads(line)["terms"]["seq"] for line in lines] == [2, 3]


def test_a_batch_that_cannot_be_written_whole_is_taken_back(tmp_path):
    """A full disk mid-batch: the events of a batch whose command was never sent (the caller holds the
    arm instead) are not left half on disk, and the next write appends to a clean file."""
    path = tmp_path / "events.jsonl"
    with EventLog(path) as log:
        log.write(ev(1))
        real_write, calls = os.write, []

        def short_then_full(fd, data):
            calls.append(len(data))
            if len(calls) == 1:
                return real_write(fd, bytes(data[:40]))      # part of the batch reaches the file
            raise OSError(28, "No space left on device")
        os.write = short_then_full
        try:
            with pytest.raises(OSError):
                log.write_all([ev(2), ev(3)])
        finally:
            os.write = real_write
        assert path.read_bytes() == encode(ev(1))
        log.write(ev(4))
    assert [e["terms"]["seq"] for e in read_log(path).events] == [1, 4]


@pytest.mark.parametrize("how", ["deleted", "renamed (logrotate)"])
def test_a_log_deleted_or_renamed_away_is_created_again_at_its_path(tmp_path, how):
    path = tmp_path / "events.jsonl"
    with EventLog(path) as log:
        log.write(ev(1))
        if how == "deleted":
            path.unlink()
        else:
            path.rename(tmp_path / "events.jsonl.1")
        log.write(ev(2))
    assert [e["terms"]["seq"] for e in read_log(path).events] == [2]
    if how != "deleted":
        assert [e["terms"]["seq"] for e in read_log(tmp_path / "events.jsonl.1").events] == [1]


def test_a_log_that_cannot_be_created_again_never_touches_a_descriptor_it_no_longer_owns(tmp_path):
    """Review finding: with the log's directory gone, the write closed the old descriptor but kept its
    number; the next write (the shutdown's stop, at once) closed whatever the process had opened with
    that number since: the simulator's socket, an HTTP client, a worker's pipe."""
    import shutil
    import socket

    state = tmp_path / "state"
    state.mkdir()
    log = EventLog(state / "events.jsonl")
    log.write(ev(1))
    shutil.rmtree(state)                                    # the service's state directory removed
    with pytest.raises(FileNotFoundError):
        log.write(ev(2))                                    # cannot be written: the caller holds the arm
    a, b = socket.socketpair()                              # the next descriptors the process opens
    try:
        with pytest.raises(FileNotFoundError):
            log.write(ev(3))
        a.sendall(b"x")                                     # still ours: not closed by the log
        assert b.recv(1) == b"x"
        log.close()                                         # and closing raises nothing
        state.mkdir()
        with EventLog(state / "events.jsonl") as again:     # a directory back: a new log works
            again.write(ev(4))
        assert [e["terms"]["seq"] for e in read_log(state / "events.jsonl").events] == [4]
    finally:
        a.close()
        b.close()


def test_reader_refuses_damage_before_the_last_line(tmp_path):
    path = tmp_path / "events.jsonl"
    path.write_bytes(encode(ev(1)) + b"{not json\n" + encode(ev(3)))
    with pytest.raises(EventLogError) as e:
        read_events(path)
    assert e.value.line == 2 and "events.jsonl:2" in str(e.value)


WRITER = textwrap.dedent("""
    import sys
    from safetyd.eventlog import EventLog
    from safetyd.types import Event
    log = EventLog(sys.argv[1])
    i = 0
    while True:
        log.write(Event(i * 0.01, "transition", "RUN", "SLOW", "warning_distance", {"seq": i}, 1, "e2", "x" * 200))
        print(i, flush=True)        # acknowledged: write() has returned
        i += 1
""")


def test_every_acknowledged_event_survives_sigkill_of_the_writer(tmp_path):
    path = tmp_path / "events.jsonl"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, env=env, text=True)
    acked = []
    try:
        for line in proc.stdout:
            acked.append(int(line))
            if len(acked) >= 150:
                break
        proc.send_signal(signal.SIGKILL)    # mid-run: the writer is still looping
        rest = proc.stdout.read()
        acked += [int(x) for x in rest.split()]
    finally:
        proc.kill()
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    got = [e["terms"]["seq"] for e in read_events(path)]
    assert len(acked) >= 150
    assert got[:len(acked)] == acked                    # every acknowledged event, in order
    assert len(got) - len(acked) <= 1                   # at most one written but not yet acknowledged
