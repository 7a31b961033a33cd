"""Recordings of a run in MCAP, and regression replay from them.

A recording holds the daemon's inputs (camera frames as lossless PNG
``foxglove.CompressedImage`` messages, or the perception outputs at
``detections`` fidelity; joint states; operator commands; the cycle clock)
and its decisions (supervisor state, command, distances, tracks, events), on
JSON channels with JSON schemas that Foxglove shows.  Every message carries
its cycle's index.  The zone file travels with it as an attachment; the
``safetyd`` metadata record, written when the recording is closed, holds the
scenario, the effective seed and fidelity, the number of cycles, the last
cycle's time and whether the run ended normally.

``regression_replay(path)`` first checks the whole file (every cycle
0..n-1 present once with all of its inputs and decisions, as many cycles as
the metadata says, a complete run) and refuses anything else as bad input
(ConfigError, ``FILE:1:1: (file): ...``); then runs a fresh daemon on the
recorded inputs, decoding the frames cycle by cycle, and compares every
decision, every track and every event with the recorded ones; the first
difference is reported.  Frames are PNG (lossless) precisely so that this
can be exact.
"""

from __future__ import annotations

import base64
import enum
import hashlib
import json
import math
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from safetyd.errors import ConfigError, ConfigIssue
from safetyd.types import (Blob, CameraHealth, Command, Frame, JointState, PerceptionOutput)

FORMAT = "2"         # 2: cycle-tagged events, tracks, stamps and distances, cycle count and completeness at close
FIDELITIES = ("pixels", "detections")

# a float field: a JSON number, or the string "nan", "inf" or "-inf" (JSON has no non-finite numbers)
NUM = {"type": ["number", "string"]}
NUM_OR_NULL = {"type": ["number", "string", "null"]}
_NUMS = {"type": "array", "items": NUM}
_CYCLE = {"type": "integer", "minimum": 0}

SCHEMAS = {
    "foxglove.CompressedImage": {
        "type": "object", "title": "foxglove.CompressedImage",
        "properties": {"timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
                       "frame_id": {"type": "string"}, "format": {"type": "string"},
                       "data": {"type": "string", "contentEncoding": "base64"},
                       "seq": {"type": "integer"}, "stamp": NUM, "cycle": _CYCLE}},
    "safetyd.JointState": {"type": "object", "properties": {
        "cycle": _CYCLE, "stamp": NUM, "positions": _NUMS, "velocities": _NUMS,
        "nominal_velocities": {"type": ["array", "null"], "items": NUM}}},
    "safetyd.PerceptionOutputs": {"type": "object", "properties": {"cycle": _CYCLE, "outputs": {"type": "array", "items": {
        "type": "object", "properties": {
            "health": {"type": "object", "properties": {
                "camera": {"type": "string"}, "stamp": NUM_OR_NULL, "seq": {"type": ["integer", "null"]},
                "ready": {"type": "boolean"}, "rebuilding": {"type": "boolean"}, "frozen": {"type": "boolean"},
                "dark": {"type": "boolean"}}},
            "blobs": {"type": "array", "items": {"type": "object", "properties": {
                "camera": {"type": "string"}, "stamp": NUM, "azimuth": NUM, "incidence_top": NUM,
                "incidence_bottom": NUM, "area_px": {"type": "integer"}, "bbox_px": {"type": "array", "items": {"type": "integer"}},
                "centroid_px": _NUMS, "pattern_id": {"type": "integer"}, "confidence": NUM,
                "top_occluded": {"type": "boolean"}, "half_width": NUM}}}}}}}},
    "safetyd.Cycle": {"type": "object", "properties": {"cycle": _CYCLE, "now": {"type": "number"},
                                                       "reset": {"type": "boolean"}, "frames": {"type": "integer"},
                                                       "joints": {"type": "boolean"}}},
    "safetyd.Decision": {"type": "object", "properties": {
        "cycle": _CYCLE, "now": NUM, "state": {"type": "string"}, "reason": {"type": "string"},
        "command": {"type": "object", "properties": {
            "stamp": NUM, "mode": {"type": "string"}, "speed_scale": NUM, "reorient_azimuth": NUM_OR_NULL,
            "max_joint_speed": NUM_OR_NULL, "joint1_velocity": NUM_OR_NULL}},
        "separation_m": NUM, "protective_distance_m": NUM, "warning_distance_m": NUM, "speed_scale": NUM,
        "pose_error_m": NUM_OR_NULL}},
    "safetyd.Tracks": {"type": "object", "properties": {"cycle": _CYCLE, "tracks": {"type": "array", "items": {
        "type": "object", "properties": {"id": {"type": "integer"}, "status": {"type": "string"}, "x": NUM, "y": NUM,
                                         "vx": NUM, "vy": NUM, "z_d": NUM}}}}},
    "safetyd.Event": {"type": "object", "properties": {
        "cycle": _CYCLE, "after_cycle": {"type": "boolean"}, "t": NUM, "kind": {"type": "string"},
        "from": {"type": "string"}, "to": {"type": "string"}, "reason": {"type": "string"},
        "terms": {"type": "object"}, "person": {"type": ["integer", "null"]}, "link": {"type": ["string", "null"]},
        "detail": {"type": "string"}}},
}


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _f(x) -> float | str | None:
    """Floats as JSON: exact round trip (repr), inf/nan as strings."""
    if x is None:
        return None
    x = float(x)
    if math.isfinite(x):
        return x
    return str(x)


def _unf(x):
    """The inverse of _f; anything but a number, None or a non-finite float's string is refused."""
    if x is None or (isinstance(x, (int, float)) and not isinstance(x, bool)):
        return x
    if isinstance(x, str) and x in ("nan", "inf", "-inf"):
        return float(x)
    raise ValueError(f"expected a number, got {x!r}")


def _clean(x):
    """A JSON-safe copy: floats through _f, tuples and arrays as lists, numpy scalars and enums as Python values."""
    if x is None or isinstance(x, (bool, str)):
        return x
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return _f(x)
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_clean(v) for v in x]
    if isinstance(x, enum.Enum):
        return _clean(x.value)
    return str(x)


def _dumps(msg: dict) -> bytes:
    return json.dumps(msg, allow_nan=False).encode()


def _roundtrip(x):
    """What x reads back as from a recording (the form decisions are compared in)."""
    return json.loads(json.dumps(_clean(x), allow_nan=False))


def command_dict(c: Command) -> dict:
    return {"stamp": _f(c.stamp), "mode": c.mode.value, "speed_scale": _f(c.speed_scale),
            "reorient_azimuth": _f(c.reorient_azimuth), "max_joint_speed": _f(c.max_joint_speed),
            "joint1_velocity": _f(c.joint1_velocity)}


def decision_dict(res) -> dict:
    return {"now": _f(res.now), "state": res.state.name, "reason": res.reason, "command": command_dict(res.command),
            "separation_m": _f(res.separation_m), "protective_distance_m": _f(res.protective_distance_m),
            "warning_distance_m": _f(res.warning_distance_m), "speed_scale": _f(res.speed_scale),
            "pose_error_m": _f(res.pose_error_m)}


def tracks_list(tracks) -> list[dict]:
    return [{"id": int(tr.id), "status": tr.status.value, "x": _f(tr.xy[0]), "y": _f(tr.xy[1]),
             "vx": _f(tr.v[0]), "vy": _f(tr.v[1]), "z_d": _f(tr.z_d)} for tr in tracks]


def event_dict(ev) -> dict:
    return _clean(ev.to_json_dict())


def _output_dict(o: PerceptionOutput) -> dict:
    h = o.health
    return {"health": {"camera": h.camera, "stamp": _f(h.stamp), "seq": h.seq, "ready": h.ready, "rebuilding": h.rebuilding,
                       "frozen": h.frozen, "dark": h.dark},
            "blobs": [{"camera": b.camera, "stamp": _f(b.stamp), "azimuth": _f(b.azimuth), "incidence_top": _f(b.incidence_top),
                       "incidence_bottom": _f(b.incidence_bottom), "area_px": int(b.area_px), "bbox_px": [int(v) for v in b.bbox_px],
                       "centroid_px": [_f(v) for v in b.centroid_px], "pattern_id": int(b.pattern_id),
                       "confidence": _f(b.confidence), "top_occluded": bool(b.top_occluded),
                       "half_width": _f(b.half_width)} for b in o.blobs]}


_BLOB_FLOATS = ("stamp", "azimuth", "incidence_top", "incidence_bottom", "confidence", "half_width")


def _output_from(d: dict) -> PerceptionOutput:
    h = CameraHealth(**{**d["health"], "stamp": _unf(d["health"]["stamp"])})
    blobs = tuple(Blob(**{**b, **{k: _unf(b.get(k, "nan")) for k in _BLOB_FLOATS},
                          "bbox_px": tuple(b["bbox_px"]), "centroid_px": tuple(_unf(v) for v in b["centroid_px"])})
                  for b in d["blobs"])
    return PerceptionOutput(health=h, blobs=blobs)


def _floats(v, what: str) -> np.ndarray:
    if not isinstance(v, list):
        raise ValueError(f"{what} is not a list")
    return np.array([_unf(x) for x in v], dtype=float)


def urdf_sha256(model: str) -> str | None:
    """sha256 of robot.model's URDF, a file path or a built-in model's file (None for a file that cannot
    be read: a built-in model's file changes with safetyd's version)."""
    from safetyd.arm_model import urdf_path
    try:
        return hashlib.sha256(urdf_path(model).read_bytes()).hexdigest()
    except OSError:
        return None


class Recorder:
    """Writes one run to an MCAP file, cycle by cycle.  ``close()`` writes the
    metadata (cycle count, completeness); ``close(interrupted=...)`` marks the
    recording partial, which regression replay refuses."""

    def __init__(self, path: str | Path, loaded, fidelity: str | None = None, seed: int | None = None):
        from mcap.writer import Writer

        self._fh = open(path, "wb")
        self._w = Writer(self._fh)
        self._w.start(profile="", library="safetyd")
        self._schemas = {n: self._w.register_schema(n, "jsonschema", json.dumps(s).encode()) for n, s in SCHEMAS.items()}
        self._channels: dict[str, int] = {}
        self._k = 0
        self._first_now = self._last_now = None
        self._closed = False
        self._fidelity = fidelity or loaded.scenario.fidelity
        self._detections = self._fidelity == "detections"
        zones_text = Path(loaded.zones_path).read_bytes()
        self._w.add_attachment(0, 0, "zones.yaml", "application/yaml", zones_text)
        self._meta = {"format": FORMAT, "scenario": loaded.scenario.name,
                      "seed": str(loaded.scenario.seed if seed is None else seed),
                      "fidelity": self._fidelity, "zones_path": str(loaded.zones_path)}
        model = loaded.zones.robot.model
        self._meta["urdf"] = model
        self._meta["urdf_sha256"] = urdf_sha256(model) or ""

    def _ch(self, topic: str, schema: str) -> int:
        if topic not in self._channels:
            self._channels[topic] = self._w.register_channel(topic, "json", self._schemas[schema])
        return self._channels[topic]

    def _put(self, topic: str, schema: str, t: float, msg: dict) -> None:
        self._w.add_message(self._ch(topic, schema), log_time=_ns(t), publish_time=_ns(t), data=_dumps(msg))

    def cycle(self, res) -> None:
        t = res.now
        k = self._k
        self._put("/cycle", "safetyd.Cycle", t, {"cycle": k, "now": t, "reset": bool(res.reset_requested),
                                                 "frames": len(res.frames), "joints": res.joints is not None})
        for f in res.frames:
            ok, png = cv2.imencode(".png", f.image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
            stamp = float(f.stamp)
            sec = int(math.floor(stamp)) if math.isfinite(stamp) else 0
            nsec = min(int(round((stamp - sec) * 1e9)), 999_999_999) if math.isfinite(stamp) else 0
            self._put(f"/camera/{f.camera}/image", "foxglove.CompressedImage", t,
                      {"timestamp": {"sec": sec, "nsec": nsec}, "frame_id": f.camera,
                       "format": "png", "data": base64.b64encode(png.tobytes()).decode(), "seq": int(f.seq),
                       "stamp": _f(stamp), "cycle": k})
        if self._detections:
            self._put("/perception", "safetyd.PerceptionOutputs", t,
                      {"cycle": k, "outputs": [_output_dict(o) for o in res.outputs]})
        j = res.joints
        if j is not None:
            self._put("/joints", "safetyd.JointState", t,
                      {"cycle": k, "stamp": _f(j.stamp), "positions": [_f(v) for v in j.positions],
                       "velocities": [_f(v) for v in j.velocities],
                       "nominal_velocities": None if j.nominal_velocities is None else [_f(v) for v in j.nominal_velocities]})
        self._put("/supervisor/decision", "safetyd.Decision", t, decision_dict(res) | {"cycle": k})
        self._put("/tracks", "safetyd.Tracks", t, {"cycle": k, "tracks": tracks_list(res.tracks)})
        for ev in res.events:
            self._put("/events", "safetyd.Event", t, event_dict(ev) | {"cycle": k})
        self._first_now = t if self._first_now is None else self._first_now
        self._last_now = t
        self._k += 1

    def event(self, ev) -> None:
        """An event logged after the last cycle's step (the daemon's shutdown)."""
        if self._k == 0:
            raise ValueError("an event after the last cycle, but no cycle was recorded")
        self._put("/events", "safetyd.Event", self._last_now, event_dict(ev) | {"cycle": self._k - 1, "after_cycle": True})

    def close(self, interrupted: str | None = None) -> None:
        """Finish the file.  interrupted: why the run did not end (e.g. "KeyboardInterrupt"): the
        recording is kept but marked partial."""
        if self._closed:
            return
        self._closed = True
        try:
            meta = dict(self._meta, cycles=str(self._k), complete="false" if interrupted else "true",
                        interrupted=interrupted or "")
            if self._k:
                meta.update(first_now=repr(float(self._first_now)), last_now=repr(float(self._last_now)),
                            duration_s=repr(float(self._last_now - self._first_now)))
            self._w.add_metadata("safetyd", meta)
            self._w.finish()
        finally:
            self._fh.close()


# ----------------------------------------------------------------------
# reading


@dataclass
class _Cycle:
    now: float
    reset: bool
    frames: list
    joints: JointState | None
    outputs: list | None
    decision: dict | None
    index: int = 0
    n_frames: int = 0
    has_joints: bool = True
    tracks: list | None = None
    events: list = field(default_factory=list)
    after_events: list = field(default_factory=list)
    frames_seen: int = 0


def _bad(path, message: str) -> ConfigError:
    return ConfigError([ConfigIssue(str(path), 1, 1, "(file)", message)])


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


@dataclass
class Recording:
    """A checked recording: its zone file, metadata and cycles (without their frames:
    ``iter_cycles`` decodes those cycle by cycle)."""

    path: str
    zones: bytes
    meta: dict
    cycles: list[_Cycle]
    camera_topics: list[str]

    def iter_cycles(self):
        """The cycles in order, each with its decoded frames (only one cycle's frames in memory at a time)."""
        if not any(c.n_frames for c in self.cycles):
            yield from self.cycles
            return
        with open(self.path, "rb") as fh:
            try:
                it = _in_file_order(fh, self.camera_topics)
            except Exception as e:
                raise _bad(self.path, f"not a readable MCAP recording ({type(e).__name__}: {e})") from None
            for c in self.cycles:
                frames = []
                for _ in range(c.n_frames):
                    try:
                        item = next(it, None)
                        if item is None:
                            raise ValueError("the file ends before it")
                        d = json.loads(item[2].data)
                        if d["cycle"] != c.index:
                            raise ValueError(f"found cycle {d['cycle']}'s instead")
                        img = cv2.imdecode(np.frombuffer(base64.b64decode(d["data"], validate=True), np.uint8),
                                           cv2.IMREAD_COLOR)
                        if img is None:
                            raise ValueError("not a decodable PNG")
                    except Exception as e:
                        raise _bad(self.path, f"cycle {c.index}: camera frame {len(frames) + 1} of {c.n_frames}: "
                                              f"{type(e).__name__}: {e}") from None
                    frames.append(Frame(camera=d["frame_id"], seq=d["seq"], stamp=_unf(d["stamp"]), image=img))
                yield replace(c, frames=frames)


def _in_file_order(fh, topics=None):
    """(schema, channel, message) in the order written, one chunk in memory at a time.  (The seeking
    reader's insert-order queue decompresses every chunk before it yields the first message: a pixel
    recording whole in memory.)"""
    from mcap.reader import NonSeekingReader

    return NonSeekingReader(fh).iter_messages(topics=topics, log_time_order=False)


def scan_recording(path: str | Path) -> Recording:
    """Read and check a recording's structure (every message JSON and well formed, cycles 0..n-1 once each
    with their joints, decision, tracks and, at detections fidelity, perception outputs; as many cycles and
    frames as recorded; a complete run); frames are checked but not decoded.  Raises ConfigError
    (``FILE:1:1: (file): ...``) for anything else."""
    from mcap.reader import make_reader

    try:
        fh = open(path, "rb")
    except OSError as e:
        raise _bad(path, f"cannot read: {e.strerror or e}") from None
    with fh:
        try:
            reader = make_reader(fh)
            zones = None
            meta = None
            for a in reader.iter_attachments():
                if a.name == "zones.yaml":
                    zones = a.data
            for m in reader.iter_metadata():
                if m.name == "safetyd":
                    meta = dict(m.metadata)
        except Exception as e:       # truncated or not MCAP: bad input, not a decision that differs
            raise _bad(path, f"not a readable MCAP recording ({type(e).__name__}: {e})") from None
        meta = _check_meta(path, meta)
        if zones is None:
            raise _bad(path, "not a safetyd recording (no zone file attached)")
        cycles: list[_Cycle] = []
        camera_topics: set[str] = set()
        try:
            fh.seek(0)
            messages = _in_file_order(fh)
            for _schema, channel, msg in messages:
                _scan_message(path, channel.topic, msg.data, cycles, camera_topics, meta["fidelity"])
        except ConfigError:
            raise
        except Exception as e:
            raise _bad(path, f"not a readable MCAP recording ({type(e).__name__}: {e})") from None
    _check_cycles(path, meta, cycles)
    return Recording(str(path), zones, meta, cycles, sorted(camera_topics))


def _check_meta(path, meta: dict | None) -> dict:
    if meta is None:
        raise _bad(path, "not a safetyd recording (no safetyd metadata)")
    if meta.get("format") != FORMAT:
        raise _bad(path, f"recorded by another safetyd version (recording format {meta.get('format', '1')!r}, "
                         f"this one reads {FORMAT!r}): record it again")
    n = meta.get("cycles", "")
    if not n.isdigit():
        raise _bad(path, f"metadata: cycles {n!r} is not a number of cycles")
    if meta.get("complete") != "true":
        why = meta.get("interrupted") or "unknown"
        raise _bad(path, f"incomplete recording: the run was interrupted ({why}) after {n} cycles; "
                         "there is no complete run to compare with: record it again")
    if meta.get("fidelity") not in FIDELITIES:
        raise _bad(path, f"metadata: unknown fidelity {meta.get('fidelity')!r} (pixels or detections)")
    return meta


def _scan_message(path, topic: str, data: bytes, cycles: list[_Cycle], camera_topics: set, fidelity: str) -> None:
    known = topic in ("/cycle", "/joints", "/perception", "/supervisor/decision", "/tracks", "/events")
    camera = topic.startswith("/camera/") and topic.endswith("/image")
    if not (known or camera):
        return                          # someone else's channel: not ours to check
    where = f"{topic} message"
    try:
        d = json.loads(data)
    except Exception as e:
        raise _bad(path, f"{where} after cycle {len(cycles) - 1}: not JSON ({e})") from None
    if not isinstance(d, dict) or not _is_int(d.get("cycle")):
        raise _bad(path, f"{where} after cycle {len(cycles) - 1}: not an object with an integer cycle index")
    k = d["cycle"]
    if topic == "/cycle":
        if k != len(cycles):
            raise _bad(path, f"cycle indices not contiguous: cycle {k} where cycle {len(cycles)} was expected")
        now = d.get("now")
        if not _is_num(now) or not math.isfinite(now):
            raise _bad(path, f"cycle {k}: now {now!r} is not a finite number")
        if not isinstance(d.get("reset"), bool) or not _is_int(d.get("frames")) or d["frames"] < 0 \
                or not isinstance(d.get("joints"), bool):
            raise _bad(path, f"cycle {k}: /cycle message without a boolean reset, a frame count and a boolean joints")
        cycles.append(_Cycle(float(now), d["reset"], [], None, None, None, index=k, n_frames=d["frames"],
                             has_joints=d["joints"]))
        return
    if not cycles or k != cycles[-1].index:
        what = "an event" if topic == "/events" else f"a {topic} message"
        last = cycles[-1].index if cycles else None
        raise _bad(path, f"{what} of cycle {k} outside the recorded cycles (it follows "
                         + (f"cycle {last}'s /cycle message)" if cycles else "no /cycle message)"))
    c = cycles[-1]
    where = f"cycle {k}: {topic}"
    try:
        if camera:
            if not (isinstance(d.get("frame_id"), str) and _is_int(d.get("seq")) and d.get("format") == "png"
                    and isinstance(d.get("data"), str)):
                raise ValueError("not a PNG frame with frame_id, seq and data")
            _unf(d.get("stamp"))
            camera_topics.add(topic)
            c.frames_seen += 1
        elif topic == "/joints":
            if c.joints is not None:
                raise ValueError("a second message")
            nv = d.get("nominal_velocities")
            c.joints = JointState(stamp=_unf(d["stamp"]), positions=_floats(d["positions"], "positions"),
                                  velocities=_floats(d["velocities"], "velocities"),
                                  nominal_velocities=None if nv is None else _floats(nv, "nominal_velocities"))
        elif topic == "/perception":
            if c.outputs is not None:
                raise ValueError("a second message")
            if fidelity != "detections":
                raise ValueError("perception outputs in a pixels recording")
            c.outputs = [_output_from(o) for o in d["outputs"]]
        elif topic == "/supervisor/decision":
            if c.decision is not None:
                raise ValueError("a second message")
            if not (isinstance(d.get("state"), str) and isinstance(d.get("reason"), str)
                    and isinstance(d.get("command"), dict)):
                raise ValueError("no state, reason and command")
            c.decision = d
        elif topic == "/tracks":
            if c.tracks is not None:
                raise ValueError("a second message")
            if not isinstance(d.get("tracks"), list):
                raise ValueError("no list of tracks")
            c.tracks = d["tracks"]
        elif topic == "/events":
            after = d.pop("after_cycle", False)
            d.pop("cycle")
            (c.after_events if after is True else c.events).append(d)
    except (ValueError, TypeError, KeyError, AttributeError) as e:
        raise _bad(path, f"{where}: malformed ({type(e).__name__}: {e})") from None


def _check_cycles(path, meta: dict, cycles: list[_Cycle]) -> None:
    n = int(meta["cycles"])
    if not cycles:
        raise _bad(path, "not a safetyd recording (no cycles)")
    if len(cycles) != n:
        raise _bad(path, f"truncated or edited: {len(cycles)} cycles in the file, its metadata says {n}")
    try:
        last_now = float(meta.get("last_now", "nan"))
    except ValueError:
        last_now = math.nan
    if last_now != cycles[-1].now:
        raise _bad(path, f"the last cycle's time {cycles[-1].now!r} s is not the metadata's last_now "
                         f"{meta.get('last_now')!r}")
    for c in cycles:
        missing = [what for what, absent in (("/supervisor/decision", c.decision is None), ("/tracks", c.tracks is None),
                                             ("/joints", c.has_joints and c.joints is None),
                                             ("/perception", meta["fidelity"] == "detections" and c.outputs is None))
                   if absent]
        if missing:
            raise _bad(path, f"cycle {c.index}: no {' and no '.join(missing)} message")
        if not c.has_joints and c.joints is not None:
            raise _bad(path, f"cycle {c.index}: a /joints message where its /cycle message says none")
        if c.frames_seen != c.n_frames:
            raise _bad(path, f"cycle {c.index}: {c.frames_seen} camera frames, its /cycle message says {c.n_frames}")
        if c.after_events and c is not cycles[-1]:
            raise _bad(path, f"cycle {c.index}: an event logged after the run's end, but it is not the last cycle")


def read_recording(path: str | Path):
    """(zones text, metadata, [cycles with their frames]) of a checked recording (ConfigError if it is not one)."""
    rec = scan_recording(path)
    return rec.zones, rec.meta, list(rec.iter_cycles())


class _RecordedHardware:
    """Plays recorded inputs back, one cycle per ``advance``."""

    def __init__(self, camera_names, cycles):
        self.camera_names = tuple(camera_names)
        self._cycles = iter(cycles)
        self._c: _Cycle | None = None
        self.sent: list[Command] = []

    def advance(self) -> _Cycle:
        self._c = next(self._cycles)
        return self._c

    def read_frames(self):
        return list(self._c.frames)

    def read_joints(self):
        return self._c.joints

    def read_perception(self):
        return list(self._c.outputs or [])

    def send(self, command: Command) -> None:
        self.sent.append(command)


def _first_list_difference(what: str, want: list, got: list) -> str:
    for i, (w, g) in enumerate(zip(want, got)):
        if w != g:
            return f"{what}[{i}] recorded {w!r}, replayed {g!r}"
    n = min(len(want), len(got))
    longer, which = (want, "recorded") if len(want) > n else (got, "replayed")
    return f"{len(want)} {what} recorded, {len(got)} replayed; {what}[{n}] only {which}: {longer[n]!r}"


def regression_replay(path: str | Path) -> tuple[bool, str]:
    """Run the daemon on a recording's inputs; (True, summary) when every
    decision, track and event is reproduced exactly, else (False, the first
    difference).  Raises ConfigError for a file that is not a readable, complete
    safetyd recording."""
    from safetyd.arm_model import urdf_path
    from safetyd.config import load_zones
    from safetyd.daemon import Daemon
    from safetyd.eventlog import EventLog

    rec = scan_recording(path)
    meta = rec.meta
    with tempfile.TemporaryDirectory(prefix="safetyd-regression-") as tmp:
        zp = Path(tmp) / "zones.yaml"
        zp.write_bytes(rec.zones)
        try:
            cfg = load_zones(zp)
        except ConfigError as e:
            raise ConfigError([ConfigIssue(str(path), 1, 1, "(file)",
                                           f"attached zones.yaml:{i.line}:{i.col}: {i.key}: {i.message}")
                               for i in e.issues]) from None
        note = ""
        model = cfg.robot.model
        if model.endswith(".urdf"):
            if not urdf_path(model).is_file():
                raise _bad(path, f"the attached zone file's robot.model {model} is not a file here (a relative path "
                                 "is taken from the working directory)")
        want_sha, got_sha = meta.get("urdf_sha256"), urdf_sha256(model)
        # (a built-in model's hash is recorded since 2026-12-21: older recordings have none to compare)
        if (model.endswith(".urdf") or want_sha is not None) and want_sha != got_sha:
            note = (f" (note: {model} is not the URDF recorded: sha256 {(got_sha or 'none')[:12]}..., recorded "
                    f"{(want_sha or 'none')[:12]}...)")
        hw = _RecordedHardware([c.name for c in cfg.cameras], rec.iter_cycles())

        class _Clock:
            t = rec.cycles[0].now

            def now(self):
                return self.t

        clock = _Clock()
        log = EventLog(Path(tmp) / "events.jsonl")
        daemon = Daemon(cfg, hw, clock, log, use_detections=meta["fidelity"] == "detections")
        try:
            for c in rec.cycles:
                c = hw.advance()
                clock.t = c.now
                if c.reset:
                    daemon.request_reset()
                res = daemon.step()
                diff = _difference(c, res)
                if diff:
                    return False, f"first difference at cycle {c.index} (t = {c.now:.3f} s): {diff}{note}"
            last = rec.cycles[-1]
            got = [_roundtrip(event_dict(daemon.shutdown()))]
            if got != last.after_events:
                return False, (f"first difference after the last cycle {last.index} (t = {last.now:.3f} s): "
                               + _first_list_difference("shutdown events", last.after_events, got) + note)
        finally:
            daemon.close()
            log.close()
    return True, (f"{len(rec.cycles)} cycles reproduced exactly: decisions, tracks and events "
                  f"({meta.get('scenario', '?')}, seed {meta.get('seed', '?')}, {meta['fidelity']}){note}")


def _difference(c: _Cycle, res) -> str | None:
    got = _roundtrip(decision_dict(res))
    want = {k: v for k, v in (c.decision or {}).items() if k != "cycle"}
    for key in list(got) + [k for k in want if k not in got]:
        if got.get(key) != want.get(key):
            return f"{key} recorded {want.get(key)!r}, replayed {got.get(key)!r}"
    got_events = [_roundtrip(event_dict(ev)) for ev in res.events]
    if got_events != c.events:
        return _first_list_difference("events", c.events, got_events)
    got_tracks = _roundtrip(tracks_list(res.tracks))
    if got_tracks != c.tracks:
        return _first_list_difference("tracks", c.tracks, got_tracks)
    return None
