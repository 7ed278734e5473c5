# SIWNet camera calibration, format version 1 (ROS camera_info keys + siwnet block).
image_width: 1920
image_height: 1024
camera_name: stereo_left
camera_matrix:
  rows: 3
  cols: 3
  data: [2355.722801, 0.0, 988.138054, 0.0, 2355.722801, 508.051838, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [2355.722801, 0.0, 988.138054, 0.0, 0.0, 2355.722801, 508.051838, 0.0, 0.0, 0.0, 1.0, 0.0]
siwnet:
  version: 1
  bev_size: [324, 324]
  roi_image_points:
  - [718.912591029, 674.971625042]
  - [1257.36351697, 674.971625042]
  - [1712.97583892, 957.451264652]
  - [263.300269077, 957.451264652]
  bev_from_image:
    rows: 3
    cols: 3
    data: [-0.197086187886, -0.317880948204, 356.248362168, 0.0, -1.01143938065, 682.692882388, 0.0, -0.00196830308485, 1.0]
  ground_roi_m: {near: 6.5, far: 17.5, left: 2.0, right: 2.0}
  mount: {height_m: 1.24, pitch_deg: 0.0, roll_deg: 0.0, yaw_deg: 0.0}
  wheel_tracks: {track_width_m: 1.55, strip_width_m: 0.5}
