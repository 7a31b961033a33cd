"""The simulated cell as a separate process, stepped in real time, served over a Unix socket.

    python -m sim.server --scenario FILE --socket PATH [--fidelity detections|pixels]
                         [--zones ZONES] [--dead-man-s S] [--status PATH] [--linger-s S]

``safetyd run --sim`` starts this as its child and connects with
``safetyd.remote_hardware.RemoteHardware`` (the wire format is described
there).  The world's time is ``time.monotonic() - t0``; ``t0`` is announced in
the hello, so the daemon's clock and the simulator's agree to the microsecond.

Safety behaviour of the simulated arm controller (what a real controller does):
- dead-man: when no command has arrived for ``dead_man_s``, the arm brakes
  and holds (``sim.arm.ArmController``);
- when the daemon's connection drops, the arm is held at once;
- on SIGTERM/SIGINT the arm is held, then the process exits 0;
- with no daemon connected for ``--linger-s`` the process exits by itself.

Time: the world steps on by itself in real time (so time goes on, and the
dead-man trips, when the daemon stops polling).  A poll carries the time t
at which the daemon's cycle began; only readings stamped at or before t are
delivered (later frames wait for the next poll), and the encoder reading,
taken at most a few milliseconds after t, is stamped t.

Status file (``--status``, default ``PATH.status.json``), rewritten
atomically at 50 Hz so that tests (and people) can watch the arm without a
socket: ``{"pid", "t", "max_link_speed_mps", "held", "mode",
"dead_man_tripped", "last_command_age_s", "commands", "connected", ...}``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import selectors
import signal
import socket
import sys
import time

import numpy as np

from safetyd.errors import ConfigError
from safetyd.remote_hardware import PROTOCOL_VERSION, decode_command, encode_frames, encode_joints, \
    encode_perception, recv_msg, send_msg
from safetyd.types import Command, CommandMode

STATUS_PERIOD_S = 0.02
TICK_S = 0.004



def log(msg: str) -> None:
    print(f"sim: {msg}", file=sys.stderr, flush=True)


class SimServer:
    """One World, one client at a time.  ``serve()`` runs until SIGTERM or linger."""

    def __init__(self, spec, socket_path: str, status_path: str, *, fidelity: str, scenario: str,
                 linger_s: float = 10.0):
        from sim.hardware import SimHardware
        from sim.world import World

        self.spec = spec
        self.fidelity = fidelity
        self.scenario = scenario
        self.linger_s = linger_s
        self.world = World(spec)
        self.hw = SimHardware(self.world, detections=(fidelity == "detections"))
        self.socket_path = socket_path
        self.status_path = status_path
        self.client: socket.socket | None = None
        self.commands = 0
        self.last_command_t: float | None = None
        self.disconnects = 0
        self._stop = False
        self._deadman_logged = False
        # the first frames before the socket opens: the render scene's build and the first fisheye renders
        # take ~0.5-0.8 s, and a daemon that connected before that would wait for its first poll's reply
        self._render_first_frames()
        if os.path.exists(socket_path):
            os.unlink(socket_path)                       # a stale socket from a killed run
        self.listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
        self.listener.bind(socket_path)
        os.chmod(socket_path, 0o600)
        self.listener.listen(1)
        self.listener.setblocking(False)
        self.sel = selectors.DefaultSelector()
        self.sel.register(self.listener, selectors.EVENT_READ, "accept")
        self.t0 = time.monotonic() - self.world.t       # the world's clock goes on from the first frames
        self._last_status = -1.0
        self._alone_since = self.t0
        self._frames: list = []          # captured but stamped after the last poll's t
        self._outputs: list = []

    def _render_first_frames(self) -> None:
        """Step the world to its first frame time (every camera rendered, detections run) before
        anything is served; that frame is delivered by the first poll, stamped on the world's clock."""
        t = time.monotonic()
        self.world.step_to(self.world.dt)
        log(f"first frames rendered in {time.monotonic() - t:.3f} s")

    # ------------------------------------------------------------------
    def now(self) -> float:
        return time.monotonic() - self.t0

    def request_stop(self, *_):
        self._stop = True

    def serve(self) -> int:
        log(f"scenario {self.scenario!r}, fidelity {self.fidelity}, dead-man {self.spec.dead_man_s:g} s, "
            f"listening on {self.socket_path}, status in {self.status_path}")
        while not self._stop:
            self._advance(self.now())
            for key, _ in self.sel.select(timeout=TICK_S):
                if key.data == "accept":
                    self._accept()
                else:
                    self._handle_client()
            self._watch_dead_man()
            if self.now() - self._last_status >= STATUS_PERIOD_S:
                self.write_status()
            if self.client is None and time.monotonic() - self._alone_since > self.linger_s:
                log(f"no daemon connected for {self.linger_s:g} s; exiting")
                break
        self._hold("simulator stopping")
        self.write_status(exiting=True)
        self.close()
        return 0

    def _accept(self) -> None:
        conn, _ = self.listener.accept()
        if self.client is not None:
            log("refusing a second client")
            conn.close()
            return
        conn.settimeout(1.0)
        self.client = conn
        self.sel.register(conn, selectors.EVENT_READ, "client")
        log("daemon connected")

    def _drop_client(self, why: str) -> None:
        if self.client is None:
            return
        self.sel.unregister(self.client)
        self.client.close()
        self.client = None
        self.disconnects += 1
        self._alone_since = time.monotonic()
        self._hold(f"daemon link lost ({why})")

    def _advance(self, t: float) -> None:
        """Step the world to the last physics step at or before t (never back)."""
        self.world.step_to(t - 0.5 * self.world.dt)

    def _hold(self, why: str) -> None:
        self._advance(self.now())
        self.hw.send(Command.hold(self.world.t))
        log(f"{why}: arm held")

    def _handle_client(self) -> None:
        try:
            head, _ = recv_msg(self.client)
        except (OSError, EOFError, ValueError) as e:
            self._drop_client(f"{type(e).__name__}: {e}")
            return
        op = head.get("op")
        try:
            if op == "command":
                self.hw.send(decode_command(head))
                self.commands += 1
                self.last_command_t = self.world.t
                self._deadman_logged = False
            elif op == "poll":
                t = min(float(head["t"]), self.now())
                self._advance(t)
                self._frames += self.hw.read_frames()
                self._outputs += self.hw.read_perception()
                joints = self.hw.read_joints()
                if joints.stamp > t:    # the background step ran ahead of a late poll
                    joints = dataclasses.replace(joints, stamp=t)
                frames = [f for f in self._frames if f.stamp <= t]
                self._frames = [f for f in self._frames if f.stamp > t]
                per = [o for o in self._outputs if o.health.stamp <= t]
                self._outputs = [o for o in self._outputs if o.health.stamp > t]
                if self.fidelity != "detections":
                    per = None
                fh, parts = encode_frames(frames)
                send_msg(self.client, {"op": "poll", "t": self.world.t, "frames": fh, "joints": encode_joints(joints),
                                       "perception": None if per is None else encode_perception(per)}, parts)
            elif op == "hello":
                send_msg(self.client, {"op": "hello", "version": PROTOCOL_VERSION,
                                       "cameras": list(self.hw.camera_names), "t0_monotonic": self.t0,
                                       "dead_man_s": self.spec.dead_man_s, "fidelity": self.fidelity,
                                       "scenario": self.scenario})
            else:
                self._drop_client(f"unknown request {op!r}")
        except (OSError, KeyError, ValueError, TypeError) as e:
            self._drop_client(f"{type(e).__name__}: {e}")

    def _watch_dead_man(self) -> None:
        t = self.world.t
        if (self.client is not None and self.last_command_t is not None and not self._deadman_logged
                and self.world.controller.dead_man_tripped(t)):
            age = t - self.last_command_t
            log(f"dead-man: no command for {age:.3f} s (limit {self.spec.dead_man_s:g} s): arm held")
            self._deadman_logged = True

    # ------------------------------------------------------------------
    def status(self) -> dict:
        w = self.world
        t = w.t
        mode = w.controller.mode(t)
        q, qd = w._true_joints()
        # true joints, no encoder faults; a rigid segment's fastest point is an end point
        speed = max((max(float(np.linalg.norm(l.va)), float(np.linalg.norm(l.vb))) for l in w.model.link_states(q, qd)),
                    default=0.0)
        return {
            "pid": os.getpid(), "t": t, "monotonic": time.monotonic(),
            "max_link_speed_mps": speed,
            "held": mode == CommandMode.HOLD, "mode": mode.value,
            "dead_man_tripped": w.controller.dead_man_tripped(t),
            "dead_man_s": self.spec.dead_man_s,
            "last_command_age_s": None if self.last_command_t is None else t - self.last_command_t,
            "commands": self.commands, "connected": self.client is not None,
            "disconnects": self.disconnects, "fidelity": self.fidelity, "scenario": self.scenario,
        }

    def write_status(self, exiting: bool = False) -> None:
        doc = self.status()
        doc["exiting"] = exiting
        tmp = self.status_path + ".tmp"
        with open(tmp, "w") as f:
            json.dump(doc, f)
        os.replace(tmp, self.status_path)
        self._last_status = self.now()

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
        self.listener.close()
        try:
            os.unlink(self.socket_path)
        except FileNotFoundError:
            pass
        self.world.close()


def build_spec(scenario: str, fidelity: str | None, zones: str | None, dead_man_s: float | None):
    from safetyd.scenario import load_scenario
    from sim.replay import world_spec

    loaded = load_scenario(scenario, zones)
    fid = fidelity or loaded.scenario.fidelity
    spec = world_spec(loaded, fid)
    if dead_man_s is not None:
        spec = dataclasses.replace(spec, dead_man_s=float(dead_man_s))
    return loaded, fid, spec


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.server", description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--socket", required=True, help="Unix socket path to listen on")
    ap.add_argument("--fidelity", choices=("detections", "pixels"))
    ap.add_argument("--zones", help="zone file (default: the scenario's)")
    ap.add_argument("--dead-man-s", type=float, help="arm dead-man timeout (default: the zone file's service.dead_man_s)")
    ap.add_argument("--status", help="status file (default: SOCKET.status.json)")
    ap.add_argument("--linger-s", type=float, default=10.0, help="exit after this long without a daemon (default 10)")
    args = ap.parse_args(argv)
    try:
        loaded, fid, spec = build_spec(args.scenario, args.fidelity, args.zones, args.dead_man_s)
    except ConfigError as e:
        for issue in e.issues:
            print(str(issue), file=sys.stderr)
        return 2
    except OSError as e:
        print(f"sim: cannot read {args.scenario}: {e.strerror}", file=sys.stderr)
        return 2
    status = args.status or args.socket + ".status.json"
    server = SimServer(spec, args.socket, status, fidelity=fid, scenario=loaded.scenario.name,
                       linger_s=args.linger_s)
    signal.signal(signal.SIGTERM, server.request_stop)
    signal.signal(signal.SIGINT, server.request_stop)
    return server.serve()


if __name__ == "__main__":
    sys.exit(main())
