version: 1
name: light-off-on
fidelity: pixels
description: The lights go down to 35 % and back up while a person walks in the room; the models rebuild (a blind stop each time, released by itself) and the person is never lost for long.
zones: ../zones/lab.yaml
duration_s: 14
seed: 71
arm: {task: sweep}
humans:
  - id: h1
    path:
      - {t: 0.0, xy: [3.5, -3.0]}
      - {t: 14.0, xy: [3.5, 3.0]}
lighting:
  - {t: 5.0, level: 0.35}
  - {t: 9.0, level: 1.0}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: fault_stops, eq: 0}
  - {metric: false_stops, eq: 0}
  - {metric: blind_stops, le: 2}
  - {reason_seen: blind_perception, to: STOP}
  - {final_state: RUN}
