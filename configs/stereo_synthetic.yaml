# VO settings for rendered sequences (synth render), whose calibration is exact.
# Only the keys that differ from the defaults (configs/stereo_kitti.yaml, docs/vo_config.md).
stereo:
  # Real KITTI disparities carry an error of about -0.1 px that makes far stereo points bias the
  # scale, hence the 10 m default. Rendered pairs have no such bias, and trusting stereo out to
  # 30 m halves the drift on kitti_urban (866 frames, 610 m): relative error over 10..50 % of the
  # path 0.18 % instead of 0.32 %, ATE 0.18 m instead of 0.46 m.
  max_stereo_depth_m: 30.0
