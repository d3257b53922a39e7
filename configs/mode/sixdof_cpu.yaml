# 6-DoF mode at a CPU size for the 6-DoF learning experiments (docs/experiments.md) on a 2-core machine: the
# sixdof grid (160 x 128 cells of 5.625 mm; the semantic decoder needs multiples of 32, and this is
# the smallest such grid over the workspace) with 12 yaw bins (30 deg) instead of 36 and 24 roll /
# pitch bins (15 deg), which keep the oracles' -90 deg side-grasp pitch and 135 deg pour tilt on
# bin centres.
defaults:
  - sixdof
  - _self_
name: sixdof_cpu
n_rotations: 12
roll_pitch_bins: 24
