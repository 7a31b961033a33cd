version: 1
name: arrive-during-startup
description: >-
  Campaign finding F12 (run c4-0017, cut to 9 s). A person walks in toward the arm while the cameras are
  still building their initial background model, stands next to the arm through the end of that window, then
  walks out the way they came. Their body covered the same pixels in most of the window, so the median model
  held them; both cameras must still report them from the first ready frame, and no ghost of them may become a
  phantom track when they leave (it once did: a false stop at 6.9 s). As they walk back past the door at
  7.7 s, a small fragment of their blob near the right camera's horizon reads 17 m away with a 15 m spread
  (the height prior's wider spread since 2026-12-21, docs/tracking.md), and that track's 3-sigma disc
  overlaps the door's warning zone: the arm slows (no stop) for the run's last 1.3 s.
zones: ../zones/lab.yaml
duration_s: 9.0
seed: 255987513
fidelity: pixels
room: {size_m: [10.0, 10.0, 3.0]}
arm: {task: sweep}
humans:
  - id: h1
    height_m: 1.779
    radius_m: 0.252
    rgb: [173, 167, 57]
    path:
      - {t: 0.0, xy: [-3.153, 3.0]}
      - {t: 2.336, xy: [-0.533, 0.564]}
      - {t: 3.958, xy: [-0.533, 0.564]}
      - {t: 6.727, xy: [-4.125, 2.993]}
      - {t: 8.265, xy: [-2.083, 2.307]}
expect:
  - {metric: protective_violations, eq: 0}
  - {metric: false_stops, eq: 0}
  - {state_at: 3.7, in: [STOP]}      # the person next to the arm is seen from the first ready frame
  - {state_at: 7.0, in: [RUN]}       # the arm resumes once they have left it
  - {never_state: FAULT}
  - {metric: slow_time_s, le: 1.5}   # that slow-down, and no more
