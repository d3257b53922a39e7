# Five RGB-D cameras as in RLBench / VLMbench. Static cameras are given by eye and target points
# in the world frame (metres); the wrist camera is fixed to the Panda hand link.
name: five
width: 128
height: 128
near: 0.01
far: 4.0
cameras:
  front:          {eye: [0.5, 0.0, 0.6],     target: [-0.115, 0.0, 0.0], fov_deg: 60}
  left_shoulder:  {eye: [-0.5, 0.55, 0.75],  target: [-0.115, 0.0, 0.0], fov_deg: 60}
  right_shoulder: {eye: [-0.5, -0.55, 0.75], target: [-0.115, 0.0, 0.0], fov_deg: 60}
  overhead:       {eye: [-0.115, 0.0, 1.0],  target: [-0.115, 0.0, 0.0], fov_deg: 60, up: [1.0, 0.0, 0.0]}
  wrist:          {mount: panda_hand, local_position: [0.05, 0.0, 0.04], local_euler: [0.0, -1.5707963, 0.0], fov_deg: 70}
