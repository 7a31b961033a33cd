"""systemd's notify protocol (sd_notify(3)), written out so that every error is seen.

A service of ``Type=notify`` tells the service manager how it is doing by
sending datagrams of ``KEY=VALUE`` lines to the ``AF_UNIX`` socket named in
``$NOTIFY_SOCKET``: a file-system path (``/run/systemd/notify``) or, when the
name starts with ``@``, a socket in the abstract namespace (the ``@`` stands
for a leading NUL byte).  The messages safetyd sends:

    READY=1                         start-up done (cameras streaming)
    STATUS=<one line>               shown by ``systemctl status``
    WATCHDOG=1                      "the control loop is alive"; due every WATCHDOG_USEC/2
    RELOADING=1 + MONOTONIC_USEC=n  a reload begins (CLOCK_MONOTONIC, microseconds)
    STOPPING=1                      shutdown begins

Unlike ``sd_notify`` (which returns a negative errno the caller may ignore),
``send`` raises ``NotifyError`` carrying the address, the message and the
cause; the runner logs it.  Without ``$NOTIFY_SOCKET`` (not started by
systemd) every call is a no-op that returns False.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Mapping


class NotifyError(Exception):
    """A notification could not be delivered, or the environment is malformed."""

    def __init__(self, address: str | None, message: str, cause: str):
        self.address = address
        self.message = message
        self.cause = cause
        super().__init__(f"notify {message!r} to {address!r}: {cause}")


def socket_address(name: str) -> str:
    """The ``sendto`` address for a ``$NOTIFY_SOCKET`` value.

    '/run/x' -> '/run/x' (a path); '@name' -> '\\0name' (abstract namespace).
    Other forms (``vsock:``) are not supported and raise NotifyError."""
    if name.startswith("/"):
        return name
    if name.startswith("@") and len(name) > 1:
        return "\0" + name[1:]
    raise NotifyError(name, "", "NOTIFY_SOCKET must be an absolute path or start with '@'")


def watchdog_interval(environ: Mapping[str, str], pid: int) -> float | None:
    """Seconds between WATCHDOG=1 pings (WATCHDOG_USEC / 2), or None when no
    watchdog is configured for this process (sd_watchdog_enabled(3)).

    WATCHDOG_PID, when set, must name this process; a malformed value raises
    NotifyError rather than silently disabling the watchdog."""
    usec = environ.get("WATCHDOG_USEC")
    if not usec:
        return None
    # digits only (int() would also take " 30", "3_000_000" or "+5": not what systemd writes)
    if not (usec.isascii() and usec.isdigit()):
        raise NotifyError(None, "", f"WATCHDOG_USEC={usec!r} is not an integer")
    n = int(usec)
    if n <= 0:
        raise NotifyError(None, "", f"WATCHDOG_USEC={usec!r} must be positive")
    wpid = environ.get("WATCHDOG_PID")
    if wpid:
        if not (wpid.isascii() and wpid.isdigit()) or int(wpid) <= 0:
            raise NotifyError(None, "", f"WATCHDOG_PID={wpid!r} is not a process id")
        if int(wpid) != pid:
            return None          # the watchdog is meant for another process
    # ping at half the timeout, as sd_watchdog_enabled(3) recommends
    return n / 1e6 / 2.0


def one_line(text: str) -> str:
    """STATUS= must be one line: newlines become ' / '."""
    return " / ".join(part.strip() for part in str(text).splitlines() if part.strip())


class Notifier:
    """Sends notifications to ``address`` (None: disabled, every call returns False).

    watchdog_interval_s: WATCHDOG_USEC / 2 in seconds, or None.
    """

    def __init__(self, address: str | None, watchdog_interval_s: float | None = None):
        self.name = address
        self._addr = socket_address(address) if address else None
        self.watchdog_interval_s = watchdog_interval_s
        self._sock: socket.socket | None = None
        self.sent = 0

    @classmethod
    def from_environ(cls, environ: Mapping[str, str] | None = None, pid: int | None = None) -> "Notifier":
        env = os.environ if environ is None else environ
        pid = os.getpid() if pid is None else pid
        return cls(env.get("NOTIFY_SOCKET") or None, watchdog_interval(env, pid))

    @property
    def enabled(self) -> bool:
        return self._addr is not None

    def send(self, **fields: object) -> bool:
        """Send one datagram of KEY=VALUE lines (keys in the given order).
        Returns True when sent, False when disabled; raises NotifyError."""
        msg = "\n".join(f"{k}={v}" for k, v in fields.items())
        return self.send_raw(msg)

    def send_raw(self, msg: str) -> bool:
        if self._addr is None:
            return False
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.settimeout(0.05)   # never stall the control loop on a full queue
            n = self._sock.sendto(msg.encode(), self._addr)
        except OSError as e:
            self._close()
            raise NotifyError(self.name, msg, f"{type(e).__name__}: {e.strerror or e}") from None
        if n != len(msg.encode()):
            raise NotifyError(self.name, msg, f"short write ({n} of {len(msg.encode())} bytes)")
        self.sent += 1
        return True

    # the messages safetyd uses --------------------------------------------
    def ready(self, status: str | None = None) -> bool:
        if status is None:
            return self.send(READY=1)
        return self.send(READY=1, STATUS=one_line(status))

    def status(self, text: str) -> bool:
        return self.send(STATUS=one_line(text))

    def watchdog(self) -> bool:
        return self.send(WATCHDOG=1)

    def reloading(self, monotonic_usec: int | None = None) -> bool:
        # systemd (>= 253, Type=notify-reload) wants the CLOCK_MONOTONIC time of the request
        usec = time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000 if monotonic_usec is None else monotonic_usec
        return self.send(RELOADING=1, MONOTONIC_USEC=int(usec))

    def stopping(self, status: str | None = None) -> bool:
        if status is None:
            return self.send(STOPPING=1)
        return self.send(STOPPING=1, STATUS=one_line(status))

    def _close(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None

    def close(self) -> None:
        self._close()
