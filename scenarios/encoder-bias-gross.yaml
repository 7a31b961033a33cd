version: 1
name: encoder-bias-gross
fidelity: pixels
description: "Joint 1's encoder starts reading 40 degrees off (the arm idle). The mark is looked for near where the encoders put it, so the cameras find no mark and give no pose estimate, never a mismatch; before health.max_pose_check_age_s (2 s) the last agreeing check stood for ever and the arm ran on at full speed. Now the newest estimate ages out: STOP pose_unverified at 5.9 s, and the arm stays held (nothing confirms the encoders again)."
zones: ../zones/lab.yaml
duration_s: 8
seed: 91
arm: {task: idle}
faults:
  - {t: 4.0, kind: encoder_bias, joint: 1, value_deg: 40}
expect:
  - {state_at: 3.9, in: [RUN]}
  - {reason_seen: pose_unverified, to: STOP}
  - {state_at: 6.5, in: [STOP]}
  - {final_state: STOP}
  - {metric: protective_violations, eq: 0}
