version: 1
name: short
description: Short approach used by the replay tests (determinism, recordings).
zones: ../../zones/lab.yaml
duration_s: 6
seed: 3
arm: {task: sweep}
humans:
  - id: h1
    path:
      - {t: 0.0, xy: [3.5, 0.5]}
      - {t: 3.0, xy: [1.2, 0.5]}
      - {t: 6.0, xy: [3.0, 2.0]}
commands:
  - {t: 5.0, command: reset}
expect:
  - {metric: protective_violations, eq: 0}
