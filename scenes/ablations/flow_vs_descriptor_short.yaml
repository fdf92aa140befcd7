# A short version of flow_vs_descriptor.yaml that runs in minutes on 2 cores: the first 100 frames
# of kitti_urban (about 95 m), one world, 5 runs per mode.
#
#   vo ablate scenes/ablations/flow_vs_descriptor_short.yaml --out out/flow_vs_descriptor_short
name: flow_vs_descriptor_short
scenes:
  - path: ../kitti_urban.yaml
    name: kitti_urban_100
    set: ["frames=100", "lidar.enabled=false"]
seeds: [2012]
modes: [stereo, descriptor]
repeats: 5
align: se3
input_noise_dn: 1
