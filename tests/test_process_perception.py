"""Cameras on worker processes (safetyd/perception/processes.py): the same outputs as the serial loop."""

from __future__ import annotations

import tempfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from safetyd.perception.parallel import process_serial
from safetyd.perception.processes import SLOTS, ProcessPerception
from safetyd.types import CameraHealth, Frame, PerceptionOutput
from test_parallel_perception import _Clock, _pipelines, _Playback, assert_same_as_serial, recorded  # noqa: F401


def test_outputs_and_models_are_identical_to_the_serial_run(recorded):  # noqa: F811
    def held(pool, pipelines):
        assert len(pool._procs) == 1 and pool._local == ["left"]      # two lanes: this process and one worker
        return pool.fetch()
    assert_same_as_serial(recorded, ProcessPerception(2), held)


class _Stub:
    """A stand-in pipeline: checks that the frame it is given, and the one it
    kept from the call before, still hold what they held when sent (no slot
    overwritten while in use); can fail on one seq."""

    def __init__(self, name: str, fail_seq: int | None = None):
        self.name, self.fail_seq, self.seen = name, fail_seq, []
        self.camera = SimpleNamespace(width=5, height=4)
        self._prev: tuple[int, np.ndarray] | None = None

    def process(self, frame: Frame, links) -> PerceptionOutput:
        if frame.seq == self.fail_seq:
            raise RuntimeError(f"{self.name} failed at {frame.seq}")
        assert np.all(frame.image == _value(self.name, frame.seq)), "frame overwritten before use"
        if self._prev is not None:
            seq, img = self._prev
            assert np.all(img == _value(self.name, seq)), "previous frame overwritten"
        self._prev = (frame.seq, frame.image)
        self.seen.append(frame.seq)
        return PerceptionOutput(CameraHealth(self.name, frame.stamp, frame.seq, True, False, False, False), ())


def _value(cam: str, seq: int) -> int:
    return (seq * 7 + ord(cam[0])) % 256


def _frame(cam: str, seq: int) -> Frame:
    return Frame(cam, seq, seq / 15.0, np.full((4, 5, 3), _value(cam, seq), np.uint8))


def test_frames_in_order_per_camera_across_slot_rounds_outputs_in_frame_order():
    pipes = {"a": _Stub("a"), "b": _Stub("b"), "c": _Stub("c")}
    ref = {k: _Stub(k) for k in pipes}
    pool = ProcessPerception(3)
    try:
        for cycle in range(4):
            s = 10 * cycle
            # camera b gets more frames in one cycle than it has slots: they go in several rounds
            frames = [_frame("b", s + 1), _frame("a", s + 1), _frame("x", s + 1), _frame("b", s + 2),
                      _frame("c", s + 1), _frame("b", s + 3), _frame("a", s + 2), _frame("b", s + 4)]
            assert sum(f.camera == "b" for f in frames) > SLOTS
            out = pool.process(pipes, frames, ())
            assert out == process_serial(ref, frames, ())
            assert [(o.health.camera, o.health.seq) for o in out] == \
                [(f.camera, f.seq) for f in frames if f.camera != "x"]
        held = pool.fetch()
    finally:
        pool.close()
    assert held["b"].seen == ref["b"].seen == [10 * c + k for c in range(4) for k in (1, 2, 3, 4)]
    assert held["a"].seen == ref["a"].seen and held["c"].seen == ref["c"].seen


def test_an_exception_is_raised_after_every_camera_answered_the_first_in_frame_order():
    pipes = {"a": _Stub("a"), "b": _Stub("b", fail_seq=1), "c": _Stub("c", fail_seq=2)}
    frames = [_frame("a", 1), _frame("b", 1), _frame("c", 1), _frame("c", 2), _frame("a", 2)]
    pool = ProcessPerception(3)
    try:
        with pytest.raises(RuntimeError, match="b failed at 1"):
            pool.process(pipes, frames, ())
        held = pool.fetch()
    finally:
        pool.close()
    assert held["a"].seen == [1, 2] and held["c"].seen == [1]        # a ran in this process, c in a worker


def test_a_frame_of_the_wrong_size_gets_the_pipelines_own_error(recorded):  # noqa: F811
    zones, cycles = recorded
    pool = ProcessPerception(2)
    try:
        frames, _ = cycles[0]
        bad = [f if f.camera == "left" else Frame(f.camera, f.seq, f.stamp, f.image[:240]) for f in frames]
        with pytest.raises(ValueError, match="camera right: expected a 640x480 BGR uint8 image"):
            pool.process(_pipelines(zones), bad, ())
    finally:
        pool.close()


def test_a_worker_that_died_is_an_error_and_the_pool_stays_failed_until_new_pipelines():
    pipes = {"a": _Stub("a"), "b": _Stub("b")}
    pool = ProcessPerception(2)
    try:
        pool.process(pipes, [_frame("a", 1), _frame("b", 1)], ())
        pool._procs[0].kill()
        pool._procs[0].join(timeout=5.0)
        with pytest.raises(RuntimeError, match="perception worker 0"):
            pool.process(pipes, [_frame("a", 2), _frame("b", 2)], ())
        assert pool._procs == [] and pool._shm == {}
        with pytest.raises(RuntimeError, match="failed earlier .*worker 0"):     # not resumed from a stale copy
            pool.process(pipes, [_frame("a", 3), _frame("b", 3)], ())
        fresh = {"a": _Stub("a"), "b": _Stub("b")}                              # a new configuration
        out = pool.process(fresh, [_frame("a", 4), _frame("b", 4)], ())
        assert [o.health.seq for o in out] == [4, 4]
    finally:
        pool.close()


class _Slow(_Stub):
    def process(self, frame, links):
        if frame.seq == 2:
            import time
            time.sleep(3.0)
        return super().process(frame, links)


def test_a_worker_that_does_not_answer_in_time_is_an_error_and_its_late_answer_is_never_used():
    pipes = {"a": _Stub("a"), "b": _Slow("b")}
    pool = ProcessPerception(2, timeout_s=0.5)
    try:
        pool.process(pipes, [_frame("a", 1), _frame("b", 1)], ())
        with pytest.raises(RuntimeError, match="worker 0 did not answer within 0.5 s"):
            pool.process(pipes, [_frame("a", 2), _frame("b", 2)], ())
        assert pool._procs == []                                              # stopped at once
        with pytest.raises(RuntimeError, match="failed earlier"):
            pool.process(pipes, [_frame("a", 3), _frame("b", 3)], ())
    finally:
        pool.close()


def test_daemon_with_perception_processes_decides_bit_for_bit_as_the_serial_daemon(recorded):  # noqa: F811
    from safetyd.daemon import Daemon
    from safetyd.eventlog import EventLog
    zones, cycles = recorded
    runs = []
    for workers, processes in ((1, False), (2, True)):
        hw = _Playback(cycles)
        with tempfile.TemporaryDirectory() as tmp, EventLog(Path(tmp) / "events.jsonl") as log:
            d = Daemon(zones, hw, _Clock(hw), log, perception_workers=workers, perception_processes=processes)
            out = []
            try:
                for k in range(len(cycles)):
                    hw.k = k
                    r = d.step()
                    out.append((r.state, r.reason, r.command, r.separation_m, r.protective_distance_m, r.latency_s,
                                tuple((t.id, tuple(t.xy), t.z_d) for t in r.tracks), r.outputs))
            finally:
                d._perception_pool.close()
            runs.append(out)
    assert runs[0] == runs[1]
    assert any(r[6] for r in runs[0])


class _Interrupted(_Stub):
    def process(self, frame, links):
        if frame.seq == 2:
            raise KeyboardInterrupt
        return super().process(frame, links)


def test_an_interrupted_cycle_leaves_no_answer_to_be_read_as_the_next_ones():
    pipes = {"a": _Interrupted("a"), "b": _Stub("b")}        # a in this process, b in the worker
    pool = ProcessPerception(2)
    try:
        pool.process(pipes, [_frame("a", 1), _frame("b", 1)], ())
        with pytest.raises(KeyboardInterrupt):
            pool.process(pipes, [_frame("a", 2), _frame("b", 2)], ())
        with pytest.raises(RuntimeError, match="failed earlier .*interrupted"):
            pool.process(pipes, [_frame("a", 3), _frame("b", 3)], ())
    finally:
        pool.close()


def test_new_pipelines_go_to_the_running_workers_without_a_restart():
    pool = ProcessPerception(2)
    try:
        first = {"a": _Stub("a"), "b": _Stub("b")}
        pool.prepare(first)                                   # started before the first cycle
        pid = pool._procs[0].pid
        pool.process(first, [_frame("a", 1), _frame("b", 1)], ())
        second = {"a": _Stub("a"), "c": _Stub("c")}          # a reload: other cameras, new pipelines
        out = pool.process(second, [_frame("a", 2), _frame("c", 2), _frame("b", 2)], ())
        assert [(o.health.camera, o.health.seq) for o in out] == [("a", 2), ("c", 2)]
        assert pool._procs[0].pid == pid and set(pool._shm) == {"c"}
        held = pool.fetch()
        assert set(held) == {"a", "c"} and held["c"].seen == [2] and held["a"].seen == [2]
    finally:
        pool.close()


def test_workers_survive_a_sighup_or_sigint_sent_to_the_whole_process_group():
    import os
    import signal
    import time
    pipes = {"a": _Stub("a"), "b": _Stub("b")}
    pool = ProcessPerception(2)
    try:
        pool.process(pipes, [_frame("a", 1), _frame("b", 1)], ())
        for sig in (signal.SIGHUP, signal.SIGINT):             # the daemon's signals (reload, stop)
            os.kill(pool._procs[0].pid, sig)
        time.sleep(0.5)
        assert pool._procs[0].is_alive()
        out = pool.process(pipes, [_frame("a", 2), _frame("b", 2)], ())
        assert [o.health.seq for o in out] == [2, 2]
    finally:
        pool.close()


def test_a_pool_that_cannot_start_fails_and_stays_failed(monkeypatch):
    from multiprocessing import shared_memory

    def no_memory(*a, **k):
        raise OSError(28, "No space left on device")
    pipes = {"a": _Stub("a"), "b": _Stub("b")}
    pool = ProcessPerception(2)
    try:
        monkeypatch.setattr(shared_memory, "SharedMemory", no_memory)
        with pytest.raises(RuntimeError, match="starting the perception workers: OSError"):
            pool.process(pipes, [_frame("a", 1), _frame("b", 1)], ())
        monkeypatch.undo()
        assert pool._procs == []
        with pytest.raises(RuntimeError, match="failed earlier"):
            pool.process(pipes, [_frame("a", 2), _frame("b", 2)], ())
    finally:
        pool.close()
