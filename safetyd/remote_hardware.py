"""Hardware over a Unix socket: the client side of the remote simulator link.

``safetyd run --sim SCENARIO`` starts the simulator as a separate process
(``python -m sim.server``, see ``SimProcess``) and talks to it through this
module only, so ``safetyd`` never imports ``sim``.  ``RemoteHardware``
implements ``safetyd.hardware.Hardware`` and ``DetectionSource``.

Wire format (both directions, one message after the other on a stream socket):

    u32 big-endian  n: length of the JSON header
    n bytes         JSON header (UTF-8), with "parts": [len, ...]
    len bytes ...   the binary parts, in order (raw image bytes)

Requests from the client and their replies:

    {"op": "hello"}            -> {"op": "hello", "cameras": [...], "t0_monotonic": s, "dead_man_s": s,
                                   "fidelity": "detections"|"pixels", "scenario": name}
    {"op": "poll", "t": s}     -> {"op": "poll", "t": s, "frames": [...], "joints": {...},
                                   "perception": [...] | null}
                                  readings up to time t (the cycle's ``now``), none stamped later
    {"op": "command", ...}     (no reply: ``send`` must not block)

Time: the simulator runs on ``time.monotonic() - t0_monotonic`` (CLOCK_MONOTONIC
is shared by every process on the host), and ``RemoteClock`` reads the same
time, so every stamp is on the daemon's clock without any synchronisation.
A poll carries the time the daemon's cycle began (the clock's last reading)
and the simulator answers with readings stamped no later than that, so a
reading is never "from the future" of the cycle that uses it.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from safetyd.errors import HardwareError
from safetyd.types import Blob, CameraHealth, Command, CommandMode, Frame, JointState, PerceptionOutput

PROTOCOL_VERSION = 1
# the hello's reply may take longer than a poll's: a simulator still starting (pybullet, its first
# fisheye renders: ~1 s, more on a loaded machine) answers it once it can serve frames
HELLO_TIMEOUT_S = 20.0
_LEN = struct.Struct(">I")
MAX_HEADER = 16 << 20
MAX_PART = 256 << 20           # one binary part (an image); a larger size is a malformed header


# --------------------------------------------------------------------------
# framing
# --------------------------------------------------------------------------
def send_msg(sock: socket.socket, header: dict, parts: list[bytes] | tuple[bytes, ...] = ()) -> None:
    header = dict(header, parts=[len(p) for p in parts])
    h = json.dumps(header, separators=(",", ":")).encode()
    sock.sendall(b"".join([_LEN.pack(len(h)), h, *parts]))


def _recv_exact(sock: socket.socket, n: int, deadline: float | None = None) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0.0:
                raise TimeoutError(f"message incomplete at its deadline ({len(buf)} of {n} bytes)")
            sock.settimeout(left)
        chunk = sock.recv(min(n - len(buf), 1 << 20))
        if not chunk:
            raise EOFError("peer closed the connection")
        buf += chunk
    return bytes(buf)


def recv_msg(sock: socket.socket, timeout_s: float | None = None) -> tuple[dict, list[bytes]]:
    """One message.  timeout_s: the whole message must arrive within it (a
    peer that trickles bytes is as late as one that sends none; the socket's
    own timeout bounds each wait only), else TimeoutError; the socket's
    timeout is restored afterwards.  A header that is not a JSON object with
    a list of part sizes is a ValueError."""
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    saved = sock.gettimeout()
    try:
        (n,) = _LEN.unpack(_recv_exact(sock, _LEN.size, deadline))
        if n > MAX_HEADER:
            raise ValueError(f"message header of {n} bytes is too large")
        header = json.loads(_recv_exact(sock, n, deadline))
        if not isinstance(header, dict):
            raise ValueError(f"a message header that is not an object: {type(header).__name__}")
        sizes = header.get("parts", [])
        if not (isinstance(sizes, list)
                and all(type(k) is int and 0 <= k <= MAX_PART for k in sizes)):       # (bool is not a size)
            raise ValueError(f"a message header whose parts are not a list of sizes: {sizes!r:.80}")
        parts = [_recv_exact(sock, k, deadline) for k in sizes]
        return header, parts
    finally:
        if deadline is not None:
            sock.settimeout(saved)


# --------------------------------------------------------------------------
# plain types <-> JSON (floats round-trip exactly through repr; NaN is kept,
# because a NaN reading is a fault the supervisor must see)
# --------------------------------------------------------------------------
def _arr(a) -> list[float] | None:
    return None if a is None else [float(x) for x in np.asarray(a, dtype=float).ravel()]


def encode_joints(j: JointState) -> dict:
    return {"stamp": j.stamp, "positions": _arr(j.positions), "velocities": _arr(j.velocities),
            "nominal_velocities": _arr(j.nominal_velocities)}


def decode_joints(d: dict) -> JointState:
    nom = d.get("nominal_velocities")
    return JointState(stamp=float(d["stamp"]), positions=np.array(d["positions"], dtype=float),
                      velocities=np.array(d["velocities"], dtype=float),
                      nominal_velocities=None if nom is None else np.array(nom, dtype=float))


def encode_frames(frames: list[Frame]) -> tuple[list[dict], list[bytes]]:
    heads, parts = [], []
    for f in frames:
        img = np.ascontiguousarray(f.image, dtype=np.uint8)
        heads.append({"camera": f.camera, "seq": int(f.seq), "stamp": float(f.stamp), "shape": list(img.shape)})
        parts.append(img.tobytes())
    return heads, parts


def decode_frames(heads: list[dict], parts: list[bytes]) -> list[Frame]:
    if len(heads) != len(parts):
        raise ValueError(f"{len(heads)} frame headers but {len(parts)} image parts")
    out = []
    for h, p in zip(heads, parts):
        img = np.frombuffer(p, dtype=np.uint8).reshape(h["shape"])
        out.append(Frame(camera=h["camera"], seq=int(h["seq"]), stamp=float(h["stamp"]), image=img))
    return out


def encode_perception(outs: list[PerceptionOutput]) -> list[dict]:
    res = []
    for o in outs:
        h = o.health
        res.append({
            "health": {"camera": h.camera, "stamp": h.stamp, "seq": int(h.seq), "ready": bool(h.ready),
                       "rebuilding": bool(h.rebuilding), "frozen": bool(h.frozen), "dark": bool(h.dark)},
            "blobs": [{"camera": b.camera, "stamp": b.stamp, "azimuth": b.azimuth, "incidence_top": b.incidence_top,
                       "incidence_bottom": b.incidence_bottom, "area_px": int(b.area_px),
                       "bbox_px": [int(v) for v in b.bbox_px], "centroid_px": [float(v) for v in b.centroid_px],
                       "pattern_id": int(b.pattern_id), "confidence": float(b.confidence),
                       "top_occluded": bool(b.top_occluded),
                       "half_width": b.half_width if math.isfinite(b.half_width) else None} for b in o.blobs],
        })
    return res


def _half_width(v) -> float:
    """A blob's half width from the wire: a number, or null / absent for unknown (NaN)."""
    return math.nan if v is None else float(v)


def decode_perception(items: list[dict]) -> list[PerceptionOutput]:
    res = []
    for d in items:
        h = d["health"]
        health = CameraHealth(camera=h["camera"], stamp=float(h["stamp"]), seq=int(h["seq"]), ready=bool(h["ready"]),
                              rebuilding=bool(h["rebuilding"]), frozen=bool(h["frozen"]), dark=bool(h["dark"]))
        blobs = tuple(Blob(camera=b["camera"], stamp=float(b["stamp"]), azimuth=float(b["azimuth"]),
                           incidence_top=float(b["incidence_top"]), incidence_bottom=float(b["incidence_bottom"]),
                           area_px=int(b["area_px"]), bbox_px=tuple(int(v) for v in b["bbox_px"]),
                           centroid_px=tuple(float(v) for v in b["centroid_px"]), pattern_id=int(b["pattern_id"]),
                           confidence=float(b["confidence"]), top_occluded=bool(b.get("top_occluded", False)),
                           half_width=_half_width(b.get("half_width")))
                      for b in d["blobs"])
        res.append(PerceptionOutput(health=health, blobs=blobs))
    return res


def encode_command(c: Command) -> dict:
    return {"op": "command", "stamp": c.stamp, "mode": c.mode.value, "speed_scale": float(c.speed_scale),
            "reorient_azimuth": c.reorient_azimuth, "max_joint_speed": c.max_joint_speed,
            "joint1_velocity": c.joint1_velocity}


def decode_command(d: dict) -> Command:
    def opt(k):
        v = d.get(k)
        return None if v is None else float(v)
    return Command(stamp=float(d["stamp"]), mode=CommandMode(d["mode"]), speed_scale=float(d["speed_scale"]),
                   reorient_azimuth=opt("reorient_azimuth"), max_joint_speed=opt("max_joint_speed"),
                   joint1_velocity=opt("joint1_velocity"))


# --------------------------------------------------------------------------
# client
# --------------------------------------------------------------------------
class RemoteClock:
    """The simulator's time: CLOCK_MONOTONIC minus the simulator's start."""

    def __init__(self, t0_monotonic: float):
        self.t0 = float(t0_monotonic)
        self.last: float | None = None

    def now(self) -> float:
        self.last = time.monotonic() - self.t0
        return self.last


class RemoteHardware:
    """``Hardware`` + ``DetectionSource`` over the simulator socket.

    One ``poll`` round trip per cycle: ``read_frames`` fetches frames, joints
    and perception outputs together; ``read_joints`` and ``read_perception``
    return what that poll brought (each output once).  Reading raises
    HardwareError when the link is broken (the daemon turns that into a FAULT
    with a HOLD command); a broken link is closed for good and ``link_closed``
    says why (the runner then ends the run, exit 1, for a restart); ``send`` never raises or blocks for long: a command
    that cannot be delivered is counted in ``send_errors`` and the
    simulator's dead-man timeout holds the arm.
    """

    def __init__(self, socket_path: str | os.PathLike, *, connect_timeout_s: float = 20.0,
                 io_timeout_s: float = 1.0, hello_timeout_s: float = HELLO_TIMEOUT_S, is_alive=None):
        self.path = str(socket_path)
        self.io_timeout_s = io_timeout_s
        self.send_errors = 0
        self.last_error: str | None = None
        self.link_closed: str | None = None      # why the link was closed for good (None: open)
        self._joints: JointState | None = None
        self._perception: list[PerceptionOutput] = []
        self._sock = self._connect(connect_timeout_s, is_alive)
        try:
            send_msg(self._sock, {"op": "hello", "version": PROTOCOL_VERSION})
        except OSError as e:
            raise self._broken(e) from None
        hello, _ = self._recv(hello_timeout_s)
        if hello.get("op") != "hello":
            raise HardwareError(f"simulator at {self.path} answered {hello.get('op')!r} to hello")
        if hello.get("version") != PROTOCOL_VERSION:
            raise HardwareError(f"simulator speaks protocol {hello.get('version')}, safetyd {PROTOCOL_VERSION}")
        self.hello = hello
        try:
            self.camera_names: tuple[str, ...] = tuple(str(c) for c in hello["cameras"])
            self.fidelity: str = str(hello["fidelity"])
            self.clock = RemoteClock(float(hello["t0_monotonic"]))
        except (KeyError, TypeError, ValueError) as e:
            raise self._broken(ValueError(f"a malformed hello: {type(e).__name__}: {e}")) from None

    def _connect(self, timeout_s: float, is_alive) -> socket.socket:
        deadline = time.monotonic() + timeout_s
        last = None
        while time.monotonic() < deadline:
            if is_alive is not None and not is_alive():
                raise HardwareError(f"the simulator exited before opening {self.path}")
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
            try:
                s.connect(self.path)
                s.settimeout(self.io_timeout_s)
                return s
            except OSError as e:
                s.close()
                last = e
                time.sleep(0.05)
        raise HardwareError(f"cannot connect to the simulator at {self.path} within {timeout_s:g} s: {last}")

    def _broken(self, e: BaseException) -> HardwareError:
        """The link is closed on the first error that leaves it out of step (a reply that came late
        would answer the next poll, a reply cut off mid-message garbles every later one): every read
        from then on fails, the supervisor holds the arm in FAULT, and the simulator, seeing the
        connection close, holds it too."""
        self.last_error = f"{type(e).__name__}: {e}"
        self._joints, self._perception = None, []       # nothing read before the error is handed out after it
        self.close()
        self.link_closed = f"simulator link: {self.last_error}"
        return HardwareError(f"{self.link_closed} (link closed)")

    def _recv(self, timeout_s: float | None = None) -> tuple[dict, list[bytes]]:
        """The next message, whole within timeout_s (default io_timeout_s); anything else closes the link."""
        try:
            return recv_msg(self._sock, timeout_s=self.io_timeout_s if timeout_s is None else timeout_s)
        except Exception as e:      # late (a timeout), cut off, malformed: out of step from here on
            raise self._broken(e) from None

    # Hardware -------------------------------------------------------------
    def read_frames(self) -> list[Frame]:
        try:
            t = self.clock.last if self.clock.last is not None else self.clock.now()
            send_msg(self._sock, {"op": "poll", "t": t})
        except Exception as e:      # a poll sent in part garbles the stream: the link is closed
            raise self._broken(e) from None
        head, parts = self._recv()
        if head.get("op") != "poll":
            raise self._broken(ValueError(f"simulator answered {head.get('op')!r} to poll"))
        try:
            self._joints = decode_joints(head["joints"])
            per = head.get("perception")
            self._perception = decode_perception(per) if per is not None else []
            return decode_frames(head["frames"], parts)
        except Exception as e:          # a malformed reply is the link's fault, not an internal error
            raise self._broken(e) from None

    def read_joints(self) -> JointState:
        if self._joints is None:
            self.read_frames()
        j, self._joints = self._joints, None
        return j

    def read_perception(self) -> list[PerceptionOutput]:
        out, self._perception = self._perception, []
        return out

    def send(self, command: Command) -> None:
        try:
            send_msg(self._sock, encode_command(command))
        except OSError as e:
            self.send_errors += 1
            self.last_error = f"{type(e).__name__}: {e}"

    def close(self) -> None:
        if self.link_closed is None:
            self.link_closed = "closed by safetyd"
        try:
            self._sock.close()
        except OSError:
            pass


# --------------------------------------------------------------------------
# the simulator as a child process
# --------------------------------------------------------------------------
class SimProcess:
    """``python -m sim.server`` as a child (same interpreter, same checkout).

    The child gets its own process group, so a Ctrl-C in the terminal reaches
    only the daemon, which then stops the arm and ends the child itself.
    NOTIFY_SOCKET and WATCHDOG_* are not passed on: only the daemon talks to
    systemd.
    """

    def __init__(self, scenario: str, socket_path: str, *, fidelity: str | None = None,
                 zones: str | None = None, dead_man_s: float | None = None, status_path: str | None = None,
                 log_path: str | None = None):
        self.socket_path = socket_path
        self.status_path = status_path or socket_path + ".status.json"
        cmd = [sys.executable, "-m", "sim.server", "--scenario", str(scenario), "--socket", socket_path,
               "--status", self.status_path]
        if fidelity:
            cmd += ["--fidelity", fidelity]
        if zones:
            cmd += ["--zones", str(zones)]
        if dead_man_s is not None:
            cmd += ["--dead-man-s", repr(float(dead_man_s))]
        env = {k: v for k, v in os.environ.items() if k not in ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")}
        root = str(Path(__file__).resolve().parent.parent)
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self.cmd = cmd
        self.proc = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL, start_new_session=True)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def poll(self) -> int | None:
        return self.proc.poll()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 3.0) -> int | None:
        """SIGTERM (the simulator holds the arm and exits), then SIGKILL."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout_s)
        return self.proc.returncode

