"""Reading and validating the zone file for a reload, off the control loop.

A SIGHUP asks ``ZoneReloader.request()`` for one read of the file; a worker
thread reads and validates it (ruamel parses ~1.7 ms per zone: a large file
takes seconds) while the loop goes on cycling on the configuration it has.
The loop takes the finished results with ``take()`` at the start of a
cycle, oldest first, one per cycle, so two SIGHUPs are applied in the order
they came and the last file read wins.

A result is either the validated ``LoadedZones`` or the reasons it was
refused (one log line each, ``file:line:col: key: message`` for a bad
file).  Nothing the file holds can end the worker: any failure is a refusal.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass
from typing import Callable

from safetyd.config import LoadedZones, load_zones_with_hash
from safetyd.errors import ConfigError


@dataclass(frozen=True)
class ReloadResult:
    """One read of the zone file: ``zones`` when valid, else ``errors`` (log lines) and ``why``."""

    path: str
    zones: LoadedZones | None
    errors: tuple[str, ...] = ()
    why: str = ""


def read_zone_file(path: str, load: Callable[[str], LoadedZones] = load_zones_with_hash) -> ReloadResult:
    """Read and validate ``path``; never raises."""
    try:
        return ReloadResult(path, load(path))
    except ConfigError as e:
        return ReloadResult(path, None, tuple(str(i) for i in e.issues), f"{len(e.issues)} error(s) in {path}")
    except OSError as e:
        return ReloadResult(path, None, (f"{path}: {e.strerror or e}",), f"cannot read {path}")
    except Exception as e:  # noqa: BLE001 - a reload that fails in any other way is refused too
        return ReloadResult(path, None, (f"{path}: {type(e).__name__}: {e}",), f"cannot load {path}")


class ZoneReloader:
    """One worker thread that reads ``path`` once per ``request()``, in order."""

    def __init__(self, path: str, load: Callable[[str], LoadedZones] = load_zones_with_hash):
        self.path = str(path)
        self._load = load
        self._requested = 0              # reads asked for and not started
        self._running = False            # a read in progress
        self._done: deque[ReloadResult] = deque()
        self._cv = threading.Condition()
        self._thread: threading.Thread | None = None

    def request(self) -> None:
        """Ask for one more read of the file (returns at once)."""
        with self._cv:
            self._requested += 1
            if self._thread is None:
                self._thread = threading.Thread(target=self._work, name="safetyd-reload", daemon=True)
                self._thread.start()
            self._cv.notify_all()

    def take(self) -> ReloadResult | None:
        """The oldest finished read, or None (never waits)."""
        with self._cv:
            return self._done.popleft() if self._done else None

    @property
    def busy(self) -> bool:
        """A read is asked for or in progress."""
        with self._cv:
            return self._requested > 0 or self._running

    def wait_idle(self, timeout_s: float) -> bool:
        """Wait until no read is asked for or in progress, at most timeout_s (tests); whether it is."""
        with self._cv:
            return self._cv.wait_for(lambda: self._requested == 0 and not self._running, timeout_s)

    def _work(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._requested > 0)
                self._requested -= 1
                self._running = True
            try:
                result = read_zone_file(self.path, self._load)
            except BaseException as e:  # noqa: BLE001 - even this is a refusal, and the worker lives on
                result = ReloadResult(self.path, None, (f"{self.path}: {type(e).__name__}: {e}",),
                                      f"cannot load {self.path}")
            with self._cv:
                self._done.append(result)
                self._running = False
                self._cv.notify_all()
