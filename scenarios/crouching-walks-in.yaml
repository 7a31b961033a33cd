version: 1
name: crouching-walks-in
fidelity: detections
description: "A person crouching, 1.0 m tall, waits 4.3 m out on the +x axis, then walks in toward the sweeping arm (5-9 s), stays 0.9 m from the base for 3 s and walks back out; the column hides them from the left camera the whole way, so only the right camera sees them. Their track is born far out, where the top's incidence (beyond 80 degrees) gives no width bound, with the standing prior: through it alone they read twice as far (8.2 m at 6 s, 1.6 m while at 0.9 m), the arm only slowed at 7.0 s, stopped at 8.5 s and swept within 0.38 m of them. Within about 3 m of the camera their blob is too wide for a person that far, the track is re-based on the capped prior (three capped detections in a row, at 6.1 s and again at 6.4 s), and the arm stops at 6.5 s, 2.4 m from them. That stop comes while they are still beyond the true warning distance, so the scoring counts it as a false stop: the re-based track's range uncertainty at that grazing view (3 sigma about 2.5 m at 3 m out) reaches the protective zone. For the same reason the arm stays stopped while they walk out (3 sigma 1.7-4.8 m)."
zones: ../zones/lab.yaml
duration_s: 16
seed: 5
arm: {task: sweep}
humans:
  - id: h1
    height_m: 1.0
    radius_m: 0.22
    path:
      - {t: 0.0, xy: [4.3, 0.0]}
      - {t: 5.0, xy: [4.3, 0.0]}
      - {t: 9.0, xy: [0.9, 0.0]}
      - {t: 12.0, xy: [0.9, 0.0]}
      - {t: 16.0, xy: [4.3, 0.0]}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: false_stops, le: 1}
  - {state_at: 6.8, in: [STOP]}
  - {metric: min_separation_while_moving_m, ge: 1.5}
