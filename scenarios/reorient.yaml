version: 1
name: reorient
description: The paper's Fig. 11 experiment - a person approaches an idle arm with interaction enabled; the arm turns to face them, capped at 30 deg/s.
zones: ../zones/lab_interaction.yaml
duration_s: 14
seed: 111
arm: {task: idle}
humans:
  - id: h1
    path:
      - {t: 0.0, xy: [-1.0, 4.5]}
      - {t: 4.0, xy: [-1.2, 2.6]}
      - {t: 10.0, xy: [-1.2, 2.6]}
      - {t: 14.0, xy: [-1.0, 4.6]}
expect:
  - {metric: protective_violations, eq: 0}
  - {state_at: 8.0, in: [REORIENT]}
  - {metric: reorient_error_deg, le: 5}
