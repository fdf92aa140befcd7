# The literature's comparison: stereo optical flow (FAST per grid cell + LK) against descriptor
# matching (ORB) in the same back end, 5 runs each, on the whole kitti_urban drive (866 frames,
# 611 m) with three worlds (scene seeds). Repeats differ by the VO seed and 1 gray level of seeded
# image noise (docs/validate.md). The README's first ablation table comes from this spec.
#
#   vo ablate scenes/ablations/flow_vs_descriptor.yaml --out out/flow_vs_descriptor
name: flow_vs_descriptor
scenes:
  - path: ../kitti_urban.yaml
    name: kitti_urban
    set: ["lidar.enabled=false"]       # neither mode reads the LIDAR: do not render it
seeds: [2012, 2013, 2014]
modes: [stereo, descriptor]
repeats: 5
align: se3
input_noise_dn: 1
