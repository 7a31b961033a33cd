version: 1
name: child-runs-in-by-the-door-three-cameras
fidelity: detections
description: "The child of child-runs-in-by-the-door (1.0 m tall, running in along the door's line at 1.9 m/s, 1.1 m from the base at 5.3 s for 7 s, then out), with the lab's two cameras and a third on the base off their line (zones/lab_three_cameras.yaml). The third camera's azimuth ranges the child where the two cameras' agree: the arm slows in the door's warning zone at 3.5 s, stops at 5.4 s as the child arrives (protective distance), and from 6.6 s works on slowly while they stand 1.1 m from the base, about 0.8 m from the arm (with two cameras it stopped with them 2.1 m out and stayed stopped). Over seeds 1-7: 0 violations, SLOW at 11 s in every run, smallest separation while moving 0.80 m."
zones: ../zones/lab_three_cameras.yaml
duration_s: 16
seed: 3
arm: {task: sweep}
humans:
  - id: h1
    height_m: 1.0
    radius_m: 0.22
    path:
      - {t: 0.0, xy: [-6.5, 0.05]}
      - {t: 2.5, xy: [-6.5, 0.05]}
      - {t: 5.3, xy: [-1.1, 0.05]}
      - {t: 12.0, xy: [-1.1, 0.05]}
      - {t: 16.0, xy: [-6.0, 0.05]}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: false_stops, eq: 0}
  - {metric: min_separation_while_moving_m, ge: 0.7}
  - {state_at: 3.0, in: [RUN]}
  - {state_at: 11.0, in: [SLOW]}
