# 6-DoF mode (6D-CLIPort / VLMbench): a 160 x 128 grid at 5.625 mm, tall enough for a cabinet
# (top at ~0.45 m) and for pouring from above a cup.
name: sixdof
sixdof: true
max_keypoints: 8
heightmap:
  bounds: [[-0.465, 0.255], [-0.45, 0.45], [0.0, 0.6]]
  pixel_size: 0.005625
n_rotations: 36
roll_pitch_bins: 36   # circular bins of 10 deg centred on 0, 10, ..., like yaw's
approach: 0.0     # 6-DoF keypoints are reached directly; the oracle adds approach keypoints itself
