# The lab (zones/lab.yaml) with a third fisheye camera on the base, off the line
# through the other two.  On that line (the x axis, the door's) the two cameras'
# azimuths agree, and the arm's column hides it from the far camera, so a person
# there is ranged by the height prior alone: a child is read about twice as far
# as they are.  The third camera's azimuth ranges them there: `safetyd check
# zones/lab_three_cameras.yaml --coverage DIR` shows 81 % of the watched floor
# ranged by two cameras' azimuths, against 61 % for the lab's two.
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
  - name: third
    position_m: [0.0, 0.30, 0.45]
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
interaction: {enabled: false, range_m: 3.0, max_joint_speed_dps: 30}
restart: {after_stop: auto, hysteresis_m: 0.10, release_dwell_s: 1.0}
health: {frame_timeout_s: 0.20, freeze_s: 0.50, min_cameras: 1, max_pose_error_m: 0.05}
perception: {k_sigma: 2.5, learning_rate: 0.02, illumination_change_fraction: 0.4, min_blob_area_px: 60, occlusion_memory_frames: 30}
