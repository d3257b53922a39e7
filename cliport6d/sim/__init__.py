"""SAPIEN / ManiSkill glue: renderer set-up, camera rig, the tabletop scene, robot execution."""
