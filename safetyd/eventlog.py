"""Append-only event log: one JSON object per line, durable before the command.

Every transition, reset, fault and configuration event, and the start of a
``safetyd run`` (``kind: start``), is one line::

    {"t": 4.93, "kind": "transition", "from": "RUN", "to": "SLOW", "reason": "warning_distance",
     "terms": {"S": 1.71, "S_p": 0.93, ...}, "person": 3, "link": "e2", "detail": ""}

``EventLog.write`` returns only after the line has been handed to the kernel
in a single ``write`` on an ``O_APPEND`` descriptor and ``fsync``'ed, so the
daemon writes a cycle's events first and sends the command after: an event
that explains a command is on disk before the command takes effect.  A crash
can at worst leave the last line torn; ``read_events`` drops a torn last line
and refuses damage anywhere else.

Non-finite floats (an infinite separation when nobody is around) are written
as the strings "inf", "-inf" and "nan", since JSON has no such numbers.
"""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from safetyd.types import Event


class EventLogError(Exception):
    """A damaged event log: a line other than the last does not parse."""

    def __init__(self, path: str, line: int, message: str):
        super().__init__(f"{path}:{line}: {message}")
        self.path = path
        self.line = line


def _plain(x):
    """JSON-safe copy: numpy scalars and arrays to lists/floats, non-finite floats to strings."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return [_plain(v) for v in x.tolist()]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        f = float(x)
        return f if math.isfinite(f) else repr(f)
    if x is None or isinstance(x, str):
        return x
    return str(getattr(x, "value", x))


def encode(event: Event | dict) -> bytes:
    """One log line (UTF-8, newline-terminated)."""
    d = event.to_json_dict() if isinstance(event, Event) else dict(event)
    return (json.dumps(_plain(d), separators=(",", ":"), allow_nan=False) + "\n").encode("utf-8")


class EventLog:
    """Append-only, fsync'ed JSON-lines writer.

    fsync: injected for tests (defaults to ``os.fsync``); it is called on the
    file after every write and on the directory when the file is created.
    """

    def __init__(self, path: str | Path, fsync: Callable[[int], None] = os.fsync):
        self.path = str(path)
        self._fsync = fsync
        self.repaired_bytes = 0         # a torn last line cut off when the file was opened
        self._fd = -1
        self._open()

    def _open(self) -> None:
        created = not os.path.exists(self.path)
        self._fd = os.open(self.path, os.O_RDWR | os.O_APPEND | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
        if created:
            # make the new directory entry itself durable
            dfd = os.open(os.path.dirname(os.path.abspath(self.path)), os.O_RDONLY)
            try:
                self._fsync(dfd)
            finally:
                os.close(dfd)
        else:
            self._cut_torn_tail()

    def _cut_torn_tail(self) -> None:
        """A write cut short by a crash or a full disk leaves a last line with no newline; the next
        event appended after it would merge into it and make the file unreadable.  Cut it off."""
        size = os.fstat(self._fd).st_size
        if size == 0 or os.pread(self._fd, 1, size - 1) == b"\n":
            return
        start = max(0, size - (1 << 16))
        tail = os.pread(self._fd, size - start, start)
        keep = start + tail.rfind(b"\n") + 1 if b"\n" in tail else 0
        if keep == 0 and start > 0:      # one line longer than 64 KiB: look from the beginning
            whole = os.pread(self._fd, size, 0)
            keep = whole.rfind(b"\n") + 1
        os.ftruncate(self._fd, keep)
        self._fsync(self._fd)
        self.repaired_bytes = size - keep

    def _still_at_path(self) -> bool:
        """False once the file was deleted or renamed away (logrotate): its events would be lost;
        False too while no file is open (a re-creation that failed: the next write tries again)."""
        if self._fd < 0:
            return False
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            return False
        own = os.fstat(self._fd)
        return (st.st_dev, st.st_ino) == (own.st_dev, own.st_ino)

    def write(self, event: Event | dict) -> None:
        """Append one event; on return it is on disk."""
        self.write_all((event,))

    def write_all(self, events: Iterable[Event | dict]) -> int:
        """Append several events with one fsync; on return all are on disk.  Returns the count.
        A batch that cannot be written whole is taken back off the file before the error is raised
        (its events never took effect: the caller holds the arm instead); a file deleted or renamed
        away is created again at the path first."""
        data = b"".join(encode(e) for e in events)
        if not data:
            return 0
        if not self._still_at_path():
            self.close()                # the descriptor is released before anything can fail
            self._open()
        size = os.fstat(self._fd).st_size
        try:
            view = memoryview(data)
            while view:
                n = os.write(self._fd, view)
                view = view[n:]
            self._fsync(self._fd)
        except BaseException as e:
            try:
                os.ftruncate(self._fd, size)
            except OSError:
                pass                    # what is left is cut off when the log is next opened
            _echo_unwritten(self.path, data, e)
            raise
        return data.count(b"\n")

    def close(self) -> None:
        """Close the file (again: a no-op).  The descriptor is forgotten first, so that no later call
        closes a number the process has since given to another file or socket."""
        fd, self._fd = self._fd, -1
        if fd >= 0:
            try:
                os.close(fd)
            except OSError:
                pass                    # closed either way; every event was fsync'ed when written

    def __enter__(self) -> "EventLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass(frozen=True)
class ReadResult:
    events: list[dict]
    torn_tail: bool      # the last line was incomplete and was dropped


def read_log(path: str | Path) -> ReadResult:
    """All complete events of a log; a torn last line is dropped, damage elsewhere raises EventLogError."""
    raw = Path(path).read_bytes()
    lines = raw.split(b"\n")
    tail = lines.pop()          # after the final newline: b"" unless the last line is torn
    events = []
    for i, line in enumerate(lines, start=1):
        try:
            events.append(json.loads(line.decode("utf-8")))
        except (ValueError, UnicodeDecodeError) as e:
            if i == len(lines) and not tail:
                # a torn write that happened to end in a newline byte cannot occur (one write per batch), but
                # a line that does not parse at the very end is still only the tail
                return ReadResult(events, True)
            raise EventLogError(str(path), i, f"not a JSON event: {e}") from None
    return ReadResult(events, bool(tail))


def read_events(path: str | Path) -> list[dict]:
    """The events of a log, tolerating a torn last line."""
    return read_log(path).events


def _echo_unwritten(path: str, data: bytes, error: BaseException) -> None:
    """The lines a failed write took back, on stderr (the journal under systemd): a full disk must not
    lose what the events said (the caller holds the arm and stops; this is their only record)."""
    try:
        sys.stderr.write(f"event log {path}: not written ({type(error).__name__}: {error}); the events were:\n"
                         + data.decode("utf-8", "replace"))
        sys.stderr.flush()
    except Exception:               # noqa: BLE001 - stderr itself gone: nothing more to do
        pass
