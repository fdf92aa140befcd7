# The VO defaults (vo/config.py), one configuration for real and rendered rigs (docs/vo_config.md).
# Use: vo run ROOT --mode stereo --config configs/stereo_kitti.yaml [--set KEY=VALUE ...] --out OUT
frontend:
  grid_cell_px: auto      # 30 px, smaller on small images (docs/vo_config.md)
  grid_min_cells: auto    # 800 cells; only with an automatic grid_cell_px
  corners_per_cell: 3
  fast_threshold: 20
  fast_min_threshold: 7
  weak_min_corners: 160      # weak-texture corners below this many points; 0: off
  weak_max_track_std_px: 0.2
  min_track_distance_px: 10.0
  border_px: 10
  pyramid_levels: 4
  stereo_guess_pyramid_levels: 2   # tracked points' left -> right match; new corners use all levels
  lk_window_px: 11
  lk_coarse_window_px: 9   # the coarse pyramid levels' window (docs/vo_config.md)
  lk_max_iters: 10
  lk_eps_px: 0.01
  fb_max_px: 0.2
  fb_weight_px: 0.035    # weight (s / (s + fb))^2 of each track; 0: every track weighs 1 (docs/vo_config.md)
  lk_warp_correction: true   # correct LK for each patch's predicted growth and turn (docs/vo_config.md)
  lk_photometric: global
  lk_photometric_stereo: rig     # the rig's right / left gain, measured at every stereo match (docs/vo_config.md)
  lk_min_eig_per_px: 0.0001
  lk_gain_deadband: 0.02
  lk_rig_gain_deadband: 0.01
stereo:
  epipolar_max_dy_px: 1.0
  min_disparity_px: 1.0
  min_depth_m: auto       # the rig's baseline: a disparity of at most fx (docs/vo_config.md)
  max_depth_m: 60.0        # auto: the depth at min_disparity_px, fx b / 1 px (docs/vo_config.md)
  max_stereo_depth_m: 60.0 # auto: as far as max_depth_m
  estimate_disparity_offset: true   # the rig's disparity offset: one more unknown of the window BA
  disparity_offset_px: 0.0          # its prior mean (the value used when not estimated)
  disparity_offset_sigma_px: 0.5    # its prior sigma (BA units: 1 px per residual)
  disparity_offset_min_sigma_px: 0.02
  disparity_offset_min_depth_m: 0.0   # 0: every stereo observation informs the offset
  disparity_offset_min_keyframes: 2   # windows with fewer keyframes hold the offset
descriptor:
  orb_features: 1500
  orb_levels: 4
  orb_scale_factor: 1.2
  ratio: 0.8
  max_hamming: 64
  search_radius_px: 40.0
  stereo_sad_half_px: 5
  max_stereo_depth_m: 10.0    # ORB + SAD disparities: stereo observations to 10 m only
  weak_fast_threshold: 3
backend:
  pnp_method: ap3p
  pnp_ransac_reproj_px: 2.0
  pnp_ransac_iters: 100
  pnp_confidence: 0.999
  min_inliers: 12
  pnp_prior_group_fraction: 0.1   # an object that outnumbers the world: the prior's consensus (docs/vo_config.md)
  track_retry_fraction: 0.35   # fewer of the tracks in view kept: track again from the image's shift (docs/vo_config.md)
  refine_huber_px: 1.0
  refine_max_iters: 10
  stereo_every_frame: auto   # auto: on in --mode descriptor, off in --mode stereo
  keyframe_min_tracked_fraction: 0.5
  keyframe_min_tracks: 80
  keyframe_max_interval_frames: 5
  window_keyframes: 7
  window_fixed_keyframes: 2
  ba_enabled: true
  ba_huber_px: 1.0
  ba_max_iters: 10
  cull_min_observations: 2
  lost_pose: constant_velocity
seed: 0
