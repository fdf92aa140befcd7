# Hard scene: hand-held in the furnished room with fast swings of the view (yaw rates up to about
# 2.5 rad/s) and motion blur from a 12 ms shutter, rendered from 8 sub-frame poses.
base: indoor_handheld.yaml
name: fast_rotation_blur
seed: 31
trajectory:
  duration_s: 20.0
  rotation_amplitude_deg: [8.0, 15.0, 80.0]
  rotation_period_s: [3.0, 4.0, 5.0]
effects:
  motion_blur_exposure_s: 0.012
  motion_blur_subframes: 8
