version: 1
name: approach-front
description: One person walks straight at the sweeping arm from the front, waits, and leaves.
zones: ../zones/lab.yaml
duration_s: 20
seed: 7
fidelity: detections
arm: {task: sweep}
humans:
  - id: h1
    height_m: 1.75
    radius_m: 0.22
    rgb: [180, 40, 40]
    path:
      - {t: 0.0, xy: [4.0, 0.0]}
      - {t: 5.0, xy: [0.9, 0.0]}
      - {t: 9.0, xy: [0.9, 0.0]}
      - {t: 13.0, xy: [4.0, 1.5]}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: false_stops, eq: 0}
  - {state_at: 6.0, in: [SLOW, STOP]}
  - {final_state: RUN}
