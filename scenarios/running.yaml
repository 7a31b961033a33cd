version: 1
name: running
description: A person runs at 2 m/s straight at the arm (faster than the 1.6 m/s ISO 13855 default) and stops at 1 m.
zones: ../zones/lab.yaml
duration_s: 14
seed: 51
arm: {task: sweep}
humans:
  - id: h1
    rgb: [200, 120, 30]
    path:
      - {t: 0.0, xy: [4.7, 0.5]}
      - {t: 2.0, xy: [4.7, 0.5]}
      - {t: 3.85, xy: [1.0, 0.5]}
      - {t: 7.0, xy: [1.0, 0.5]}
      - {t: 10.0, xy: [4.0, 3.0]}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: min_separation_while_moving_m, ge: 0.12}
  - {state_at: 4.5, in: [STOP]}
