"""``safetyd run`` as a service: systemd notify protocol, HTTP metrics and status, the real-time loop.

    notify.py   sd_notify(3) over $NOTIFY_SOCKET (READY, STATUS, WATCHDOG, RELOADING, STOPPING)
    http.py     Prometheus metrics (own registry) and a JSON status document on loopback
    runner.py   the loop at service.cycle_hz: signals, reload, safe shutdown, log lines
"""
