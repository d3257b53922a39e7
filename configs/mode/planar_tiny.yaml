# Planar mode on a coarse 64 x 32 grid (15.625 mm) with 8 rotations: for tests and CI only.
defaults:
  - planar
  - _self_
name: planar_tiny
heightmap:
  bounds: [[-0.365, 0.135], [-0.5, 0.5], [0.0, 0.3]]
  pixel_size: 0.015625
n_rotations: 8
