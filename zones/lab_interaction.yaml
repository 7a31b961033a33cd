# The lab setup with interaction on: a confirmed person within range_m (and
# outside protective distance) makes the arm pause and turn to face them
# (the paper's Fig. 11 experiment).
version: 1
robot:
  model: pa10
  reaction_time_s: 0.10
  stopping_time_s: 0.30
  stopping_distance_m: 0.20
  position_uncertainty_m: 0.02
  max_tcp_speed_mps: 1.0
cameras:
  - name: left
    position_m: [-0.35, 0.0, 0.45]
    rpy_deg: [0, 0, 0]
    image_size: [640, 480]
    center_px: [320, 240]
    radius_px: 235
    fov_deg: 185
  - name: right
    position_m: [0.35, 0.0, 0.45]
    rpy_deg: [0, 0, 0]
    image_size: [640, 480]
    center_px: [320, 240]
    radius_px: 235
    fov_deg: 185
ssm:
  human_speed_mps: 1.6
  intrusion_distance_m: 0.10
  warning_margin_m: 1.0
zones:
  # the mobile base and the arm's column: nobody belongs there
  - {name: cell, kind: protective, shape: cylinder, center_m: [0, 0], radius_m: 0.5}
  # the lab's door: whoever comes in slows the arm down
  - {name: door, kind: warning, shape: box, min_m: [-4.9, -1.0, 0], max_m: [-3.8, 1.0, 2.2], speed_scale: 0.5}
interaction: {enabled: true, range_m: 3.0, max_joint_speed_dps: 30}
restart: {after_stop: auto, hysteresis_m: 0.10, release_dwell_s: 1.0}
health: {frame_timeout_s: 0.20, freeze_s: 0.50, min_cameras: 1, max_pose_error_m: 0.05}
perception: {k_sigma: 2.5, learning_rate: 0.02, illumination_change_fraction: 0.4, min_blob_area_px: 60, occlusion_memory_frames: 30}
