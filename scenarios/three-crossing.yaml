version: 1
name: three-crossing
description: Three people walk crossing paths around the arm for 30 s.
zones: ../zones/lab.yaml
duration_s: 30
seed: 31
arm: {task: sweep}
humans:
  - id: h1
    path:
      - {t: 0.0, xy: [3.0, -4.5]}
      - {t: 10.0, xy: [3.0, 4.5]}
      - {t: 20.0, xy: [-3.0, 4.5]}
      - {t: 30.0, xy: [-3.0, -4.5]}
  - id: h2
    rgb: [40, 160, 60]
    path:
      - {t: 0.0, xy: [-4.5, 2.5]}
      - {t: 12.0, xy: [4.5, 2.5]}
      - {t: 24.0, xy: [4.5, -2.5]}
      - {t: 30.0, xy: [0.0, -2.5]}
  - id: h3
    rgb: [60, 60, 180]
    path:
      - {t: 0.0, xy: [4.0, 4.0]}
      - {t: 15.0, xy: [-4.0, -4.0]}
      - {t: 30.0, xy: [4.0, -3.5]}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: false_stops, eq: 0}
  - {metric: track_recall, ge: 0.9}
  - {metric: id_switches, le: 2}
