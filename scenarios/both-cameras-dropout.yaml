version: 1
name: both-cameras-dropout
description: Both cameras drop out at once while a person is in the room; the arm is stopped (fault) and a reset during the outage is refused.
zones: ../zones/lab.yaml
duration_s: 12
seed: 84
arm: {task: sweep}
humans:
  - id: h1
    path:
      - {t: 0.0, xy: [3.5, -3.0]}
      - {t: 12.0, xy: [3.5, 3.0]}
faults:
  - {t: 4.0, camera: left, kind: dropout, duration_s: 3.0}
  - {t: 4.0, camera: right, kind: dropout, duration_s: 3.0}
commands:
  - {t: 5.5, command: reset}
  - {t: 9.0, command: reset}
expect:
  - {metric: fault_stops, eq: 1}
  - {metric: protective_violations, eq: 0}
  - {state_at: 6.5, in: [FAULT]}
  - {final_state: RUN}
