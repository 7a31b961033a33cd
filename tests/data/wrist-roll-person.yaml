version: 1
name: wrist-roll-person
description: Only joint 7 turns (wrist roll, up to 360 deg a second); one person stands 3 cm from the wrist (tests/test_scoring.py, a review of the truth arm speed).
zones: ../../zones/lab.yaml
duration_s: 4
seed: 1
fidelity: detections
arm:
  task:
    - {t: 0.0, joints_deg: [0, 30, 0, 60, 0, 45, 0]}
    - {t: 1.0, joints_deg: [0, 30, 0, 60, 0, 45, 0]}
    - {t: 2.0, joints_deg: [0, 30, 0, 60, 0, 45, 180]}
    - {t: 3.0, joints_deg: [0, 30, 0, 60, 0, 45, -180]}
humans:
  - {id: h1, height_m: 1.75, radius_m: 0.22, rgb: [180, 40, 40], path: [{t: 0.0, xy: [1.15, 0.0]}]}
expect:
  - {metric: protective_violations, eq: 0}
