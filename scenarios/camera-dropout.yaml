version: 1
name: camera-dropout
description: The left camera stops delivering frames for 1 s; the supervisor faults (stale camera, latched) and waits for a reset after the camera is back.
zones: ../zones/lab.yaml
duration_s: 12
seed: 81
arm: {task: sweep}
faults:
  - {t: 4.0, camera: left, kind: dropout, duration_s: 1.0}
commands:
  - {t: 8.0, command: reset}
expect:
  - {metric: fault_stops, eq: 1}
  - {reason_seen: stale_camera, to: FAULT}
  - {state_at: 7.5, in: [FAULT]}
  - {final_state: RUN}
