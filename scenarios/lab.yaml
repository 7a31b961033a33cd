version: 1
name: lab
fidelity: pixels
description: The paper's lab setup at pixel fidelity - two fisheye cameras on the base, the arm sweeping, one person walking in through the door, up to the arm and out again.
zones: ../zones/lab.yaml
duration_s: 20
seed: 7
arm: {task: sweep}
humans:
  - id: h1
    rgb: [180, 40, 40]
    path:
      - {t: 0.0, xy: [-4.3, 1.5]}
      - {t: 2.0, xy: [-3.4, 1.5]}
      - {t: 6.0, xy: [0.3, 2.0]}
      - {t: 9.0, xy: [1.0, 1.3]}
      - {t: 11.0, xy: [1.0, 1.3]}
      - {t: 15.0, xy: [4.0, -2.0]}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: false_stops, eq: 0}
  - {state_at: 10.0, in: [SLOW, STOP]}
  - {final_state: RUN}
