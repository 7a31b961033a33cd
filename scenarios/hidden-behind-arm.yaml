version: 1
name: hidden-behind-arm
fidelity: pixels
description: A person walks a circle around the idle arm, passing behind the arm's column from each camera's view, and is tracked throughout.
zones: ../zones/lab.yaml
duration_s: 20
seed: 61
arm: {task: idle}
humans:
  - id: h1
    path:
      - {t: 0.0, xy: [3.0, 0.0]}
      - {t: 2.5, xy: [2.12, 2.12]}
      - {t: 5.0, xy: [0.0, 3.0]}
      - {t: 7.5, xy: [-2.12, 2.12]}
      - {t: 10.0, xy: [-3.0, 0.0]}
      - {t: 12.5, xy: [-2.12, -2.12]}
      - {t: 15.0, xy: [0.0, -3.0]}
      - {t: 17.5, xy: [2.12, -2.12]}
      - {t: 20.0, xy: [3.0, 0.0]}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: id_switches, eq: 0}
  - {metric: track_recall, ge: 0.95}
