version: 1
name: encoder-bias
fidelity: pixels
description: Joint 1's encoder starts reading 5 degrees off; the vision-estimated pose of the end-effector disagrees and the supervisor faults (pose mismatch).
zones: ../zones/lab.yaml
duration_s: 8
seed: 91
arm: {task: sweep}
faults:
  - {t: 4.0, kind: encoder_bias, joint: 1, value_deg: 5}
expect:
  - {metric: fault_stops, eq: 1}
  - {reason_seen: pose_mismatch, to: FAULT}
  - {state_at: 3.9, in: [RUN, SLOW]}
