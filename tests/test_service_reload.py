"""Reloads that change what the daemon runs: cameras the file no longer names, perception workers
that fail to start (``safetyd run``'s reload path, on a real Daemon)."""

from __future__ import annotations

from pathlib import Path

from safetyd.scenario import load_scenario

DATA = Path(__file__).resolve().parent / "data"


class _ListLog:
    def __init__(self):
        self.events = []

    def write_all(self, events):
        self.events.extend(events)


def _daemon(**kw):
    from safetyd.daemon import Daemon
    from sim.hardware import SimHardware
    from sim.replay import SimClock, world_spec
    from sim.world import World

    ls = load_scenario(DATA / "short.yaml")
    world = World(world_spec(ls))
    clock, log = SimClock(), _ListLog()
    d = Daemon(ls.zones, SimHardware(world, detections=True), clock, log, use_detections=True, **kw)
    return d, world, clock, log


def _advance(d, world, clock, k):
    clock.t = k / 30
    world.step_to(clock.t)
    return d.step()


def test_outputs_of_a_camera_the_configuration_no_longer_names_are_dropped():
    """Review finding 5: after a reload renamed a camera, the hardware's outputs for the old name still
    entered camera_health (and /status listed the old camera as ready)."""
    d, world, clock, log = _daemon()
    try:
        cams = d.cfg.cameras
        served = {c.name for c in cams}
        for k in range(10):
            _advance(d, world, clock, k)
        assert set(d.camera_health) == served
        renamed = [cams[0].model_copy(update={"name": cams[0].name + "2"}), *cams[1:]]
        d.request_reload(d.cfg.model_copy(update={"cameras": renamed}))
        for k in range(10, 25):
            _advance(d, world, clock, k)
        assert set(d.camera_health) == {c.name for c in renamed}
        assert d.camera_health[cams[0].name + "2"] is None          # it never delivers
    finally:
        d.close()
        world.close()


def test_a_reload_whose_perception_workers_cannot_start_leaves_the_running_configuration():
    """Review finding 7: the new stages were swapped in before the perception workers started; when
    they failed, the reload was reported as not applied while the new configuration ran.  Now the
    workers start before the swap: the old configuration stays, and, the pool's workers being in
    doubt, the cycle latches a FAULT (arm held)."""
    from safetyd.types import CommandMode, Reason, State

    d, world, clock, log = _daemon()
    try:
        for k in range(10):
            _advance(d, world, clock, k)
        old_cfg, old_perception = d.cfg, d.perception
        cams = d.cfg.cameras
        renamed = [cams[0].model_copy(update={"name": cams[0].name + "2"}), *cams[1:]]

        def cannot_start(pipelines):
            raise RuntimeError("starting the perception workers: no shared memory left")

        d._perception_pool.prepare = cannot_start
        d.request_reload(d.cfg.model_copy(update={"cameras": renamed}))
        res = _advance(d, world, clock, 10)
        assert d.cfg is old_cfg and d.perception is old_perception
        assert set(d.camera_health) == {c.name for c in cams}
        config = [e for e in res.events if e.kind == "config"]
        assert [(e.reason, e.detail) for e in config] == [
            (Reason.INTERNAL_ERROR.value, "reload failed: starting the perception workers: no shared memory left")]
        assert res.state == State.FAULT and res.command.mode == CommandMode.HOLD
        fault = next(e for e in res.events if e.kind == "fault")
        assert ("perception workers: RuntimeError: starting the perception workers: no shared memory left"
                in fault.detail)
    finally:
        d.close()
        world.close()
