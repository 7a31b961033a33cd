version: 1
name: approach-back
description: A person comes in through the door behind the arm (a warning zone), walks up to it and leaves.
zones: ../zones/lab.yaml
duration_s: 20
seed: 11
arm: {task: sweep}
humans:
  - id: h1
    path:
      - {t: 0.0, xy: [-4.3, 0.3]}
      - {t: 2.0, xy: [-3.5, 0.3]}
      - {t: 6.0, xy: [-1.0, 0.0]}
      - {t: 9.0, xy: [-1.0, 0.0]}
      - {t: 13.0, xy: [-1.5, 4.0]}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: false_stops, eq: 0}
  - {state_at: 1.5, in: [SLOW, STARTUP]}
  - {state_at: 7.0, in: [SLOW, STOP]}
  - {reason_seen: warning_zone}
  - {final_state: RUN}
