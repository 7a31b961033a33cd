version: 1
name: hidden-while-one-camera-down
fidelity: detections
description: "Campaign finding F11. The right camera is under a noise fault (rebuilding) from 2 s to 14 s, so only the left one is ready, which health.min_cameras 1 accepts. A person walks in along the x axis, exactly behind the arm's column as the left camera sees it: no camera can detect them. The arm must not work on as if nobody were there: once someone could have walked into that shadow from outside, the supervisor stops for the unseen space (a blind-type stop), and the person never comes near the moving arm. It moves again once the right camera is back."
zones: ../zones/lab.yaml
duration_s: 20
seed: 38
arm: {task: sweep}
humans:
  - id: h1
    path:
      - {t: 0.0, xy: [4.6, 0.0]}
      - {t: 4.0, xy: [4.6, 0.0]}
      - {t: 6.8, xy: [0.9, 0.0]}
      - {t: 11.0, xy: [0.9, 0.0]}
      - {t: 14.0, xy: [4.6, 0.5]}
faults:
  - {t: 2.0, camera: right, kind: noise, duration_s: 12.0}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: false_stops, eq: 0}
  - {metric: min_separation_while_moving_m, ge: 1.5}
  - {state_at: 5.0, in: [STOP]}
  - {state_at: 10.0, in: [STOP]}
  - {never_state: FAULT}
  - {state_at: 17.0, in: [RUN, SLOW]}
