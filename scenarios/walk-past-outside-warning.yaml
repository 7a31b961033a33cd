version: 1
name: walk-past-outside-warning
description: A person walks past the cell on a line 4.3 m from the arm's base, just outside the warning distance (which includes the track's 3-sigma uncertainty, about 0.5 m at that range); the arm must not slow down.
zones: ../zones/lab.yaml
duration_s: 16
seed: 42
arm: {task: sweep}
humans:
  - id: h1
    path:
      - {t: 0.0, xy: [-3.0, 4.3]}
      - {t: 12.0, xy: [3.0, 4.3]}
expect:
  - {metric: stop_episodes, eq: 0}
  - {metric: false_stops, eq: 0}
  - {metric: full_speed_fraction, ge: 0.95}
  - {never_state: SLOW}
