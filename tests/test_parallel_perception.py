"""Cameras in parallel (safetyd/perception/parallel.py): the same outputs as the serial loop."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest

from safetyd.camera import FisheyeCamera
from safetyd.config import load_zones
from safetyd.perception import CameraPerception
from safetyd.perception.parallel import ParallelPerception, process_serial
from safetyd.types import Command, CommandMode, Frame, PerceptionOutput

ROOT = Path(__file__).resolve().parents[1]
N_FRAMES = 64            # the initial model is ready after 46 frames


@pytest.fixture(scope="module")
def recorded():
    """64 frames of the lab's two cameras, two people walking, the arm sweeping."""
    from sim.spec import HumanSpec, WorldSpec
    from sim.world import World
    zones = load_zones(str(ROOT / "zones" / "lab.yaml"))
    humans = (HumanSpec("h1", rgb=(180, 40, 40), path=((0.0, 2.5, -2.5), (5.0, 2.5, 2.0))),
              HumanSpec("h2", rgb=(40, 70, 190), path=((0.0, -2.0, 2.5), (5.0, -1.2, -2.0))))
    world = World(WorldSpec(zones=zones, humans=humans, arm_task="sweep", seed=5, frame_rate_hz=15.0))
    cycles = []
    try:
        world.enable_frames(True)
        for k in range(1, N_FRAMES + 1):
            world.apply(Command(world.t, CommandMode.MOVE, 1.0))
            world.step_to(k / 15.0)
            frames = [c.frame for c in world.take_captures()]
            cycles.append((frames, world.joint_state()))
    finally:
        world.close()
    return zones, cycles


def _pipelines(zones):
    return {c.name: CameraPerception(FisheyeCamera.from_config(c), zones.perception) for c in zones.cameras}


def assert_same_as_serial(recorded, pool, held=None) -> None:
    """Run the recorded cycles through ``pool`` and through the serial loop: the same outputs every
    cycle, and the same models at the end (``held(pool, pipelines)``: the pipelines' state as the pool
    holds it; default the pipelines passed in)."""
    from safetyd.arm_model import ArmModel
    zones, cycles = recorded
    arm = ArmModel.load(zones.robot.model)
    serial, parallel = _pipelines(zones), _pipelines(zones)
    n_blobs = 0
    try:
        for frames, joints in cycles:
            links = tuple(arm.link_states(joints.positions, joints.velocities))
            a = process_serial(serial, frames, links)
            b = pool.process(parallel, frames, links)
            # as text (repr is exact for floats): an unknown Blob.half_width (NaN) that crossed a process
            # boundary is a new NaN object, and NaN == NaN is false
            assert repr(a) == repr(b)
            n_blobs += sum(len(o.blobs) for o in a)
        if held is not None:
            parallel = held(pool, parallel)
    finally:
        pool.close()
    assert n_blobs > 20                                   # people were seen: the comparison is not of empty lists
    for name in serial:
        assert serial[name].ready and parallel[name].ready
        assert np.array_equal(serial[name].model.mu, parallel[name].model.mu)
        assert np.array_equal(serial[name].model.mad, parallel[name].model.mad)
        assert np.array_equal(serial[name].last_foreground, parallel[name].last_foreground)


def test_parallel_outputs_and_models_are_identical_to_the_serial_run(recorded):
    assert_same_as_serial(recorded, ParallelPerception(2))


class _Recorder:
    """A stand-in pipeline that records the frames it sees and can fail on one seq."""

    def __init__(self, name: str, fail_seq: int | None = None):
        self.name, self.fail_seq, self.seen = name, fail_seq, []

    def process(self, frame: Frame, links) -> PerceptionOutput:
        from safetyd.types import CameraHealth
        if frame.seq == self.fail_seq:
            raise RuntimeError(f"{self.name} failed at {frame.seq}")
        self.seen.append(frame.seq)
        return PerceptionOutput(CameraHealth(self.name, frame.stamp, frame.seq, True, False, False, False), ())


def _frame(cam: str, seq: int) -> Frame:
    return Frame(cam, seq, seq / 15.0, np.zeros((2, 2, 3), np.uint8))


def test_frames_of_one_camera_in_their_order_outputs_in_frame_order_unknown_cameras_skipped():
    pipes = {"a": _Recorder("a"), "b": _Recorder("b"), "c": _Recorder("c")}
    frames = [_frame("b", 1), _frame("a", 1), _frame("x", 1), _frame("b", 2), _frame("c", 1), _frame("a", 2)]
    pool = ParallelPerception(3)
    try:
        out = pool.process(pipes, frames, ())
    finally:
        pool.close()
    assert [(o.health.camera, o.health.seq) for o in out] == [("b", 1), ("a", 1), ("b", 2), ("c", 1), ("a", 2)]
    assert pipes["a"].seen == [1, 2] and pipes["b"].seen == [1, 2] and pipes["c"].seen == [1]
    ref = {k: _Recorder(k) for k in pipes}
    assert [(o.health.camera, o.health.seq) for o in process_serial(ref, frames, ())] == \
        [(o.health.camera, o.health.seq) for o in out]


def test_an_exception_in_one_camera_is_raised_after_every_camera_finished():
    pipes = {"a": _Recorder("a"), "b": _Recorder("b", fail_seq=1), "c": _Recorder("c", fail_seq=2)}
    frames = [_frame("a", 1), _frame("b", 1), _frame("c", 1), _frame("c", 2), _frame("a", 2)]
    pool = ParallelPerception(2)
    try:
        with pytest.raises(RuntimeError, match="b failed at 1"):     # the first failure in frame order
            pool.process(pipes, frames, ())
    finally:
        pool.close()
    assert pipes["a"].seen == [1, 2] and pipes["c"].seen == [1]


def test_one_worker_or_one_camera_runs_in_the_callers_thread():
    import threading
    seen = []

    class Where(_Recorder):
        def process(self, frame, links):
            seen.append(threading.current_thread() is threading.main_thread())
            return super().process(frame, links)

    for workers, pipes in ((1, {"a": Where("a"), "b": Where("b")}), (4, {"a": Where("a")})):
        pool = ParallelPerception(workers)
        pool.process(pipes, [_frame(k, 1) for k in pipes], ())
        assert pool._pool is None
    assert seen and all(seen)


class _Playback:
    def __init__(self, cycles):
        self.cycles, self.k = cycles, 0
        self.camera_names = ("left", "right")

    def read_frames(self):
        return self.cycles[self.k][0]

    def read_joints(self):
        return self.cycles[self.k][1]

    def send(self, command):
        pass


class _Clock:
    def __init__(self, hw):
        self.hw = hw

    def now(self):
        return self.hw.cycles[self.hw.k][1].stamp


def test_daemon_with_perception_workers_decides_bit_for_bit_as_the_serial_daemon(recorded):
    from safetyd.daemon import Daemon
    from safetyd.eventlog import EventLog
    zones, cycles = recorded
    runs = []
    for workers in (1, 2):
        hw = _Playback(cycles)
        with tempfile.TemporaryDirectory() as tmp, EventLog(Path(tmp) / "events.jsonl") as log:
            d = Daemon(zones, hw, _Clock(hw), log, perception_workers=workers)
            out = []
            for k in range(len(cycles)):
                hw.k = k
                r = d.step()
                out.append((r.state, r.reason, r.command, r.separation_m, r.protective_distance_m, r.latency_s,
                            tuple((t.id, tuple(t.xy), t.z_d) for t in r.tracks), r.outputs))
            runs.append(out)
    assert runs[0] == runs[1]
    assert any(r[6] for r in runs[0])                     # tracks were formed
