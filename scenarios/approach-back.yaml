version: 1
name: approach-back
description: A person waits in the door behind the arm (a warning zone, the arm slows), walks up to the arm (it stops) and leaves (it resumes).
zones: ../zones/lab.yaml
duration_s: 22
seed: 11
arm: {task: sweep}
humans:
  - id: h1
    path:
      - {t: 0.0, xy: [-4.3, 0.3]}
      - {t: 3.0, xy: [-4.3, 0.3]}
      - {t: 4.0, xy: [-3.5, 0.3]}
      - {t: 8.0, xy: [-1.0, 0.0]}
      - {t: 11.0, xy: [-1.0, 0.0]}
      - {t: 15.0, xy: [-1.5, 4.0]}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: false_stops, eq: 0}
  - {state_at: 2.5, in: [SLOW]}
  - {state_at: 9.5, in: [SLOW, STOP]}
  - {reason_seen: warning_zone}
  - {final_state: RUN}
