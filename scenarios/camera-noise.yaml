version: 1
name: camera-noise
fidelity: pixels
description: Heavy sensor noise on the left camera for 3 s while a person walks past 3.5 m away; that camera reports itself rebuilding and the right one carries on alone (min_cameras 1), but it cannot see behind the arm's column, so the arm stops for that unseen space once someone could have walked into it from outside (about 1.3 s at 2 m/s), not for a person; it resumes when the left camera is back, and no phantom is left.
zones: ../zones/lab.yaml
duration_s: 10
seed: 84
arm: {task: sweep}
humans:
  - id: h1
    path:
      - {t: 0.0, xy: [3.5, -2.0]}
      - {t: 10.0, xy: [3.5, 2.0]}
faults:
  - {t: 4.0, camera: left, kind: noise, duration_s: 3.0}
expect:
  - {metric: false_stops, eq: 0}
  - {metric: protective_violations, eq: 0}
  - {metric: blind_stops, eq: 1}
  - {state_at: 4.9, in: [RUN, SLOW]}
  - {state_at: 6.5, in: [STOP]}
  - {never_state: FAULT}
  - {state_at: 9.9, in: [RUN, SLOW]}      # moving again (SLOW: the person at 3.5 m is within the warning distance until about 10 s)
