version: 1
name: two-crossing
description: Two people cross in front of the arm on paths that meet, 2 m out.
zones: ../zones/lab.yaml
duration_s: 16
seed: 21
arm: {task: sweep}
humans:
  - id: h1
    path:
      - {t: 0.0, xy: [2.0, -4.5]}
      - {t: 7.0, xy: [2.0, 4.5]}
  - id: h2
    rgb: [40, 160, 60]
    path:
      - {t: 0.0, xy: [4.5, 2.0]}
      - {t: 7.0, xy: [-0.5, -4.5]}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: false_stops, eq: 0}
  - {metric: id_switches, le: 1}
  - {final_state: RUN}
