# KITTI-like urban drive: 1241x376 stereo at 10 Hz, 0.54 m baseline, HDL-64E-like LIDAR.
# About 610 m of street with a left turn and two right turns, speed changes (6 to 12 m/s) and a
# 3 s stop at a junction. Every key is documented in scenes/README.md.
name: kitti_urban
seed: 2012
frames: auto            # the whole path
rate_hz: 10.0

rig:
  resolution_px: [1241, 376]
  fx_px: 718.856
  fy_px: 718.856
  cx_px: 607.19
  cy_px: 185.22
  baseline_m: 0.54
  cam0_mount: {xyz_m: [0.27, 0.0, 1.65], rpy_deg: [0.0, 0.0, 0.0]}   # 1.65 m above the road
  znear_m: 0.1
  zfar_m: 250.0

lidar:
  enabled: true
  mount: {xyz_m: [0.0, 0.0, 1.73], rpy_deg: [0.0, 0.0, 0.0]}       # 0.27 m behind cam0, as in KITTI
  n_beams: 64
  elevation_max_deg: 2.0
  elevation_min_deg: -24.8
  azimuth_steps: 2000
  min_range_m: 0.9
  max_range_m: 120.0
  range_noise_std_m: 0.02

effects: {}             # all off

world:
  type: urban
  road_width_m: 10.0
  sidewalk_width_m: 3.0
  building_height_m: [7.0, 24.0]
  car_probability: 0.6
  pole_spacing_m: 30.0

trajectory:
  type: vehicle
  waypoints_m: [[0, 0], [200, 0], [200, 150], [380, 150], [380, 40]]
  corner_radius_m: 15.0
  speed_profile:         # slow (6 m/s) through the corners at s ~ 200, 350 and 530 m
    - {from_m: 0, speed_mps: 8.0}
    - {from_m: 60, speed_mps: 12.0}
    - {from_m: 140, speed_mps: 6.0}
    - {from_m: 250, speed_mps: 10.0}
    - {from_m: 300, speed_mps: 6.0}
    - {from_m: 400, speed_mps: 11.0}
    - {from_m: 470, speed_mps: 6.0}
    - {from_m: 570, speed_mps: 9.0}
  stops:                 # a junction: 3 s standing still
    - {at_m: 340, duration_s: 3.0}
  accel_mps2: 1.5
  pitch_per_accel_deg: 0.3
