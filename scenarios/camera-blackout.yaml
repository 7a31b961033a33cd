version: 1
name: camera-blackout
fidelity: pixels
description: The left camera's image goes black (covered lens) for 1.5 s; the supervisor faults (dark camera).
zones: ../zones/lab.yaml
duration_s: 10
seed: 83
arm: {task: sweep}
faults:
  - {t: 4.0, camera: left, kind: blackout, duration_s: 1.5}
commands:
  - {t: 8.0, command: reset}
expect:
  - {metric: fault_stops, eq: 1}
  - {reason_seen: dark_camera, to: FAULT}
  - {final_state: RUN}
