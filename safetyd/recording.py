"""Recordings of a run in MCAP, and regression replay from them.

A recording holds the daemon's inputs (camera frames as lossless PNG
``foxglove.CompressedImage`` messages, or the perception outputs at
``detections`` fidelity; joint states; operator commands; the cycle clock)
and its decisions (supervisor state, command, tracks, events), on JSON
channels with JSON schemas that Foxglove shows.  The zone file travels with
it as an attachment.

``regression_replay(path)`` runs a fresh daemon on the recorded inputs and
compares every decision with the recorded one; the first difference is
reported.  Frames are PNG (lossless) precisely so that this can be exact.
"""

from __future__ import annotations

import base64
import json
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from safetyd.types import (Blob, CameraHealth, Command, Frame, JointState, PerceptionOutput)

SCHEMAS = {
    "foxglove.CompressedImage": {
        "type": "object", "title": "foxglove.CompressedImage",
        "properties": {"timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
                       "frame_id": {"type": "string"}, "format": {"type": "string"},
                       "data": {"type": "string", "contentEncoding": "base64"},
                       "seq": {"type": "integer"}, "stamp": {"type": "number"}}},
    "safetyd.JointState": {"type": "object", "properties": {"stamp": {"type": "number"}, "positions": {"type": "array"},
                                                            "velocities": {"type": "array"}, "nominal_velocities": {"type": ["array", "null"]}}},
    "safetyd.PerceptionOutputs": {"type": "object", "properties": {"outputs": {"type": "array"}}},
    "safetyd.Cycle": {"type": "object", "properties": {"cycle": {"type": "integer"}, "now": {"type": "number"},
                                                       "reset": {"type": "boolean"}}},
    "safetyd.Decision": {"type": "object", "properties": {"state": {"type": "string"}, "reason": {"type": "string"},
                                                          "command": {"type": "object"}, "separation_m": {"type": "number"},
                                                          "protective_distance_m": {"type": "number"}}},
    "safetyd.Tracks": {"type": "object", "properties": {"tracks": {"type": "array"}}},
    "safetyd.Event": {"type": "object", "properties": {"t": {"type": "number"}, "from": {"type": "string"},
                                                       "to": {"type": "string"}, "reason": {"type": "string"}}},
}


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _f(x) -> float | None:
    """Floats as JSON: exact round trip (repr), inf/nan as strings."""
    if x is None:
        return None
    x = float(x)
    if np.isfinite(x):
        return x
    return str(x)


def _unf(x):
    return float(x) if isinstance(x, str) else x


def command_dict(c: Command) -> dict:
    return {"mode": c.mode.value, "speed_scale": _f(c.speed_scale), "reorient_azimuth": _f(c.reorient_azimuth),
            "max_joint_speed": _f(c.max_joint_speed), "joint1_velocity": _f(c.joint1_velocity)}


def _output_dict(o: PerceptionOutput) -> dict:
    h = o.health
    return {"health": {"camera": h.camera, "stamp": h.stamp, "seq": h.seq, "ready": h.ready, "rebuilding": h.rebuilding,
                       "frozen": h.frozen, "dark": h.dark},
            "blobs": [{"camera": b.camera, "stamp": b.stamp, "azimuth": b.azimuth, "incidence_top": b.incidence_top,
                       "incidence_bottom": b.incidence_bottom, "area_px": int(b.area_px), "bbox_px": [int(v) for v in b.bbox_px],
                       "centroid_px": [float(v) for v in b.centroid_px], "pattern_id": int(b.pattern_id),
                       "confidence": float(b.confidence), "top_occluded": bool(b.top_occluded),
                       "half_width": _f(b.half_width)} for b in o.blobs]}


def _output_from(d: dict) -> PerceptionOutput:
    h = CameraHealth(**d["health"])
    blobs = tuple(Blob(**{**b, "bbox_px": tuple(b["bbox_px"]), "centroid_px": tuple(b["centroid_px"]),
                          "half_width": _unf(b.get("half_width", "nan"))}) for b in d["blobs"])
    return PerceptionOutput(health=h, blobs=blobs)


class Recorder:
    """Writes one run to an MCAP file, cycle by cycle."""

    def __init__(self, path: str | Path, loaded, fidelity: str | None = None):
        from mcap.writer import Writer

        self._fh = open(path, "wb")
        self._w = Writer(self._fh)
        self._w.start(profile="", library="safetyd")
        self._schemas = {n: self._w.register_schema(n, "jsonschema", json.dumps(s).encode()) for n, s in SCHEMAS.items()}
        self._channels: dict[str, int] = {}
        self._k = 0
        self._detections = (fidelity or loaded.scenario.fidelity) == "detections"
        zones_text = Path(loaded.zones_path).read_bytes()
        self._w.add_attachment(0, 0, "zones.yaml", "application/yaml", zones_text)
        self._w.add_metadata("safetyd", {"scenario": loaded.scenario.name, "seed": str(loaded.scenario.seed),
                                         "fidelity": fidelity or loaded.scenario.fidelity,
                                         "zones_path": str(loaded.zones_path)})

    def _ch(self, topic: str, schema: str) -> int:
        if topic not in self._channels:
            self._channels[topic] = self._w.register_channel(topic, "json", self._schemas[schema])
        return self._channels[topic]

    def _put(self, topic: str, schema: str, t: float, msg: dict) -> None:
        self._w.add_message(self._ch(topic, schema), log_time=_ns(t), publish_time=_ns(t), data=json.dumps(msg).encode())

    def cycle(self, res) -> None:
        t = res.now
        self._put("/cycle", "safetyd.Cycle", t, {"cycle": self._k, "now": t, "reset": bool(res.reset_requested)})
        for f in res.frames:
            ok, png = cv2.imencode(".png", f.image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
            sec = int(f.stamp)
            self._put(f"/camera/{f.camera}/image", "foxglove.CompressedImage", t,
                      {"timestamp": {"sec": sec, "nsec": int(round((f.stamp - sec) * 1e9))}, "frame_id": f.camera,
                       "format": "png", "data": base64.b64encode(png.tobytes()).decode(), "seq": f.seq, "stamp": f.stamp,
                       "cycle": self._k})
        if self._detections:
            self._put("/perception", "safetyd.PerceptionOutputs", t,
                      {"cycle": self._k, "outputs": [_output_dict(o) for o in res.outputs]})
        j = res.joints
        if j is not None:
            self._put("/joints", "safetyd.JointState", t,
                      {"cycle": self._k, "stamp": j.stamp, "positions": [float(v) for v in j.positions],
                       "velocities": [float(v) for v in j.velocities],
                       "nominal_velocities": None if j.nominal_velocities is None else [float(v) for v in j.nominal_velocities]})
        self._put("/supervisor/decision", "safetyd.Decision", t, decision_dict(res) | {"cycle": self._k})
        self._put("/tracks", "safetyd.Tracks", t, {"cycle": self._k, "tracks": [
            {"id": tr.id, "status": tr.status.value, "x": float(tr.xy[0]), "y": float(tr.xy[1]),
             "vx": float(tr.v[0]), "vy": float(tr.v[1]), "z_d": float(tr.z_d)} for tr in res.tracks]})
        for ev in res.events:
            self._put("/events", "safetyd.Event", t, ev.to_json_dict())
        self._k += 1

    def close(self) -> None:
        self._w.finish()
        self._fh.close()


def decision_dict(res) -> dict:
    return {"now": res.now, "state": res.state.name, "reason": res.reason, "command": command_dict(res.command),
            "separation_m": _f(res.separation_m), "protective_distance_m": _f(res.protective_distance_m),
            "speed_scale": _f(res.speed_scale)}


@dataclass
class _Cycle:
    now: float
    reset: bool
    frames: list
    joints: JointState | None
    outputs: list | None
    decision: dict | None


def read_recording(path: str | Path):
    """(zones text, metadata, [cycles]) of a recording."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        reader = make_reader(fh)
        zones = None
        meta = {}
        for a in reader.iter_attachments():
            if a.name == "zones.yaml":
                zones = a.data
        for m in reader.iter_metadata():
            if m.name == "safetyd":
                meta = dict(m.metadata)
        cycles: dict[int, _Cycle] = {}
        for schema, channel, msg in reader.iter_messages(log_time_order=True):
            d = json.loads(msg.data)
            topic = channel.topic
            if topic == "/cycle":
                cycles[d["cycle"]] = _Cycle(d["now"], d["reset"], [], None, None, None)
                continue
            k = d.get("cycle")
            if k is None or k not in cycles:
                continue
            c = cycles[k]
            if topic.startswith("/camera/"):
                img = cv2.imdecode(np.frombuffer(base64.b64decode(d["data"]), np.uint8), cv2.IMREAD_COLOR)
                c.frames.append(Frame(camera=d["frame_id"], seq=d["seq"], stamp=d["stamp"], image=img))
            elif topic == "/joints":
                nv = d["nominal_velocities"]
                c.joints = JointState(stamp=d["stamp"], positions=np.array(d["positions"]), velocities=np.array(d["velocities"]),
                                      nominal_velocities=None if nv is None else np.array(nv))
            elif topic == "/perception":
                c.outputs = [_output_from(o) for o in d["outputs"]]
            elif topic == "/supervisor/decision":
                c.decision = d
    return zones, meta, [cycles[k] for k in sorted(cycles)]


class _RecordedHardware:
    """Plays recorded inputs back, one cycle per ``advance``."""

    def __init__(self, camera_names, cycles):
        self.camera_names = tuple(camera_names)
        self._cycles = cycles
        self.k = -1
        self.sent: list[Command] = []

    def advance(self) -> _Cycle:
        self.k += 1
        return self._cycles[self.k]

    def read_frames(self):
        return list(self._cycles[self.k].frames)

    def read_joints(self):
        return self._cycles[self.k].joints

    def read_perception(self):
        return list(self._cycles[self.k].outputs or [])

    def send(self, command: Command) -> None:
        self.sent.append(command)


def regression_replay(path: str | Path) -> tuple[bool, str]:
    """Run the daemon on a recording's inputs; (True, summary) when every
    decision is reproduced exactly, else (False, the first difference).
    Raises ConfigError for a file that is not a readable safetyd recording."""
    from safetyd.config import load_zones
    from safetyd.daemon import Daemon
    from safetyd.eventlog import EventLog

    from safetyd.errors import ConfigError, ConfigIssue

    try:
        zones_text, meta, cycles = read_recording(path)
    except OSError as e:
        raise ConfigError([ConfigIssue(str(path), 1, 1, "(file)", f"cannot read: {e.strerror or e}")]) from None
    except Exception as e:       # truncated or not MCAP: bad input, not a decision that differs
        raise ConfigError([ConfigIssue(str(path), 1, 1, "(file)",
                                       f"not a readable MCAP recording ({type(e).__name__}: {e})")]) from None
    if zones_text is None or not cycles:
        raise ConfigError([ConfigIssue(str(path), 1, 1, "(file)",
                                       "not a safetyd recording (no zone file or no cycles)")])
    with tempfile.TemporaryDirectory(prefix="safetyd-regression-") as tmp:
        zp = Path(tmp) / "zones.yaml"
        zp.write_bytes(zones_text)
        cfg = load_zones(zp)
        hw = _RecordedHardware([c.name for c in cfg.cameras], cycles)

        class _Clock:
            t = cycles[0].now

            def now(self):
                return self.t

        clock = _Clock()
        log = EventLog(Path(tmp) / "events.jsonl")
        use_det = meta.get("fidelity") == "detections"
        daemon = Daemon(cfg, hw, clock, log, use_detections=use_det)
        for k, c in enumerate(cycles):
            hw.advance()
            clock.t = c.now
            if c.reset:
                daemon.request_reset()
            res = daemon.step()
            got = decision_dict(res)
            want = dict(c.decision or {})
            want.pop("cycle", None)
            if isinstance(want.get("command"), dict):      # recorded before commands carried joint 1's velocity
                want["command"] = {"joint1_velocity": None, **want["command"]}
            for key in ("state", "reason", "command", "speed_scale", "separation_m", "protective_distance_m"):
                if got.get(key) != want.get(key):
                    log.close()
                    return False, (f"first difference at cycle {k} (t = {c.now:.3f} s): {key} recorded "
                                   f"{want.get(key)!r}, replayed {got.get(key)!r}")
        log.close()
    return True, f"{len(cycles)} cycles reproduced exactly ({meta.get('scenario', '?')}, {meta.get('fidelity', '?')})"
