# python scripts/demos.py task=NAME split=train n=100 data_dir=DIR [workers=2] [save_views=true] [mode=sixdof]
defaults:
  - mode: planar_cpu
  - camera: five
  - _self_
  - override hydra/job_logging: cliport6d   # log_level below

task: put-blocks-in-bowls-seen-colors
split: train
n: 10
data_dir: data
workers: 1            # processes on this machine (backend=local)
backend: local        # local | ray: one Ray task per seed, the episodes written here (cliport6d/cluster.py)
ray:
  address: null       # null: a local Ray instance; auto: the cluster `ray start` joined on this machine; HOST:PORT: its head
  num_cpus: null      # the local Ray instance's CPUs (null: every core)
save_views: false     # also store each camera's rgb / depth / seg (large)
task_dirs: []         # extra folders of user task files
stale: error          # episodes made by another version of the task's code: error | replace (delete, make again)

log_level: WARNING    # Python logging of libraries: DEBUG | INFO | WARNING | ERROR (INFO: open_clip's model building)

hydra:
  run:
    dir: outputs/demos/${task}-${split}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
