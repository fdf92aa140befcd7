# Hand-held stereo rig in a furnished room, EuRoC-like: 752x480 at 20 Hz, 0.11 m baseline,
# walking speeds (up to about 0.7 m/s) and rotation rates up to about 1 rad/s, with a 16-beam LIDAR.
# Every key is documented in scenes/README.md.
name: indoor_handheld
seed: 11
frames: auto            # the whole 30 s
rate_hz: 20.0

rig:
  resolution_px: [752, 480]
  fx_px: 458.654
  fy_px: 457.296
  cx_px: 367.215
  cy_px: 248.375
  baseline_m: 0.11
  cam0_mount: {xyz_m: [0.0, 0.055, 0.0], rpy_deg: [0.0, 0.0, 0.0]}   # the body origin is mid-rig
  znear_m: 0.05
  zfar_m: 40.0

lidar:
  enabled: true
  mount: {xyz_m: [0.0, 0.0, 0.08], rpy_deg: [0.0, 0.0, 0.0]}
  n_beams: 16
  elevation_max_deg: 15.0
  elevation_min_deg: -15.0
  azimuth_steps: 900
  min_range_m: 0.3
  max_range_m: 30.0
  range_noise_std_m: 0.01

effects: {}

world:
  type: indoor
  room_size_m: [9.0, 7.0, 3.0]
  n_tables: 2
  n_shelves: 4
  n_boxes: 12
  n_posters: 14
  furniture_clearance_m: 0.7

trajectory:
  type: handheld
  duration_s: 30.0
  center_m: [0.0, 0.0, 1.45]
  position_amplitude_m: [1.6, 1.2, 0.25]
  position_period_s: [16.0, 12.0, 7.0]
  rotation_amplitude_deg: [6.0, 12.0, 70.0]
  rotation_period_s: [6.0, 8.0, 14.0]
  yaw_offset_deg: 0.0
  pitch_offset_deg: 8.0   # looking slightly down, at the furniture more than the ceiling
  harmonics: 3
