"""safetyd.service.http: metrics in an own registry, the status server on loopback."""

from __future__ import annotations

import json
import math
import re
import time
import urllib.error
import urllib.request

import pytest
from prometheus_client import REGISTRY, CollectorRegistry, generate_latest

from safetyd.service.http import ServiceMetrics, StatusServer, finite_or_none
from safetyd.types import CameraHealth, Event, State


def value(expo: str, name: str, labels: str = "") -> float:
    m = re.search(rf"^{re.escape(name)}{re.escape(labels)} (\S+)$", expo, re.M)
    assert m, f"{name}{labels} missing"
    return float(m.group(1))


def _observed() -> ServiceMetrics:
    m = ServiceMetrics(CollectorRegistry(), ["left", "right"])
    m.observe_cycle(state=State.SLOW, speed_scale=0.42, separation_m=1.25, protective_m=0.9, warning_m=1.9,
                    n_tracks=2, compute_s=0.004, latency_s=0.12)
    m.observe_cycle(state=State.SLOW, speed_scale=0.40, separation_m=1.20, protective_m=0.9, warning_m=1.9,
                    n_tracks=2, compute_s=0.030, latency_s=0.11)
    m.observe_event(Event(1.0, "transition", "RUN", "SLOW", "warning_distance"))
    m.observe_event(Event(2.0, "config", "SLOW", "SLOW", "config_reloaded"))
    m.observe_cameras({"left": CameraHealth("left", 1.9, 30, True), "right": CameraHealth("right", 1.9, 30, True, frozen=True)},
                      {"left": 1.9, "right": 1.4}, now=2.0)
    m.set_config("zones/lab.yaml", "ab" * 32)
    return m


def test_metrics_report_state_scale_separation_sp_cycle_time_cameras_and_events():
    expo = _observed().exposition().decode()
    assert value(expo, "safetyd_state", '{safetyd_state="SLOW"}') == 1.0
    assert value(expo, "safetyd_state", '{safetyd_state="RUN"}') == 0.0
    assert value(expo, "safetyd_speed_scale") == pytest.approx(0.40)
    assert value(expo, "safetyd_separation_meters") == pytest.approx(1.20)
    assert value(expo, "safetyd_protective_distance_meters") == pytest.approx(0.9)
    assert value(expo, "safetyd_cycle_seconds_count") == 2
    assert value(expo, "safetyd_cycle_seconds_sum") == pytest.approx(0.034)
    assert value(expo, "safetyd_cycle_seconds_bucket", '{le="0.005"}') == 1
    assert value(expo, "safetyd_cycle_seconds_bucket", '{le="0.033"}') == 2
    assert value(expo, "safetyd_pipeline_latency_seconds") == pytest.approx(0.11)
    assert value(expo, "safetyd_events_total") == 2
    assert value(expo, "safetyd_transitions_total", '{to="SLOW"}') == 1
    assert value(expo, "safetyd_camera_ready", '{camera="right"}') == 1
    assert value(expo, "safetyd_camera_healthy", '{camera="right"}') == 0        # frozen
    assert value(expo, "safetyd_camera_healthy", '{camera="left"}') == 1
    assert value(expo, "safetyd_camera_frame_age_seconds", '{camera="right"}') == pytest.approx(0.6)
    assert f'sha256="{"ab" * 32}"' in expo


def test_metrics_live_in_their_own_registry_not_the_global_one():
    _observed()
    assert b"safetyd_state" not in generate_latest(REGISTRY)
    ServiceMetrics(CollectorRegistry())          # a second instance does not clash


def test_nobody_in_view_is_plus_inf_in_metrics_and_null_in_json():
    m = ServiceMetrics(CollectorRegistry())
    m.observe_cycle(state=State.RUN, speed_scale=1.0, separation_m=math.inf, protective_m=0.8, warning_m=1.8,
                    n_tracks=0, compute_s=0.003, latency_s=0.1)
    assert "safetyd_separation_meters +Inf" in m.exposition().decode()
    assert finite_or_none(math.inf) is None and finite_or_none(1.5) == 1.5 and finite_or_none(None) is None


def _get(url: str) -> tuple[int, str, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            return r.status, r.headers["Content-Type"], r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.headers["Content-Type"], e.read()


def test_status_server_binds_loopback_on_an_os_chosen_port_and_answers():
    metrics = _observed()
    last = [time.monotonic()]
    srv = StatusServer("127.0.0.1", 0, metrics, lambda: {"state": "SLOW", "events_total": 2}, lambda: last[0])
    srv.start()
    try:
        host, port = srv.address
        assert host == "127.0.0.1" and port > 0
        code, ctype, body = _get(f"http://127.0.0.1:{port}/metrics")
        assert code == 200 and ctype.startswith("text/plain")
        assert value(body.decode(), "safetyd_events_total") == 2
        code, ctype, body = _get(f"http://127.0.0.1:{port}/status")
        assert code == 200 and ctype == "application/json"
        assert json.loads(body) == {"state": "SLOW", "events_total": 2}
        assert _get(f"http://127.0.0.1:{port}/healthz")[0] == 200
        last[0] = time.monotonic() - 5.0                      # the loop went silent
        code, _, body = _get(f"http://127.0.0.1:{port}/healthz")
        assert code == 503 and b"silent for 5." in body
        assert _get(f"http://127.0.0.1:{port}/nothing")[0] == 404
    finally:
        srv.close()


def test_a_port_in_use_is_an_oserror_at_construction():
    m = ServiceMetrics(CollectorRegistry())
    a = StatusServer("127.0.0.1", 0, m, dict, time.monotonic)
    try:
        with pytest.raises(OSError):
            StatusServer("127.0.0.1", a.address[1], m, dict, time.monotonic)
    finally:
        a.close()


def test_a_client_that_sends_nothing_is_dropped_after_the_handler_timeout(monkeypatch):
    import socket

    from safetyd.service import http as service_http

    monkeypatch.setattr(service_http._Handler, "timeout", 0.3)
    srv = StatusServer("127.0.0.1", 0, _observed(), lambda: {}, time.monotonic)
    srv.start()
    try:
        s = socket.create_connection(srv.address, timeout=5)
        t0 = time.monotonic()
        assert s.recv(100) == b""                             # closed by the server, not by us
        assert 0.2 < time.monotonic() - t0 < 3.0
        s.close()
        assert _get(f"http://127.0.0.1:{srv.address[1]}/healthz")[0] == 200     # and it still serves
    finally:
        srv.close()


def test_healthz_is_503_while_the_hardware_link_is_closed():
    """Review finding 3: /healthz said 200 while the daemon sat in FAULT with its link closed for good."""
    link = [None]
    srv = StatusServer("127.0.0.1", 0, _observed(), lambda: {}, time.monotonic, lambda: link[0])
    srv.start()
    try:
        url = f"http://127.0.0.1:{srv.address[1]}/healthz"
        assert _get(url)[0] == 200
        link[0] = "simulator link: TimeoutError: timed out"
        code, _, body = _get(url)
        assert code == 503 and body == b"hardware link closed: simulator link: TimeoutError: timed out\n"
    finally:
        srv.close()
