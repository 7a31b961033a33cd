version: 1
name: standing-in-warning
description: A person stands 2.7 m from the arm's base, inside the warning distance but outside protective distance, for 12 s.
zones: ../zones/lab.yaml
duration_s: 20
seed: 41
arm: {task: sweep}
humans:
  - id: h1
    path:
      - {t: 0.0, xy: [4.7, 1.5]}
      - {t: 3.0, xy: [2.4, 1.2]}
      - {t: 15.0, xy: [2.4, 1.2]}
      - {t: 18.0, xy: [4.7, 4.0]}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: stop_episodes, eq: 0}
  - {state_at: 9.0, in: [SLOW]}
