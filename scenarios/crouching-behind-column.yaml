version: 1
name: crouching-behind-column
fidelity: pixels
description: "A person crouching, 1.0 m tall, walks along the +x axis toward the sweeping arm and stays 0.9 m from the base; the column hides them from the left camera the whole way, so only the right camera's bearing and the person-height prior place them, and a shorter person reads farther away. They are 1.3 m out as the cameras' models become ready (3.5 s): the arm leaves STARTUP in SLOW and sweeps toward them. With a prior of 1.75 m +- 0.15 m they read 0.77 m too far, the stop came at 4.0 s and the arm swept within 9 cm of them (a protective violation); with tracking.height_sigma_m 0.20 the larger Z_d stops it at 3.77 s, 0.22 m from them."
zones: ../zones/lab.yaml
duration_s: 14
seed: 5
arm: {task: sweep}
humans:
  - id: h1
    height_m: 1.0
    radius_m: 0.2
    path:
      - {t: 0.0, xy: [4.0, 0.0]}
      - {t: 4.3, xy: [0.9, 0.0]}
      - {t: 9.0, xy: [0.9, 0.0]}
      - {t: 14.0, xy: [4.0, 0.0]}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: min_separation_while_moving_m, ge: 0.15}
  - {state_at: 3.9, in: [STOP]}
  - {metric: false_stops, eq: 0}
