# Hard scene: the KITTI-like street, 30 s of it, with the exposure dropping to 45 % over 1 s at
# t = 12 s (as when driving into shade), plus mild sensor noise and vignetting.
base: kitti_urban.yaml
name: exposure_change
seed: 2013
frames: 300
effects:
  noise_std_dn: 1.5
  exposure_change_start_s: 12.0
  exposure_change_duration_s: 1.0
  exposure_change_gain: 0.45
  vignetting_strength: 0.2
