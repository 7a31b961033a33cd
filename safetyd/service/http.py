"""Metrics (Prometheus text format) and a JSON status document over HTTP on loopback.

    GET /metrics   prometheus-client exposition of ``ServiceMetrics.registry``
    GET /status    the latest ``status_document`` as JSON
    GET /healthz   "ok" while the control loop has cycled within 1 s and the hardware link is up, else 503

The registry is passed in (never the process-global one), so tests and a
second daemon in the same process do not share counters.  The loop thread
updates the metrics and publishes one immutable status snapshot per cycle;
the HTTP threads only read.
"""

from __future__ import annotations

import json
import math
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Callable

from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, Counter, Gauge, Histogram, Info, generate_latest
from prometheus_client import Enum as PromEnum

from safetyd.types import CameraHealth, Event, State

STATE_NAMES = [s.name for s in State]
CYCLE_BUCKETS_S = (0.001, 0.002, 0.005, 0.01, 0.02, 0.033, 0.05, 0.1, 0.2, 0.5)
LATENCY_BUCKETS_S = (0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.5, 1.0)


def finite_or_none(x: float | None) -> float | None:
    """JSON has no Infinity/NaN: 'nobody in view' (inf) becomes null."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


class ServiceMetrics:
    """The daemon's Prometheus metrics, registered in ``registry``."""

    def __init__(self, registry: CollectorRegistry, camera_names: tuple[str, ...] | list[str] = ()):
        self.registry = registry
        r = registry
        self.state = PromEnum("safetyd_state", "Supervisor state", states=STATE_NAMES, registry=r)
        self.speed_scale = Gauge("safetyd_speed_scale", "Commanded speed scale, 0..1", registry=r)
        self.separation = Gauge("safetyd_separation_meters",
                                "Nearest separation between a tracked person and an arm link (+Inf: nobody)", registry=r)
        self.protective = Gauge("safetyd_protective_distance_meters", "Protective separation distance S_p", registry=r)
        self.warning = Gauge("safetyd_warning_distance_meters", "Warning distance", registry=r)
        self.tracks = Gauge("safetyd_tracks", "People tracked", registry=r)
        self.cycle = Histogram("safetyd_cycle_seconds", "Compute time of one supervisor cycle",
                               buckets=CYCLE_BUCKETS_S, registry=r)
        self.cycles = Counter("safetyd_cycles", "Supervisor cycles run", registry=r)
        self.overruns = Counter("safetyd_cycle_overruns", "Cycles that started more than one period late", registry=r)
        self.latency = Gauge("safetyd_pipeline_latency_seconds",
                             "Age of the oldest camera's newest frame at decision time (added to T_r)", registry=r)
        self.latency_hist = Histogram("safetyd_pipeline_latency_hist_seconds", "Pipeline latency distribution",
                                      buckets=LATENCY_BUCKETS_S, registry=r)
        self.events = Counter("safetyd_events", "Events appended to the event log", registry=r)
        self.transitions = Counter("safetyd_transitions", "State transitions by target state", ["to"], registry=r)
        self.camera_ready = Gauge("safetyd_camera_ready", "1 when the camera's background model is ready", ["camera"],
                                  registry=r)
        self.camera_healthy = Gauge("safetyd_camera_healthy",
                                    "1 when the camera is ready, not frozen, not dark and not rebuilding", ["camera"],
                                    registry=r)
        self.camera_age = Gauge("safetyd_camera_frame_age_seconds", "Age of the newest output of each camera", ["camera"],
                                registry=r)
        self.reloads = Counter("safetyd_config_reloads", "Zone file reloads", ["result"], registry=r)
        self.config = Info("safetyd_config", "The zone file in effect", registry=r)
        self.watchdog_pings = Counter("safetyd_watchdog_pings", "WATCHDOG=1 notifications sent", registry=r)
        self.notify_errors = Counter("safetyd_notify_errors", "Notifications that failed", registry=r)
        self.send_errors = Counter("safetyd_hardware_send_errors",
                                   "Commands that could not be delivered to the hardware (its dead-man holds the arm)",
                                   registry=r)
        for cam in camera_names:
            self.camera_ready.labels(cam).set(0)
            self.camera_healthy.labels(cam).set(0)
        for result in ("applied", "refused"):
            self.reloads.labels(result)

    def observe_cycle(self, *, state: State, speed_scale: float, separation_m: float, protective_m: float,
                      warning_m: float, n_tracks: int, compute_s: float, latency_s: float) -> None:
        self.state.state(state.name)
        self.speed_scale.set(speed_scale)
        self.separation.set(separation_m)
        self.protective.set(protective_m)
        self.warning.set(warning_m)
        self.tracks.set(n_tracks)
        self.cycle.observe(compute_s)
        self.cycles.inc()
        self.latency.set(latency_s)
        self.latency_hist.observe(latency_s)

    def observe_event(self, ev: Event) -> None:
        self.events.inc()
        if ev.kind == "transition":
            self.transitions.labels(ev.to_state).inc()

    def observe_cameras(self, health: dict[str, CameraHealth | None], last_stamp: dict[str, float | None],
                        now: float) -> None:
        for cam, h in health.items():
            ready = bool(h is not None and h.ready)
            self.camera_ready.labels(cam).set(1 if ready else 0)
            ok = ready and not (h.frozen or h.dark or h.rebuilding)
            self.camera_healthy.labels(cam).set(1 if ok else 0)
            s = last_stamp.get(cam)
            self.camera_age.labels(cam).set(max(0.0, now - s) if s is not None else math.inf)

    def set_config(self, path: str, sha256: str) -> None:
        self.config.info({"path": path, "sha256": sha256})

    def exposition(self) -> bytes:
        return generate_latest(self.registry)


class _Handler(BaseHTTPRequestHandler):
    server: "StatusServer._Server"
    protocol_version = "HTTP/1.0"
    timeout = 5.0          # a client that connects and sends nothing does not keep its thread for ever

    def do_GET(self):  # noqa: N802 (http.server's name)
        srv = self.server.owner
        path = self.path.split("?", 1)[0]
        if path == "/metrics":
            self._reply(200, CONTENT_TYPE_LATEST, srv.metrics.exposition())
        elif path == "/status":
            doc = srv.status_fn()
            body = json.dumps(doc, indent=None, separators=(",", ":"), allow_nan=False).encode()
            self._reply(200, "application/json", body)
        elif path == "/healthz":
            age = time.monotonic() - srv.last_cycle_monotonic()
            link = srv.hardware_link_error()
            if link is not None:
                self._reply(503, "text/plain; charset=utf-8", f"hardware link closed: {link}\n".encode())
            elif age < 1.0:
                self._reply(200, "text/plain; charset=utf-8", b"ok\n")
            else:
                self._reply(503, "text/plain; charset=utf-8", f"control loop silent for {age:.1f} s\n".encode())
        else:
            self._reply(404, "text/plain; charset=utf-8", b"not found: try /metrics, /status, /healthz\n")

    def _reply(self, code: int, ctype: str, body: bytes) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, format, *args):  # no access log on the journal
        pass


class StatusServer:
    """HTTP server for /metrics and /status on (bind, port); port 0 lets the OS choose.

    status_fn: returns the current status document (a JSON-able dict).
    last_cycle_monotonic: returns time.monotonic() of the last completed cycle.
    hardware_link_error: returns why the hardware link is closed, or None while it is up.
    Raises OSError from the constructor when the address cannot be bound.
    """

    class _Server(ThreadingHTTPServer):
        daemon_threads = True
        allow_reuse_address = True
        owner: "StatusServer"

    def __init__(self, bind: str, port: int, metrics: ServiceMetrics, status_fn: Callable[[], dict],
                 last_cycle_monotonic: Callable[[], float],
                 hardware_link_error: Callable[[], str | None] = lambda: None):
        self.metrics = metrics
        self.status_fn = status_fn
        self.last_cycle_monotonic = last_cycle_monotonic
        self.hardware_link_error = hardware_link_error
        self._httpd = self._Server((bind, port), _Handler)
        self._httpd.owner = self
        self._thread: threading.Thread | None = None

    @property
    def address(self) -> tuple[str, int]:
        host, port = self._httpd.server_address[:2]
        return str(host), int(port)

    def start(self) -> None:
        self._thread = threading.Thread(target=self._httpd.serve_forever, kwargs={"poll_interval": 0.2},
                                        name="safetyd-http", daemon=True)
        self._thread.start()

    def close(self) -> None:
        if self._thread is not None:          # shutdown() waits for serve_forever: only when it runs
            self._httpd.shutdown()
            self._thread.join(2.0)
            self._thread = None
        self._httpd.server_close()
