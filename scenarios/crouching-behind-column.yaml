version: 1
name: crouching-behind-column
fidelity: pixels
description: "A person crouching, 1.0 m tall, walks along the +x axis toward the sweeping arm and stays 0.9 m from the base; the column hides them from the left camera the whole way, so only the right camera sees them, and through the person-height prior alone a shorter person reads farther away. They are 1.3 m out as the cameras' models become ready (3.5 s). With the height prior alone (1.75 m +- 0.15 m) they read 0.77 m too far, the arm left STARTUP in SLOW and swept within 9 cm of them (a protective violation); with tracking.height_sigma_m 0.20 the larger Z_d stopped it at 3.77 s, 0.22 m from them. With the width bound (tracking.person_max_radius_m 0.30: their blob is too wide for a person as far as the height prior says) their prior height is capped near 1.25 m and the arm goes from STARTUP straight to STOP at 3.5 s: it never moves toward them."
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
  - {state_at: 3.6, in: [STOP]}
  - {never_state: SLOW}
  - {never_state: RUN}
  - {metric: false_stops, eq: 0}
