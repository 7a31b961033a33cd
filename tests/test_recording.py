"""Recordings (MCAP) and regression replay: what is recorded, what is compared, what is refused."""

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from safetyd.cli import main
from safetyd.errors import ConfigError
from safetyd.recording import SCHEMAS, Recorder, read_recording, regression_replay, scan_recording
from safetyd.scenario import load_scenario
from sim.replay import run_scenario

DATA = Path(__file__).parent / "data"
ROOT = Path(__file__).parent.parent


def _short(tmp: Path, duration: float = 3.0, fidelity: str = "detections", zones: Path | None = None) -> Path:
    """tests/data/short.yaml cut to ``duration`` s (its reset at 5 s dropped when it is past the end)."""
    text = (DATA / "short.yaml").read_text()
    text = text.replace("duration_s: 6", f"duration_s: {duration}")
    text = text.replace("zones: ../../zones/lab.yaml", f"zones: {zones or ROOT / 'zones' / 'lab.yaml'}")
    if duration < 5:
        text = text.replace("commands:\n  - {t: 5.0, command: reset}\n", "")
    text += f"fidelity: {fidelity}\n"
    p = tmp / f"short-{duration:g}-{fidelity}.yaml"
    p.write_text(text)
    return p


def _record(path: Path, scenario: Path, seed=None, fidelity=None):
    ls = load_scenario(scenario)
    rec = Recorder(path, ls, fidelity) if seed is None else Recorder(path, ls, fidelity, seed)
    res = run_scenario(ls, recorder=rec, seed=seed, fidelity=fidelity)
    rec.close()
    return res


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """The full short scenario (6 s, detections, a reset at 5 s) recorded once, and its run."""
    tmp = tmp_path_factory.mktemp("rec")
    path = tmp / "short.mcap"
    res = _record(path, DATA / "short.yaml")
    return path, res


def _messages(path):
    with open(path, "rb") as fh:
        return [(c.topic, json.loads(m.data)) for _s, c, m in make_reader(fh).iter_messages(log_time_order=False)]


def _meta(path):
    with open(path, "rb") as fh:
        return {m.name: dict(m.metadata) for m in make_reader(fh).iter_metadata()}


def rewrite(src, dst, transform=lambda topic, d: d, attachment=None, metadata=None):
    """Copy a recording, transform(topic, dict) -> dict | None (None drops the message); attachment(bytes) and
    metadata(dict | None) -> dict | None edit those."""
    with open(src, "rb") as fh, open(dst, "wb") as out:
        r = make_reader(fh)
        w = Writer(out)
        w.start(profile="", library="test")
        schemas, chans = {}, {}
        for schema, channel, msg in r.iter_messages(log_time_order=False):
            d = transform(channel.topic, json.loads(msg.data))
            if d is None:
                continue
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in chans:
                chans[channel.id] = w.register_channel(channel.topic, channel.message_encoding, schemas[schema.id])
            w.add_message(chans[channel.id], log_time=msg.log_time, publish_time=msg.publish_time,
                          data=json.dumps(d).encode())
        fh.seek(0)
        r = make_reader(fh)
        for a in r.iter_attachments():
            w.add_attachment(a.log_time, a.create_time, a.name, a.media_type,
                             a.data if attachment is None else attachment(a.data))
        metas = [dict(m.metadata) for m in r.iter_metadata() if m.name == "safetyd"]
        md = metas[0] if metas else None
        md = md if metadata is None else metadata(md)
        if md is not None:
            w.add_metadata("safetyd", md)
        w.finish()
    return dst


def _refused(path) -> str:
    with pytest.raises(ConfigError) as e:
        regression_replay(path)
    (issue,) = e.value.issues
    s = str(issue)
    assert s.startswith(f"{path}:1:1: (file): "), s
    return s[len(f"{path}:1:1: (file): "):]


def _first_event_cycle(path) -> tuple[int, dict]:
    for topic, d in _messages(path):
        if topic == "/events":
            return d["cycle"], d
    raise AssertionError("no event")


# ----------------------------------------------------------------------
# what is recorded and compared


def test_a_clean_recording_reproduces_every_cycle_track_and_event(recorded):
    path, res = recorded
    ok, msg = regression_replay(path)
    assert ok, msg
    assert msg == (f"{len(res.cycles)} cycles reproduced exactly: decisions, tracks and events "
                   "(short, seed 3, detections)")
    events = [d for t, d in _messages(path) if t == "/events"]
    ran = [ev for c in res.cycles for ev in c.events]
    assert len(events) == len(ran) + 1 >= 4          # every cycle's events, and the shutdown's
    assert all("cycle" in d for d in events)


def test_events_are_tagged_with_their_cycle_and_compared(recorded, tmp_path):
    path, res = recorded
    k, ev = _first_event_cycle(path)
    assert res.cycles[k].events and res.cycles[k].events[0].reason == ev["reason"]
    assert ev["cycle"] == k and res.cycles[k].now == ev["t"]
    wrong = rewrite(path, tmp_path / "reason.mcap", lambda t, d: dict(d, reason="tampered")
                    if t == "/events" and d["cycle"] == k else d)
    ok, msg = regression_replay(wrong)
    assert not ok
    assert msg.startswith(f"first difference at cycle {k} (t = {res.cycles[k].now:.3f} s): events[0] recorded ")
    assert "'reason': 'tampered'" in msg
    dropped = rewrite(path, tmp_path / "dropped.mcap", lambda t, d: None if t == "/events" and d["cycle"] == k else d)
    ok, msg = regression_replay(dropped)
    assert not ok and msg.startswith(f"first difference at cycle {k} (t = {res.cycles[k].now:.3f} s): "
                                     "0 events recorded, 1 replayed; events[0] only replayed: ")
    terms = rewrite(path, tmp_path / "terms.mcap", lambda t, d: dict(d, terms={})
                    if t == "/events" and d["cycle"] == k else d)
    ok, msg = regression_replay(terms)
    assert not ok and f"at cycle {k} " in msg and "events[0] recorded" in msg


def test_the_shutdown_event_is_recorded_after_the_last_cycle_and_compared(recorded, tmp_path):
    path, res = recorded
    last = [d for t, d in _messages(path) if t == "/events"][-1]
    n = len(res.cycles)
    assert last == {"t": res.cycles[-1].now, "kind": "transition", "from": res.cycles[-1].state.name, "to": "STOP",
                    "reason": "shutdown", "terms": {}, "person": None, "link": None, "detail": "",
                    "cycle": n - 1, "after_cycle": True}
    wrong = rewrite(path, tmp_path / "shutdown.mcap", lambda t, d: dict(d, reason="x") if d.get("after_cycle") else d)
    ok, msg = regression_replay(wrong)
    assert not ok and msg.startswith(f"first difference after the last cycle {n - 1} (t = 6.000 s): "
                                     "shutdown events[0] recorded ")
    lost = rewrite(path, tmp_path / "lost.mcap", lambda t, d: None if d.get("after_cycle") else d)
    ok, msg = regression_replay(lost)
    assert not ok and "0 shutdown events recorded, 1 replayed" in msg


def test_tracks_are_compared_exactly(recorded, tmp_path):
    path, res = recorded
    k = next(i for i, c in enumerate(res.cycles) if c.tracks)
    tr = res.cycles[k].tracks[0]
    (rec_tr, *_), = [d["tracks"] for t, d in _messages(path) if t == "/tracks" and d["cycle"] == k]
    assert rec_tr == {"id": tr.id, "status": tr.status.value, "x": float(tr.xy[0]), "y": float(tr.xy[1]),
                      "vx": float(tr.v[0]), "vy": float(tr.v[1]), "z_d": float(tr.z_d)}
    for key in ("id", "status", "x", "y", "vx", "vy", "z_d"):
        bump = (lambda v: v + 1) if key == "id" else (lambda v: "lost") if key == "status" else (lambda v: v + 1e-12)
        wrong = rewrite(path, tmp_path / f"{key}.mcap", lambda t, d: dict(d, tracks=[{**d["tracks"][0], key: bump(
            d["tracks"][0][key])}] + d["tracks"][1:]) if t == "/tracks" and d["cycle"] == k else d)
        ok, msg = regression_replay(wrong)
        assert not ok and msg.startswith(f"first difference at cycle {k} (t = {res.cycles[k].now:.3f} s): "
                                         "tracks[0] recorded "), (key, msg)
    gone = rewrite(path, tmp_path / "gone.mcap", lambda t, d: dict(d, tracks=[]) if t == "/tracks" and d["cycle"] == k else d)
    ok, msg = regression_replay(gone)
    assert not ok and f"at cycle {k} " in msg and f"0 tracks recorded, {len(res.cycles[k].tracks)} replayed" in msg


def test_command_stamp_warning_distance_and_pose_error_are_recorded_and_compared(recorded, tmp_path):
    path, res = recorded
    d10 = [d for t, d in _messages(path) if t == "/supervisor/decision"][10]
    c10 = res.cycles[10]
    assert d10["command"]["stamp"] == c10.command.stamp == c10.now
    assert d10["warning_distance_m"] == c10.warning_distance_m and d10["pose_error_m"] is None  # no frames: no check
    for key, edit, field in ((("command", lambda d: dict(d, command=dict(d["command"], stamp=d["command"]["stamp"] - 10)), "command")),
                             ("warn", lambda d: dict(d, warning_distance_m=2 * d["warning_distance_m"]), "warning_distance_m"),
                             ("pose", lambda d: dict(d, pose_error_m=0.01), "pose_error_m")):
        wrong = rewrite(path, tmp_path / f"{key}.mcap", lambda t, d: edit(d) if t == "/supervisor/decision" and d["cycle"] == 10 else d)
        ok, msg = regression_replay(wrong)
        assert not ok and msg.startswith(f"first difference at cycle 10 (t = 0.333 s): {field} recorded "), msg


# ----------------------------------------------------------------------
# what is refused (bad input, exit 2), before any decision is compared


def test_a_truncated_or_gapped_recording_is_refused(recorded, tmp_path):
    path, res = recorded
    n = len(res.cycles)
    assert _meta(path)["safetyd"]["cycles"] == str(n) and _meta(path)["safetyd"]["last_now"] == "6.0"
    first60 = rewrite(path, tmp_path / "first60.mcap", lambda t, d: d if d["cycle"] < 60 else None)
    assert _refused(first60) == f"truncated or edited: 60 cycles in the file, its metadata says {n}"
    gaps = rewrite(path, tmp_path / "gaps.mcap", lambda t, d: None if d["cycle"] in (100, 102) else d)
    assert _refused(gaps) == "cycle indices not contiguous: cycle 101 where cycle 100 was expected"
    # cut at the end with the count edited to match: the last cycle's time is not the recorded one
    short = rewrite(path, tmp_path / "short.mcap", lambda t, d: d if d["cycle"] < 60 else None,
                    metadata=lambda m: dict(m, cycles="60"))
    assert _refused(short) == f"the last cycle's time {res.cycles[59].now!r} s is not the metadata's last_now '6.0'"
    # events of cycles that are not in the file
    stray = rewrite(path, tmp_path / "stray.mcap", lambda t, d: dict(d, cycle=n + 5) if t == "/events" else d)
    k, _ = _first_event_cycle(path)
    assert _refused(stray) == f"an event of cycle {n + 5} outside the recorded cycles (it follows cycle {k}'s /cycle message)"
    nocount = rewrite(path, tmp_path / "nocount.mcap", metadata=lambda m: {k: v for k, v in m.items() if k != "cycles"})
    assert _refused(nocount) == "metadata: cycles '' is not a number of cycles"
    old = rewrite(path, tmp_path / "old.mcap", metadata=lambda m: {k: v for k, v in m.items() if k != "format"})
    assert _refused(old) == "recorded by another safetyd version (recording format '1', this one reads '2'): record it again"


@pytest.mark.parametrize("case, transform, metadata, why", [
    ("no-joints", lambda t, d: None if t == "/joints" and d["cycle"] == 7 else d, None, "cycle 7: no /joints message"),
    ("no-perception", lambda t, d: None if t == "/perception" and d["cycle"] == 3 else d, None,
     "cycle 3: no /perception message"),
    ("no-decision", lambda t, d: None if t == "/supervisor/decision" and d["cycle"] == 0 else d, None,
     "cycle 0: no /supervisor/decision message"),
    ("no-tracks", lambda t, d: None if t == "/tracks" and d["cycle"] == 9 else d, None, "cycle 9: no /tracks message"),
    ("two-joints", lambda t, d: [d, d] if t == "/joints" and d["cycle"] == 4 else d, None,
     "cycle 4: /joints: malformed (ValueError: a second message)"),
    ("now-null", lambda t, d: dict(d, now=None) if t == "/cycle" and d["cycle"] == 2 else d, None,
     "cycle 2: now None is not a finite number"),
    ("now-string", lambda t, d: dict(d, now="abc") if t == "/cycle" else d, None, "cycle 0: now 'abc' is not a finite number"),
    ("now-nan", lambda t, d: dict(d, now="nan") if t == "/cycle" else d, None, "cycle 0: now 'nan' is not a finite number"),
    ("reset-string", lambda t, d: dict(d, reset="no") if t == "/cycle" else d, None,
     "cycle 0: /cycle message without a boolean reset, a frame count and a boolean joints"),
    ("cycle-string", lambda t, d: dict(d, cycle=str(d["cycle"])) if t == "/cycle" else d, None,
     "/cycle message after cycle -1: not an object with an integer cycle index"),
    ("positions-strings", lambda t, d: dict(d, positions=["a"] * len(d["positions"])) if t == "/joints" else d, None,
     "cycle 0: /joints: malformed (ValueError: expected a number, got 'a')"),
    ("health-extra-key", lambda t, d: dict(d, outputs=[dict(o, health=dict(o["health"], extra=1)) for o in d["outputs"]])
     if t == "/perception" and d["outputs"] else d, None, "/perception: malformed (TypeError: CameraHealth.__init__() got an "
     "unexpected keyword argument 'extra')"),
    ("decision-list", lambda t, d: ["x"] if t == "/supervisor/decision" else d, None,
     "/supervisor/decision message after cycle 0: not an object with an integer cycle index"),
    ("no-fidelity", None, lambda m: {k: v for k, v in m.items() if k != "fidelity"}, "metadata: unknown fidelity None (pixels or detections)"),
    ("odd-fidelity", None, lambda m: dict(m, fidelity="voxels"), "metadata: unknown fidelity 'voxels' (pixels or detections)"),
    ("no-metadata", None, lambda m: None, "not a safetyd recording (no safetyd metadata)"),
    ("frames-claimed", lambda t, d: dict(d, frames=2) if t == "/cycle" and d["cycle"] == 5 else d, None,
     "cycle 5: 0 camera frames, its /cycle message says 2"),
])
def test_a_malformed_recording_is_bad_input_naming_what_is_wrong(recorded, tmp_path, case, transform, metadata, why):
    path, _ = recorded

    def tr(t, d):
        return d if transform is None else transform(t, d)

    flat = tmp_path / "flat.mcap"
    if case == "two-joints":         # a message written twice
        src = rewrite(path, tmp_path / "src.mcap")
        with open(src, "rb") as fh, open(flat, "wb") as out:
            r = make_reader(fh)
            w = Writer(out)
            w.start()
            ids = {}
            for s, c, m in r.iter_messages(log_time_order=False):
                if c.topic not in ids:
                    ids[c.topic] = w.register_channel(c.topic, "json", w.register_schema(s.name, s.encoding, s.data))
                for d in (lambda x: x if isinstance(x, list) else [x])(tr(c.topic, json.loads(m.data))):
                    w.add_message(ids[c.topic], log_time=m.log_time, publish_time=m.publish_time, data=json.dumps(d).encode())
            fh.seek(0)
            r = make_reader(fh)
            for a in r.iter_attachments():
                w.add_attachment(0, 0, a.name, a.media_type, a.data)
            for md in r.iter_metadata():
                w.add_metadata(md.name, dict(md.metadata))
            w.finish()
        bad = flat
    else:
        bad = rewrite(path, tmp_path / f"{case}.mcap", tr, metadata=metadata)
    got = _refused(bad)
    assert got.endswith(why) if case == "health-extra-key" else got == why, got


def test_a_malformed_recording_exits_2_on_the_command_line(recorded, tmp_path, capsys):
    path, _ = recorded
    bad = rewrite(path, tmp_path / "nojoints.mcap", lambda t, d: None if t == "/joints" and d["cycle"] == 7 else d)
    assert main(["replay", str(bad)]) == 2
    assert capsys.readouterr().err == f"{bad}:1:1: (file): cycle 7: no /joints message\n"
    upper = bad.rename(tmp_path / "NOJOINTS.MCAP")      # a recording whatever the case of its suffix
    assert main(["replay", str(upper)]) == 2
    assert capsys.readouterr().err == f"{upper}:1:1: (file): cycle 7: no /joints message\n"


def test_a_zone_file_error_inside_a_recording_names_the_recording(recorded, tmp_path):
    path, _ = recorded
    bad = rewrite(path, tmp_path / "zones.mcap", attachment=lambda b: b"version: 1\nrobot: [unclosed\n")
    with pytest.raises(ConfigError) as e:
        regression_replay(bad)
    (issue,) = e.value.issues
    assert str(issue).startswith(f"{bad}:1:1: (file): attached zones.yaml:3:1: (syntax): YAML: "), str(issue)
    schema = rewrite(path, tmp_path / "schema.mcap", attachment=lambda b: b.replace(b"human_speed_mps: 1.6", b"human_speed_mps: -1"))
    with pytest.raises(ConfigError) as e:
        regression_replay(schema)
    assert [str(i) for i in e.value.issues] == [f"{schema}:1:1: (file): attached zones.yaml:27:3: ssm.human_speed_mps: "
                                                "Input should be greater than or equal to 0"]


# ----------------------------------------------------------------------
# the command line


def test_an_interrupted_recording_is_kept_and_refused_as_incomplete(tmp_path, monkeypatch, capsys):
    rec = tmp_path / "int.mcap"
    real = Recorder.cycle

    def cycle(self, res):
        if self._k == 30:
            raise KeyboardInterrupt
        real(self, res)

    monkeypatch.setattr(Recorder, "cycle", cycle)
    assert main(["replay", str(_short(tmp_path)), "--record", str(rec), "--out", str(tmp_path / "o"), "--quiet"]) == 130
    monkeypatch.undo()
    m = _meta(rec)["safetyd"]
    assert (m["complete"], m["interrupted"], m["cycles"]) == ("false", "KeyboardInterrupt", "30")
    assert sum(1 for t, _ in _messages(rec) if t == "/cycle") == 30           # what was recorded is readable
    capsys.readouterr()
    assert main(["replay", str(rec)]) == 2
    assert capsys.readouterr().err == (f"{rec}:1:1: (file): incomplete recording: the run was interrupted "
                                       "(KeyboardInterrupt) after 30 cycles; there is no complete run to compare "
                                       "with: record it again\n")


def test_a_bad_record_path_is_refused_before_anything_runs(tmp_path, capsys):
    sc = str(_short(tmp_path))
    for path, why in ((tmp_path / "no" / "such" / "x.mcap", f"cannot write: no such directory '{tmp_path / 'no' / 'such'}'"),
                      (tmp_path, "is a directory; give a file name (e.g. run.mcap)")):
        assert main(["replay", sc, "--record", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
        assert capsys.readouterr().err == f"{path}:1:1: --record: {why}\n"
    assert not (tmp_path / "o").exists()


def test_the_metadata_has_the_effective_seed_and_fidelity(tmp_path, capsys):
    rec = tmp_path / "s.mcap"
    assert main(["replay", str(_short(tmp_path)), "--seed", "4", "--record", str(rec), "--out", str(tmp_path / "o"),
                 "--quiet"]) == 0
    m = _meta(rec)["safetyd"]
    assert (m["seed"], m["fidelity"], m["scenario"]) == ("4", "detections", "short")
    assert json.loads((tmp_path / "o" / "result.json").read_text())["seed"] == 4
    capsys.readouterr()
    assert main(["replay", str(rec)]) == 0
    assert capsys.readouterr().out == f"PASS {rec}: 91 cycles reproduced exactly: decisions, tracks and events (short, seed 4, detections)\n"


# ----------------------------------------------------------------------
# JSON and schemas


def _conforms(value, schema, where="") -> list[str]:
    """The JSON schema keywords these schemas use: type, properties, items."""
    names = {"number": (int, float), "integer": int, "string": str, "boolean": bool, "object": dict, "array": list,
             "null": type(None)}
    out = []
    types = schema.get("type")
    if types is not None:
        types = [types] if isinstance(types, str) else types
        ok = any(isinstance(value, names[t]) and not (t in ("number", "integer") and isinstance(value, bool)) for t in types)
        if not ok:
            out.append(f"{where}: {value!r} is not {types}")
    if isinstance(value, dict):
        for k, sub in schema.get("properties", {}).items():
            if k in value:
                out += _conforms(value[k], sub, f"{where}.{k}")
    if isinstance(value, list) and "items" in schema:
        for i, v in enumerate(value):
            out += _conforms(v, schema["items"], f"{where}[{i}]")
    return out


def _check_json_and_schemas(path) -> dict:
    counts = {}
    with open(path, "rb") as fh:
        for schema, channel, msg in make_reader(fh).iter_messages(log_time_order=False):
            def bad_constant(tok):
                raise AssertionError(f"{channel.topic}: invalid JSON token {tok}")
            d = json.loads(msg.data, parse_constant=bad_constant)
            problems = _conforms(d, json.loads(schema.data))
            assert not problems, (channel.topic, problems[:3])
            assert set(d) <= set(json.loads(schema.data)["properties"]), (channel.topic, set(d) - set(json.loads(schema.data)["properties"]))
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def test_every_message_is_valid_json_matching_its_schema_even_with_non_finite_values(tmp_path, recorded):
    import dataclasses

    from safetyd.types import Event, Track, TrackStatus

    path, res = recorded
    assert set(_check_json_and_schemas(path)) == {"/cycle", "/perception", "/joints", "/supervisor/decision", "/tracks", "/events"}
    ls = load_scenario(DATA / "short.yaml")
    c = res.cycles[40]
    nan, inf = math.nan, math.inf
    bad = dataclasses.replace(
        c, joints=dataclasses.replace(c.joints, positions=np.full(7, nan), stamp=inf),
        tracks=(Track(id=1, status=TrackStatus.CONFIRMED, stamp=0.0, xy=np.array([1.0, nan]), v=np.array([inf, 0.0]),
                      cov=np.eye(4), speed_toward_arm=0.0, z_d=inf),),
        events=(Event(c.now, "transition", "RUN", "FAULT", "nan_input", {"S": inf, "latency": nan, "v": np.float64(-inf)}),),
        separation_m=inf, protective_distance_m=nan, warning_distance_m=inf, pose_error_m=nan,
        command=dataclasses.replace(c.command, speed_scale=nan, reorient_azimuth=inf))
    rec = Recorder(tmp_path / "nonfinite.mcap", ls)
    rec.cycle(bad)
    rec.event(Event(c.now, "transition", "FAULT", "STOP", "shutdown", {"x": -inf}))
    rec.close()
    assert _check_json_and_schemas(tmp_path / "nonfinite.mcap")["/events"] == 2
    msgs = dict(_messages(tmp_path / "nonfinite.mcap"))
    assert msgs["/joints"]["positions"] == ["nan"] * 7 and msgs["/joints"]["stamp"] == "inf"
    assert msgs["/tracks"]["tracks"] == [{"id": 1, "status": "confirmed", "x": 1.0, "y": "nan", "vx": "inf", "vy": 0.0, "z_d": "inf"}]
    assert msgs["/supervisor/decision"]["pose_error_m"] == "nan" and msgs["/supervisor/decision"]["command"]["reorient_azimuth"] == "inf"
    _, _, (back,) = read_recording(tmp_path / "nonfinite.mcap")
    assert np.isnan(back.joints.positions).all() and back.joints.stamp == inf
    assert back.events == [{"t": c.now, "kind": "transition", "from": "RUN", "to": "FAULT", "reason": "nan_input",
                            "terms": {"S": "inf", "latency": "nan", "v": "-inf"}, "person": None, "link": None, "detail": ""}]


# ----------------------------------------------------------------------
# pixels: frames streamed cycle by cycle


def test_a_pixels_recording_is_replayed_with_its_frames_decoded_cycle_by_cycle(tmp_path):
    import hashlib

    path = tmp_path / "pix.mcap"
    ls = load_scenario(_short(tmp_path, 1.0, "pixels"))
    rec = Recorder(path, ls)
    sent = []

    class Keep:          # what the recorder was given: each cycle's frames (camera, seq, stamp, pixels' hash)
        def cycle(self, res):
            sent.append([(f.camera, f.seq, f.stamp, hashlib.sha256(f.image.tobytes()).hexdigest()) for f in res.frames])
            rec.cycle(res)

        def event(self, ev):
            rec.event(ev)

    run_scenario(ls, recorder=Keep())
    rec.close()
    counts = _check_json_and_schemas(path)
    assert "/perception" not in counts and counts["/camera/left/image"] == counts["/camera/right/image"] == 16
    scanned = scan_recording(path)
    assert [c.n_frames for c in scanned.cycles] == [len(f) for f in sent] and sum(map(len, sent)) == 32
    assert all(c.frames == [] for c in scanned.cycles)           # the check decodes no image
    back = [[(f.camera, f.seq, f.stamp, hashlib.sha256(f.image.tobytes()).hexdigest()) for f in c.frames]
            for c in scanned.iter_cycles()]
    assert back == sent                                           # lossless, in their cycles
    assert all(c.frames == [] for c in scanned.cycles)            # and not kept once yielded
    from safetyd.recording import _in_file_order
    size = path.stat().st_size
    with open(path, "rb") as fh:                                  # read as a stream: the first message comes
        next(_in_file_order(fh))                                  # before the rest of the file is read
        assert size > 8e6 and fh.tell() < size / 4, (fh.tell(), size)
    ok, msg = regression_replay(path)
    assert ok and msg == "31 cycles reproduced exactly: decisions, tracks and events (short, seed 3, pixels)", msg
    k = next(i for i, f in enumerate(sent) if len(f) == 2)
    lost = rewrite(path, tmp_path / "lost.mcap", lambda t, d: None if t == "/camera/left/image" and d["cycle"] == k else d)
    assert _refused(lost) == f"cycle {k}: 1 camera frames, its /cycle message says 2"
    broken = rewrite(path, tmp_path / "broken.mcap", lambda t, d: dict(d, data="AAAA")
                     if t == "/camera/left/image" and d["cycle"] == k else d)
    assert _refused(broken) == f"cycle {k}: camera frame 1 of 2: ValueError: not a decodable PNG"


# ----------------------------------------------------------------------
# a URDF named by path


def test_a_urdf_named_by_path_is_fingerprinted(tmp_path):
    urdf = tmp_path / "arm.urdf"
    shutil.copy(ROOT / "safetyd" / "models" / "pa10.urdf", urdf)
    zones = tmp_path / "zones.yaml"
    zones.write_text((ROOT / "zones" / "lab.yaml").read_text().replace("model: pa10", f"model: {urdf}"))
    path = tmp_path / "u.mcap"
    _record(path, _short(tmp_path, 2.0, zones=zones))
    import hashlib
    assert _meta(path)["safetyd"]["urdf_sha256"] == hashlib.sha256(urdf.read_bytes()).hexdigest()
    ok, msg = regression_replay(path)
    assert ok and "note" not in msg, msg
    urdf.write_text(urdf.read_text() + "\n<!-- edited -->\n")
    ok, msg = regression_replay(path)
    now = hashlib.sha256(urdf.read_bytes()).hexdigest()
    assert ok and msg.endswith(f" (note: {urdf} is not the URDF recorded: sha256 {now[:12]}..., recorded "
                               f"{_meta(path)['safetyd']['urdf_sha256'][:12]}...)"), msg
    urdf.unlink()
    msg = _refused(path)           # bad input naming the recording (a zone file check that reads the URDF, where
    assert msg in (f"the attached zone file's robot.model {urdf} is not a file here (a relative path is "   # there
                   "taken from the working directory)",                                                       # is one,
                   f"attached zones.yaml:5:3: robot.model: cannot use arm model '{urdf}': [Errno 2] No such file "  # says
                   f"or directory: '{urdf}'"), msg                                                            # it first)


def test_the_built_in_models_urdf_is_fingerprinted_too(tmp_path, monkeypatch):
    """The built-in pa10.urdf changes with safetyd's version (the mark's balls became arm capsules in
    7864328): a recording made before such a change is replayed with a note, as a URDF path's is."""
    import hashlib

    import safetyd.recording as recording
    path = tmp_path / "b.mcap"
    _record(path, _short(tmp_path, 2.0))
    meta = _meta(path)["safetyd"]
    assert meta["urdf"] == "pa10"
    assert meta["urdf_sha256"] == hashlib.sha256((ROOT / "safetyd" / "models" / "pa10.urdf").read_bytes()).hexdigest()
    ok, msg = regression_replay(path)
    assert ok and "note" not in msg, msg
    monkeypatch.setattr(recording, "urdf_sha256", lambda model: "f" * 64)     # another version's pa10.urdf
    ok, msg = regression_replay(path)
    assert ok and msg.endswith(f" (note: pa10 is not the URDF recorded: sha256 ffffffffffff..., recorded "
                               f"{meta['urdf_sha256'][:12]}...)"), msg
