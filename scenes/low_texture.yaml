# Hard scene: the indoor room with washed-out textures (15 % of the normal contrast), few posters
# and little furniture, so corners are scarce and weak. Hand-held motion as indoor_handheld.
base: indoor_handheld.yaml
name: low_texture
seed: 21
world:
  texture_contrast: 0.15
  n_posters: 2
  n_tables: 1
  n_shelves: 1
  n_boxes: 3
effects:
  noise_std_dn: 1.0     # sensor noise now rivals the texture
