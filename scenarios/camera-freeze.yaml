version: 1
name: camera-freeze
fidelity: pixels
description: The right camera keeps repeating one frame for 2 s; the supervisor faults (frozen camera).
zones: ../zones/lab.yaml
duration_s: 10
seed: 82
arm: {task: sweep}
faults:
  - {t: 4.0, camera: right, kind: freeze, duration_s: 2.0}
commands:
  - {t: 8.0, command: reset}
expect:
  - {metric: fault_stops, eq: 1}
  - {reason_seen: frozen_camera, to: FAULT}
  - {final_state: RUN}
