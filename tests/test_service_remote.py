"""safetyd.remote_hardware: wire format round trips and the client against a fake simulator socket."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import socket
import struct
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from safetyd.errors import HardwareError
from safetyd.hardware import DetectionSource, Hardware
from safetyd.remote_hardware import (PROTOCOL_VERSION, RemoteHardware, decode_command, decode_frames, decode_joints,
                                     decode_perception, encode_command, encode_frames, encode_joints,
                                     encode_perception, recv_msg, send_msg)
from safetyd.types import Blob, CameraHealth, Command, CommandMode, Frame, JointState, PerceptionOutput

ROOT = Path(__file__).resolve().parent.parent


def test_joints_round_trip_exactly_and_keep_nan():
    j = JointState(1.0 / 3.0, np.array([0.1, -2.5, math.nan, 0, 1e-300, 3, 4.0]), np.arange(7) / 7.0, None)
    back = decode_joints(encode_joints(j))
    assert back.stamp == j.stamp
    np.testing.assert_array_equal(back.positions, j.positions)       # NaN == NaN for assert_array_equal
    np.testing.assert_array_equal(back.velocities, j.velocities)
    assert back.nominal_velocities is None


def test_frames_round_trip_bytes_shape_and_stamps():
    rng = np.random.default_rng(3)
    frames = [Frame("left", 7, 0.466667, rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)),
              Frame("right", 7, 0.466667, np.zeros((48, 64, 3), np.uint8))]
    heads, parts = encode_frames(frames)
    assert [len(p) for p in parts] == [48 * 64 * 3] * 2
    back = decode_frames(heads, parts)
    assert [(f.camera, f.seq, f.stamp) for f in back] == [(f.camera, f.seq, f.stamp) for f in frames]
    assert all(np.array_equal(a.image, b.image) for a, b in zip(back, frames))


def test_perception_and_commands_round_trip():
    out = PerceptionOutput(CameraHealth("left", 2.0, 30, True, rebuilding=False, frozen=True, dark=False),
                           (Blob("left", 2.0, -1.2, 0.3, 1.1, 812, (10, 20, 30, 40), (25.5, 40.25), 4, 0.9),))
    assert decode_perception(encode_perception([out])) == [out]
    # a blob's half width: a number, or unknown (NaN, sent as null)
    wide = PerceptionOutput(out.health, (dataclasses.replace(out.blobs[0], half_width=0.0731),
                                         dataclasses.replace(out.blobs[0], half_width=math.nan)))
    back = decode_perception(encode_perception([wide]))[0].blobs
    assert back[0] == wide.blobs[0] and back[0].half_width == 0.0731
    assert math.isnan(back[1].half_width)
    c = Command(3.25, CommandMode.REORIENT, 0.5, reorient_azimuth=-0.75, max_joint_speed=0.52)
    assert decode_command(encode_command(c)) == c
    assert decode_command(encode_command(Command.hold(1.0))) == Command.hold(1.0)


class FakeSim:
    """Answers hello and poll on a Unix socket; records commands and poll times."""

    def __init__(self, path: str, t0: float):
        self.lsock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.lsock.bind(path)
        self.lsock.listen(1)
        self.t0 = t0
        self.commands: list[Command] = []
        self.poll_ts: list[float] = []
        self.conn = None
        self.bad_reply: dict | bytes | None = None   # answered to every poll after the first (bytes: as they are)
        self.trickle_s: float | None = None      # or the good reply, one byte every trickle_s
        self.hello_delay_s = 0.0                 # the hello's reply this much later (a simulator starting)
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        self.conn, _ = self.lsock.accept()
        while True:
            try:
                head, _ = recv_msg(self.conn)
            except (EOFError, OSError):
                return
            if head["op"] == "hello":
                time.sleep(self.hello_delay_s)
                send_msg(self.conn, {"op": "hello", "version": PROTOCOL_VERSION, "cameras": ["left"],
                                     "t0_monotonic": self.t0, "dead_man_s": 0.25, "fidelity": "detections",
                                     "scenario": "fake"})
            elif head["op"] == "poll" and self.bad_reply is not None and len(self.poll_ts) >= 1:
                self.poll_ts.append(head["t"])
                if isinstance(self.bad_reply, bytes):
                    self.conn.sendall(self.bad_reply)
                else:
                    send_msg(self.conn, self.bad_reply)
            elif head["op"] == "poll" and self.trickle_s is not None and len(self.poll_ts) >= 1:
                self.poll_ts.append(head["t"])
                body = json.dumps({"op": "poll", "t": head["t"], "frames": [], "perception": None, "parts": [],
                                   "joints": encode_joints(JointState(head["t"], np.zeros(7), np.ones(7)))}).encode()
                try:
                    for b in struct.pack(">I", len(body)) + body:
                        self.conn.sendall(bytes([b]))
                        time.sleep(self.trickle_s)
                except OSError:
                    return
            elif head["op"] == "poll":
                self.poll_ts.append(head["t"])
                j = JointState(head["t"], np.zeros(7), np.ones(7))
                out = PerceptionOutput(CameraHealth("left", head["t"] - 0.05, 1, True))
                send_msg(self.conn, {"op": "poll", "t": head["t"], "frames": [], "joints": encode_joints(j),
                                     "perception": encode_perception([out])})
            elif head["op"] == "command":
                self.commands.append(decode_command(head))

    def close(self):
        if self.conn is not None:
            self.conn.shutdown(socket.SHUT_RDWR)
            self.conn.close()
        self.lsock.close()


def test_client_polls_at_the_cycle_time_and_delivers_each_output_once(tmp_path):
    path = str(tmp_path / "s.sock")
    sim = FakeSim(path, t0=time.monotonic() - 10.0)
    hw = RemoteHardware(path, connect_timeout_s=5)
    try:
        assert isinstance(hw, Hardware) and isinstance(hw, DetectionSource)
        assert hw.camera_names == ("left",) and hw.fidelity == "detections"
        now = hw.clock.now()
        assert 10.0 <= now < 11.0                         # the simulator's time, from CLOCK_MONOTONIC
        time.sleep(0.02)
        assert hw.read_frames() == []
        assert sim.poll_ts == [now]                       # readings up to the cycle's now, not later
        assert hw.read_joints().stamp == now
        assert len(hw.read_perception()) == 1 and hw.read_perception() == []
        hw.send(Command.hold(now))
        deadline = time.monotonic() + 2
        while not sim.commands and time.monotonic() < deadline:
            time.sleep(0.01)
        assert sim.commands == [Command.hold(now)]
    finally:
        hw.close()
        sim.close()


def test_a_lost_link_raises_on_read_and_never_on_send(tmp_path):
    path = str(tmp_path / "s.sock")
    sim = FakeSim(path, t0=time.monotonic())
    hw = RemoteHardware(path, connect_timeout_s=5)
    hw.clock.now()
    hw.read_frames()
    sim.close()
    sim.thread.join(2)
    with pytest.raises(HardwareError, match="simulator link"):
        hw.read_frames()
    for _ in range(3):
        hw.send(Command.hold(1.0))                        # must not raise: the dead-man holds the arm
    assert hw.send_errors >= 1 and hw.last_error
    hw.close()


def _framed(header: bytes) -> bytes:
    return struct.pack(">I", len(header)) + header


@pytest.mark.parametrize("bad", [{"op": "poll", "t": 0.0, "frames": []},                  # no joints
                                 {"op": "status"},                                         # not an answer to poll
                                 # headers that are not an object with a list of part sizes (review: a
                                 # list header or "parts": 5 raised past the link, which stayed open)
                                 _framed(b"[1, 2, 3]"), _framed(b'{"op": "poll", "parts": 5}'),
                                 _framed(b'{"op": "poll", "parts": [true]}'),
                                 _framed(b'{"op": "poll", "parts": [-1]}'), _framed(b"\xff\xfe")],
                         ids=["no joints", "not poll", "list", "parts 5", "parts bool", "parts -1", "not utf-8"])
def test_a_malformed_reply_is_a_link_error_and_closes_the_link(tmp_path, bad):
    """Decoding errors are HardwareError (a held arm, FAULT), never another exception that escapes the
    stop sequence; and the link is closed, so that no later reply can be taken for another poll's."""
    path = str(tmp_path / "s.sock")
    sim = FakeSim(path, t0=time.monotonic())
    sim.bad_reply = bad
    hw = RemoteHardware(path, connect_timeout_s=5)
    hw.clock.now()
    hw.read_frames()
    with pytest.raises(HardwareError, match=r"simulator link: .*\(link closed\)"):
        hw.read_frames()
    with pytest.raises(HardwareError, match="simulator link"):
        hw.read_joints()                                  # closed: every read from now on fails
    hw.send(Command.hold(1.0))                            # and a send still never raises
    assert hw.send_errors >= 1
    hw.close()
    sim.close()


def test_a_reply_that_trickles_in_is_late_as_a_whole_and_closes_the_link(tmp_path):
    """The deadline is the whole reply's, not each byte's (review finding: a peer sending a byte every
    half second, under the 1 s socket timeout, kept read_frames and so the loop in one cycle for as
    long as it liked: no commands, no watchdog pings)."""
    path = str(tmp_path / "s.sock")
    sim = FakeSim(path, t0=time.monotonic())
    sim.trickle_s = 0.1                          # the whole reply would take ~30 s
    hw = RemoteHardware(path, connect_timeout_s=5, io_timeout_s=0.5)
    hw.clock.now()
    hw.read_frames()
    assert hw.link_closed is None
    t0 = time.monotonic()
    with pytest.raises(HardwareError, match=r"simulator link: .*(timed out|deadline).*\(link closed\)"):
        hw.read_frames()
    assert time.monotonic() - t0 < 5.0           # the reply's deadline (0.5 s), not the ~30 s it takes
    assert re.fullmatch(r"simulator link: TimeoutError: .*(timed out|deadline).*", hw.link_closed)
    hw.close()
    sim.close()


def test_connecting_gives_up_when_the_simulator_process_died(tmp_path):
    with pytest.raises(HardwareError, match="exited before"):
        RemoteHardware(str(tmp_path / "never.sock"), connect_timeout_s=5, is_alive=lambda: False)
    t = time.monotonic()
    with pytest.raises(HardwareError, match="cannot connect"):
        RemoteHardware(str(tmp_path / "never.sock"), connect_timeout_s=0.3)
    assert time.monotonic() - t < 2


def test_the_hello_has_its_own_longer_limit_and_polls_keep_theirs(tmp_path):
    """Review finding 2: the hello's reply had the poll's 1 s limit, and a simulator still rendering
    its first frames (0.8 s, more on a loaded machine) missed it: `safetyd run ... --fidelity pixels`
    failed to start.  The hello has HELLO_TIMEOUT_S; a poll still has io_timeout_s."""
    import safetyd.remote_hardware as remote

    path = str(tmp_path / "s.sock")
    sim = FakeSim(path, t0=time.monotonic())
    sim.hello_delay_s = 1.5                      # later than a poll's limit (1 s)
    try:
        hw = RemoteHardware(path, io_timeout_s=1.0)
        assert hw.camera_names == ("left",)
        assert hw.io_timeout_s == 1.0
        hw.read_frames()                         # polls work on the poll limit
        hw.close()
    finally:
        sim.close()
    assert 10.0 <= remote.HELLO_TIMEOUT_S <= 30.0


def test_the_simulator_renders_its_first_frames_before_it_opens_its_socket(tmp_path):
    """Review finding 2: the socket opened before the world's first step, whose pybullet scene and first
    fisheye renders took 0.8 s: the hello (and the first poll) waited on them.  When the socket exists,
    the first frame of every camera is rendered, and the world's clock goes on from it."""
    from sim.server import SimServer, build_spec

    _, fid, spec = build_spec(str(ROOT / "scenarios" / "lab.yaml"), "pixels", str(ROOT / "zones" / "lab.yaml"), 0.25)
    sock = str(tmp_path / "sim.sock")
    srv = SimServer(spec, sock, str(tmp_path / "sim.status.json"), fidelity=fid, scenario="lab")
    try:
        assert os.path.exists(sock)
        frames = srv.hw.read_frames()             # captured before the socket opened
        assert sorted(f.camera for f in frames) == sorted(srv.hw.camera_names) and len(frames) == 2
        assert all(f.stamp == 0.0 for f in frames)
        assert 0.0 < srv.world.t <= srv.now() < srv.world.t + 1.0      # the clock goes on from the first frame
    finally:
        srv.close()
