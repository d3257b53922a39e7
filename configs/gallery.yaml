# python scripts/gallery.py out=FILE.png [task=NAME|GROUP|[A,B]] [seed=0] [cols=4] [mode=sixdof]
defaults:
  - mode: sixdof
  - camera: five
  - _self_
  - override hydra/job_logging: cliport6d   # log_level below

# a task name, a list of names, or a group of configs/task_groups.yaml; default: one of each 6-DoF family
task: [pick-cube-color-seen-colors, stack-cubes-color-seen-colors, place-into-shape-sorter-shape, drop-pen-color,
       wipe-table-direction, pour-water-color-seen-colors, open-drawer, open-door-microwave]
seed: 0
split: train
cols: 4
scale: 2          # enlarge the fused maps for readability
out: outputs/gallery.png
task_dirs: []

log_level: WARNING

hydra:
  run:
    dir: outputs/gallery/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
