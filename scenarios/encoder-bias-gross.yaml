version: 1
name: encoder-bias-gross
fidelity: pixels
description: "Joint 1's encoder starts reading 40 degrees off (the arm idle). The mark's image leaves the window around where the encoders put it, so that search finds nothing; the search anywhere in the frames (safetyd.servo.mark_search) finds the mark 0.58 m from the encoders' tool, and three checks later the supervisor latches FAULT pose_mismatch (4.43 s, as for a 5 degree bias). Before that search the cameras gave no estimate at all and the arm ran on at full speed (then, with health.max_pose_check_age_s, stopped pose_unverified at 5.9 s)."
zones: ../zones/lab.yaml
duration_s: 8
seed: 91
arm: {task: idle}
faults:
  - {t: 4.0, kind: encoder_bias, joint: 1, value_deg: 40}
expect:
  - {state_at: 3.9, in: [RUN]}
  - {reason_seen: pose_mismatch, to: FAULT}
  - {state_at: 4.8, in: [FAULT]}
  - {final_state: FAULT}
  - {metric: protective_violations, eq: 0}
