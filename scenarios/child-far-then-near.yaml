version: 1
name: child-far-then-near
fidelity: detections
description: "A child, 1.0 m tall, stands 4.5 m from the base where both cameras see them (their head beyond the width bound's 80 degrees), then walks in to 1.3 m from the base (8-11 s), waits 3 s and walks back out. Under the standing prior alone the two cameras' rays and the prior disagree: the child was fitted 9 m out and their track slid toward the base with its height, so the arm stopped at 1.7 s for someone 4.5 m away, and once the child had come in it only slowed (SLOW from 10.5 s, with them 1.3 m from the base). With the short-person hypothesis (tracking.short_height_m) the two cameras place them: the arm runs, slowing at times, while they stand far out, slows at 9.0 s as they come in and stops at 10.9 s, 1.4 m from the base."
zones: ../zones/lab.yaml
duration_s: 20
seed: 3
arm: {task: sweep}
humans:
  - id: h1
    height_m: 1.0
    radius_m: 0.22
    path:
      - {t: 0.0, xy: [-3.0, -3.4]}
      - {t: 8.0, xy: [-3.0, -3.4]}
      - {t: 11.0, xy: [-0.86, -0.97]}
      - {t: 14.0, xy: [-0.86, -0.97]}
      - {t: 18.0, xy: [-3.0, -3.4]}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: false_stops, eq: 0}
  - {state_at: 6.0, in: [RUN, SLOW]}
  - {state_at: 12.5, in: [STOP]}
