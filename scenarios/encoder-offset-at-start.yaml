version: 1
name: encoder-offset-at-start
fidelity: pixels
description: "Joint 1's encoder reads 60 degrees off from power-on (a wrong homing offset). No check has ever agreed, so nothing can age out; the window around where the encoders put the mark holds no mark, and the search anywhere in the frames (safetyd.servo.mark_search) finds it: FAULT pose_mismatch during STARTUP, and the arm never moves. Before that search and the rule that the cameras must confirm the encoders from the first frames on, the arm left STARTUP at 3.5 s and ran on the wrong joint angles."
zones: ../zones/lab.yaml
duration_s: 6
seed: 92
arm: {task: sweep}
faults:
  - {t: 0.0, kind: encoder_bias, joint: 1, value_deg: 60}
expect:
  - {reason_seen: pose_mismatch, to: FAULT}
  - {state_at: 1.0, in: [FAULT]}
  - {final_state: FAULT}
  - {metric: fault_stops, eq: 1}
  - {metric: protective_violations, eq: 0}
