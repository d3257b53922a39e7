# Planar mode at a CPU-sized grid: CLIPort's workspace at half the resolution (160 x 80 cells of
# 6.25 mm) and 12 rotations (30 deg) instead of 36, for the learning experiments (docs/experiments.md) on a
# 2-core machine.
defaults:
  - planar
  - _self_
name: planar_cpu
heightmap:
  bounds: [[-0.365, 0.135], [-0.5, 0.5], [0.0, 0.3]]
  pixel_size: 0.00625
n_rotations: 12
