"""``safetyd run --config ZONES [--sim SCENARIO] [--fidelity F]``: the daemon in the foreground.

The one place that wires the service: zone file -> simulator child process
and its socket -> RemoteHardware (hardware + clock) -> Daemon -> Runner,
with the event log, the systemd notifier and the HTTP endpoints around it.
Without ``--sim`` there is no hardware driver in this build: refused, exit 2.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path


def add_parser(sub):
    p = sub.add_parser("run", help="the daemon in the foreground (systemd Type=notify); SIGHUP reloads, "
                                   "SIGTERM stops the arm and exits 0",
                       description="Run the safety supervisor in real time.  Under systemd (Type=notify) it "
                                   "reports READY, STATUS, WATCHDOG, RELOADING and STOPPING over $NOTIFY_SOCKET.  "
                                   "SIGHUP reloads the zone file; SIGTERM/SIGINT bring the arm to a protective "
                                   "stop, flush the event log and exit 0.  See docs/service.md.")
    p.add_argument("--config", required=True, metavar="ZONES", help="zone file (zones/*.yaml)")
    p.add_argument("--sim", metavar="SCENARIO", help="drive the simulator (python -m sim.server) with this scenario")
    p.add_argument("--fidelity", choices=("detections", "pixels"), help="simulator fidelity (default: the scenario's)")
    p.add_argument("--event-log", metavar="PATH",
                   help="event log (default: service.event_log, relative to $STATE_DIRECTORY or the working directory)")
    p.add_argument("--perception-processes", type=int, default=1, metavar="N",
                   help="process the cameras in N lanes: this process and N - 1 worker processes "
                        "(same decisions as 1, the default; docs/performance.md)")
    p.add_argument("--sim-socket", metavar="PATH",
                   help="Unix socket of the simulator (default: a new directory under $RUNTIME_DIRECTORY or /tmp); "
                        "its status file is PATH.status.json")
    return p


def event_log_path(configured: str, override: str | None, environ=os.environ) -> Path:
    """--event-log, else service.event_log; a relative path is taken under
    $STATE_DIRECTORY (systemd's StateDirectory=) or the working directory."""
    p = Path(override or configured)
    if not p.is_absolute() and not override and environ.get("STATE_DIRECTORY"):
        p = Path(environ["STATE_DIRECTORY"].split(":")[0]) / p
    return p


SUN_PATH_MAX = 107            # bytes in a Unix socket's path (sockaddr_un.sun_path, less the NUL)


def event_log_problem(path: Path) -> str | None:
    """Why the event log cannot be written at ``path`` (one line), or None.  Opening it for appending
    creates it when missing, as the event log would."""
    if not path.parent.is_dir():
        return f"no directory {path.parent} for the event log {path}"
    if path.is_dir():
        return f"the event log {path} is a directory"
    try:
        with open(path, "ab"):
            pass
    except OSError as e:
        return f"cannot write the event log {path}: {e.strerror or e}"
    return None


def sim_socket_problem(path: str) -> str | None:
    """Why the simulator cannot listen at ``path`` (one line), or None."""
    parent = Path(path).parent
    if not parent.is_dir():
        return f"no directory {parent} for the simulator socket {path}"
    if Path(path).is_dir():
        return f"the simulator socket {path} is a directory"
    if len(os.fsencode(path)) > SUN_PATH_MAX:
        return f"the simulator socket path {path} is longer than {SUN_PATH_MAX} bytes"
    return None


def run(args) -> int:
    from prometheus_client import CollectorRegistry

    from safetyd.config import load_zones_with_hash
    from safetyd.errors import HardwareError
    from safetyd.service.notify import Notifier, NotifyError
    from safetyd.service.runner import LineLog, Runner, SignalFlags, HangTestHook

    try:
        hooks = HangTestHook.from_environ()
    except ValueError as e:
        print(f"safetyd: run: {e}", file=sys.stderr)
        return 2
    signals = SignalFlags().install(hooks)      # first: a SIGTERM while starting is honoured at the first cycle
    zones = load_zones_with_hash(args.config)   # ConfigError -> file:line:col lines, exit 2 (safetyd.cli)
    cfg = zones.config
    if not args.sim:
        print("safetyd: run: no hardware driver in this build; use --sim SCENARIO to drive the simulator",
              file=sys.stderr)
        return 2
    from safetyd.scenario import load_scenario
    scenario = load_scenario(args.sim, zones_override=args.config)     # validated before anything starts
    log = LineLog()
    fidelity = args.fidelity or scenario.scenario.fidelity
    try:
        notifier = Notifier.from_environ()
    except NotifyError as e:
        print(f"safetyd: run: {e.cause}", file=sys.stderr)
        return 2
    ev_path = event_log_path(cfg.service.event_log, args.event_log)
    # bad paths are bad input: one line and exit 2, before the simulator starts
    problem = event_log_problem(ev_path) or (sim_socket_problem(args.sim_socket) if args.sim_socket else None)
    if problem:
        print(f"safetyd: run: {problem}", file=sys.stderr)
        return 2

    from safetyd.daemon import Daemon
    from safetyd.eventlog import EventLog
    from safetyd.remote_hardware import RemoteHardware, SimProcess
    from safetyd.service.http import ServiceMetrics, StatusServer

    tmpdir = None
    if args.sim_socket:
        sock_path = args.sim_socket
    else:
        base = os.environ.get("RUNTIME_DIRECTORY", "").split(":")[0] or None
        tmpdir = tempfile.mkdtemp(prefix="safetyd-sim-", dir=base)
        sock_path = os.path.join(tmpdir, "sim.sock")
    sim = SimProcess(args.sim, sock_path, fidelity=fidelity, zones=args.config, dead_man_s=cfg.service.dead_man_s)
    log.info(f"simulator pid {sim.pid}: scenario {args.sim}, fidelity {fidelity}, socket {sock_path}, "
             f"status {sim.status_path}")
    server = None
    event_log = None
    daemon = None
    try:
        try:
            hw = RemoteHardware(sock_path, is_alive=sim.alive)
        except HardwareError as e:
            log.error(f"{e}")
            return 1
        event_log = EventLog(ev_path)
        log.info(f"event log {ev_path}")
        lanes = max(1, int(args.perception_processes))
        daemon = Daemon(cfg, hw, hw.clock, event_log, use_detections=(fidelity == "detections"),
                        perception_workers=lanes, perception_processes=lanes > 1)
        metrics = ServiceMetrics(CollectorRegistry(), [c.name for c in cfg.cameras])
        runner = Runner(daemon, hw, zones, event_log=event_log, notifier=notifier, metrics=metrics, log=log,
                        signals=signals, hooks=hooks, child=sim)
        try:
            server = StatusServer(cfg.service.bind, cfg.service.port, metrics, runner.status_document,
                                  runner.last_cycle_monotonic, runner.hardware_link_error)
        except OSError as e:
            why = f"cannot listen on {cfg.service.bind}:{cfg.service.port}: {e.strerror or e}"
            log.error(why)
            daemon.shutdown(detail=why)             # the log's one line of this run says why it ended
            return 1
        server.start()
        runner.http_address = server.address
        host, port = server.address
        log.info(f"http: listening on {host}:{port} (/metrics, /status, /healthz)")
        return runner.run()
    finally:
        if daemon is not None:
            daemon.close()
        if server is not None:
            server.close()
        code = sim.stop()
        log.info(f"simulator exited with code {code}")
        if tmpdir is not None:
            shutil.rmtree(tmpdir, ignore_errors=True)
        log.flush()                                 # the writer thread's last lines, before the process exits
