version: 1
name: child-runs-in-by-the-door
fidelity: detections
description: "A child, 1.0 m tall, runs in through the door along the lab's x axis at 1.9 m/s (from 6.5 m at 2.5 s to 1.1 m from the base at 5.3 s), stays 7 s and walks out. On that line the right camera's view is behind the arm's column, so only the left camera sees the child, and one camera cannot range them: under the standing prior they are read about twice as far as they are, with a Z_d of 3-5 m that covers them. The arm slows in the door's warning zone at 3.4 s and stops at 4.8 s (protective zone: the track's Z_d reaches the base's cell), the child 2.1 m from the base; over seeds 1-7 it stops at 4.5-4.8 s, 0 violations. It stays stopped to the end of the run as the child walks out: read twice as far, their track's Z_d grows with the range and keeps reaching the cell. Safe, at a price: this line needs a camera off it (README, Known limits)."
zones: ../zones/lab.yaml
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
  - {metric: min_separation_while_moving_m, ge: 1.5}
  - {state_at: 3.0, in: [RUN]}
  - {state_at: 5.0, in: [STOP]}
  - {state_at: 11.0, in: [STOP]}
