version: 1
name: manual-restart
description: With restart.after_stop manual, a person walks up to the arm (protective stop) and leaves; the arm stays stopped until the operator's reset, which is refused while the person is still close.
zones: ../zones/lab_manual.yaml
duration_s: 20
seed: 101
arm: {task: sweep}
humans:
  - id: h1
    path:
      - {t: 0.0, xy: [4.0, 0.0]}
      - {t: 4.0, xy: [1.1, 0.0]}
      - {t: 8.0, xy: [1.1, 0.0]}
      - {t: 11.0, xy: [4.0, 3.0]}
commands:
  - {t: 7.0, command: reset}
  - {t: 15.0, command: reset}
expect:
  - {metric: protective_violations, eq: 0}
  - {state_at: 14.5, in: [STOP]}
  - {reason_seen: reset_refused}
  - {final_state: RUN}
