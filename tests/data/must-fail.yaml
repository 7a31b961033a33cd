version: 1
name: must-fail
description: A person walks into the arm's reach; the expectation that the arm never stops must fail (the supervisor must stop it).
zones: ../../zones/lab.yaml
duration_s: 8
seed: 5
arm: {task: sweep}
humans:
  - id: h1
    path:
      - {t: 0.0, xy: [3.5, 0.0]}
      - {t: 3.0, xy: [0.9, 0.0]}
expect:
  - {never_state: STOP}
  - {metric: protective_violations, eq: 0}
