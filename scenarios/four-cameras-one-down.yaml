version: 1
name: four-cameras-one-down
fidelity: detections
description: "The counterpart of hidden-while-one-camera-down with four cameras round the column: the same walk along the x axis while the front camera is under a noise fault. The other three still see behind the column, so there is no unseen space next to the arm: it keeps working (slowing for the person as they come and go), never stops, and nobody comes near it while it moves."
zones: ../zones/four_cameras.yaml
duration_s: 20
seed: 38
arm: {task: sweep}
humans:
  - id: h1
    path:
      - {t: 0.0, xy: [4.6, 0.0]}
      - {t: 4.0, xy: [4.6, 0.0]}
      - {t: 6.8, xy: [2.6, 0.0]}
      - {t: 11.0, xy: [2.6, 0.0]}
      - {t: 14.0, xy: [4.6, 0.5]}
faults:
  - {t: 2.0, camera: front, kind: noise, duration_s: 12.0}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: false_stops, eq: 0}
  - {metric: blind_stops, eq: 0}
  - {never_state: STOP}
  - {never_state: FAULT}
  - {state_at: 9.0, in: [SLOW]}
