# Planar (CLIPort) mode: SE(2) pick and place on CLIPort's 320 x 160 grid at 3.125 mm.
# The grid covers CLIPort's workspace relative to the robot base (x 0.25..0.75 m, y -0.5..0.5 m);
# ManiSkill's table scene puts the Panda base at x = -0.615, hence the offsets.
name: planar
sixdof: false
max_keypoints: 2
heightmap:
  bounds: [[-0.365, 0.135], [-0.5, 0.5], [0.0, 0.3]]
  pixel_size: 0.003125
n_rotations: 36
roll_pitch_bins: 1    # planar: roll = pitch = 0
approach: 0.1     # metres: CLIPort primitive approaches and leaves each keypoint straight along z
# Training augmentation turns a sample by up to this angle (CLIPort: any angle): a planar label's
# yaw follows the object, whichever way the scene is turned.
augment_rotation_deg: 180
# Planar primitive: z comes from the heightmap at the predicted cell.
pick_depth: 0.02        # grasp this far below the local top surface
place_clearance: 0.05   # release this far above the surface at the place cell
min_z: 0.01
window: 1               # cells around the prediction searched for the top surface
