# CLIPort's three RealSense-style views: front, left and right of the workspace.
name: cliport3
width: 128
height: 128
near: 0.01
far: 4.0
cameras:
  front: {eye: [0.6, 0.0, 0.75],    target: [-0.115, 0.0, 0.0], fov_deg: 50}
  left:  {eye: [-0.115, 0.6, 0.75], target: [-0.115, 0.0, 0.0], fov_deg: 50}
  right: {eye: [-0.115, -0.6, 0.75], target: [-0.115, 0.0, 0.0], fov_deg: 50}
