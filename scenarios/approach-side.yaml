version: 1
name: approach-side
description: A person walks in from the arm's left side, stops 1.3 m from the base, and walks away.
zones: ../zones/lab.yaml
duration_s: 20
seed: 12
arm: {task: sweep}
humans:
  - id: h1
    rgb: [40, 60, 170]
    path:
      - {t: 0.0, xy: [0.3, 4.5]}
      - {t: 4.0, xy: [0.3, 1.3]}
      - {t: 9.0, xy: [0.3, 1.3]}
      - {t: 13.0, xy: [3.0, 4.0]}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: false_stops, eq: 0}
  - {state_at: 6.0, in: [SLOW, STOP]}
  - {final_state: RUN}
