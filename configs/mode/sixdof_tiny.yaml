# 6-DoF mode on a coarse 32 x 32 grid (22.5 mm; y cut to +-0.36 m, enough for the cabinet) with
# 8 yaw and 8 roll / pitch bins: for tests and CI only.
defaults:
  - sixdof
  - _self_
name: sixdof_tiny
heightmap:
  bounds: [[-0.465, 0.255], [-0.36, 0.36], [0.0, 0.6]]
  pixel_size: 0.0225
n_rotations: 8
roll_pitch_bins: 8
