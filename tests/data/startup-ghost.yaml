version: 1
name: startup-ghost
description: >-
  Campaign c4-0017 cut to 9 s. A person walks in toward the arm during STARTUP (nearly radially as the right
  camera sees it), stands next to the arm, then walks out the way they came. Their legs and torso covered the same
  pixels in more than half of the initial model's 16 samples, so the initial background holds a ghost of them; it
  merges with their blob, bends its azimuth, hides them from the right camera and becomes a phantom track; an
  orphaned coasting track then reaches the arm's protective zone (false stop at 6.93 s). Known perception defect
  (docs/campaign.md, open findings).
zones: ../../zones/lab.yaml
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
