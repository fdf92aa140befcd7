# Grid cell size against feature aging (RAFset, --mode mono_lidar; issues 8 and 9): the detection
# grid's cell side (the value that runs is recorded: an explicit frontend.grid_cell_px is never
# shrunk) crossed with the aged feature set switched on and off, on the whole kitti_urban drive with
# three worlds, 5 runs each. A two-key grid: the plots include a heat map of the mean ATE.
# The README's table comes from grid_and_age_short.yaml.
#
#   vo ablate scenes/ablations/grid_and_age.yaml --out out/grid_and_age
name: grid_and_age
scenes:
  - path: ../kitti_urban.yaml
    name: kitti_urban
seeds: [2012, 2013, 2014]
modes: [mono_lidar]
repeats: 5
grid:
  frontend.grid_cell_px: [20, 30, 40, 50]
  mono_lidar.aging_enabled: [true, false]
align: se3
input_noise_dn: 1
