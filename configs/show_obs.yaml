# python scripts/show_obs.py out_dir=DIR seed=0 [task=NAME] [camera=cliport3] [camera.width=640 camera.height=480]
defaults:
  - mode: planar
  - camera: five
  - _self_
  - override hydra/job_logging: cliport6d   # log_level below

task: cliport6d-boxes
seed: 0
out_dir: ${hydra:runtime.output_dir}
scale: 2          # enlarge the fused maps in the PNGs for readability
ply_points: 200000  # at most this many points in cloud.ply (a random subset; null: all)

log_level: WARNING    # Python logging of libraries: DEBUG | INFO | WARNING | ERROR (INFO: open_clip's model building)

hydra:
  run:
    dir: outputs/show_obs/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
