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
# Training augmentation turns a sample by at most this angle. The 6-DoF oracles choose the grasp yaw
# from where the object stands relative to the robot (the Panda's wrist has little room near the
# radial direction): the pour grasp points along the direction from the robot base, the drawer
# grasp turns to one side or the other of it. Turned by any angle, the same picture carries a yaw
# label that no longer follows from it, and the pick-yaw head could not fit even 10 demos
# (docs/experiments.md, "Fit check"); a turn of up to half of sixdof_cpu's 30-degree bins keeps
# the rule.
augment_rotation_deg: 15
