# A short version of grid_and_age.yaml that runs in minutes on 2 cores: the first 100 frames of
# kitti_urban (LIDAR with 1000 azimuth steps instead of 2000), one world, 3 runs per parameter set.
#
#   vo ablate scenes/ablations/grid_and_age_short.yaml --out out/grid_and_age_short
name: grid_and_age_short
scenes:
  - path: ../kitti_urban.yaml
    name: kitti_urban_100
    set: ["frames=100", "lidar.azimuth_steps=1000"]
seeds: [2012]
modes: [mono_lidar]
repeats: 3
grid:
  frontend.grid_cell_px: [20, 30, 40, 50]
  mono_lidar.aging_enabled: [true, false]
align: se3
input_noise_dn: 1
