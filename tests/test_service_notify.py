"""safetyd.service.notify: the sd_notify protocol against sockets the test binds."""

from __future__ import annotations

import os
import socket
import time

import pytest

from safetyd.service.notify import Notifier, NotifyError, one_line, socket_address, watchdog_interval


def _listen(address: str) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(socket_address(address))
    s.settimeout(2.0)
    return s


def test_ready_and_status_reach_a_path_socket_as_key_value_lines(tmp_path):
    addr = str(tmp_path / "notify.sock")
    srv = _listen(addr)
    n = Notifier.from_environ({"NOTIFY_SOCKET": addr})
    assert n.enabled and n.watchdog_interval_s is None
    assert n.ready("RUN (clear) nearest 2.10 m") is True
    assert srv.recv(4096) == b"READY=1\nSTATUS=RUN (clear) nearest 2.10 m"
    assert n.status("line one\nline two") is True
    assert srv.recv(4096) == b"STATUS=line one / line two"
    assert n.watchdog() and srv.recv(4096) == b"WATCHDOG=1"
    assert n.stopping() and srv.recv(4096) == b"STOPPING=1"
    assert n.sent == 4


def test_abstract_socket_name_starting_with_at_is_used_without_a_file():
    name = f"@safetyd-notify-test-{os.getpid()}-{time.monotonic_ns()}"
    srv = _listen(name)
    n = Notifier(name)
    n.watchdog()
    assert srv.recv(4096) == b"WATCHDOG=1"
    assert socket_address(name) == "\0" + name[1:]


def test_reloading_carries_the_monotonic_clock_in_microseconds(tmp_path):
    addr = str(tmp_path / "n.sock")
    srv = _listen(addr)
    before = time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000
    Notifier(addr).reloading()
    after = time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000
    lines = dict(l.split("=", 1) for l in srv.recv(4096).decode().split("\n"))
    assert lines["RELOADING"] == "1"
    assert before <= int(lines["MONOTONIC_USEC"]) <= after


def test_a_missing_listener_raises_with_address_message_and_cause(tmp_path):
    addr = str(tmp_path / "nobody.sock")
    n = Notifier(addr)
    with pytest.raises(NotifyError) as e:
        n.ready()
    assert e.value.address == addr
    assert e.value.message == "READY=1"
    assert "FileNotFoundError" in e.value.cause
    # a listener that went away after binding: connection refused
    srv = _listen(addr)
    assert n.watchdog()
    srv.close()
    with pytest.raises(NotifyError, match="ConnectionRefusedError"):
        n.watchdog()


def test_without_notify_socket_every_call_is_a_no_op():
    n = Notifier.from_environ({})
    assert not n.enabled
    assert n.ready() is False and n.watchdog() is False and n.stopping() is False


def test_watchdog_interval_is_half_of_watchdog_usec_and_only_for_this_pid():
    assert watchdog_interval({"WATCHDOG_USEC": "1000000"}, pid=42) == pytest.approx(0.5)
    assert watchdog_interval({"WATCHDOG_USEC": "3000000", "WATCHDOG_PID": "42"}, pid=42) == pytest.approx(1.5)
    assert watchdog_interval({"WATCHDOG_USEC": "3000000", "WATCHDOG_PID": "41"}, pid=42) is None
    assert watchdog_interval({}, pid=42) is None
    # a malformed value is an error, never a watchdog silently off (review: WATCHDOG_PID=0 or -1 read as
    # "another process"; int() took "3_000_000" and padded spaces)
    for bad in ({"WATCHDOG_USEC": "soon"}, {"WATCHDOG_USEC": "0"}, {"WATCHDOG_USEC": "5", "WATCHDOG_PID": "x"},
                {"WATCHDOG_USEC": "5", "WATCHDOG_PID": "0"}, {"WATCHDOG_USEC": "5", "WATCHDOG_PID": "-1"},
                {"WATCHDOG_USEC": "3_000_000"}, {"WATCHDOG_USEC": " 3000000"}, {"WATCHDOG_USEC": "-5"},
                {"WATCHDOG_USEC": "5", "WATCHDOG_PID": " 42"}):
        with pytest.raises(NotifyError):
            watchdog_interval(bad, pid=42)


def test_unsupported_socket_addresses_are_refused():
    for bad in ("vsock:2:999", "relative/path", "@"):
        with pytest.raises(NotifyError):
            Notifier(bad)


def test_one_line_joins_lines_and_drops_blank_ones():
    assert one_line("a\n\n b \nc") == "a / b / c"
