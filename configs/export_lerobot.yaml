# python scripts/export_lerobot.py data_dir=DATA task=NAME split=train out=DIR [overwrite=true]
defaults:
  - _self_
  - override hydra/job_logging: cliport6d   # log_level below

task: put-blocks-in-bowls-seen-colors
split: train
data_dir: data
out: ???              # the LeRobot dataset's folder (its root=)
repo_id: null         # the dataset's repo id (null: cliport6d/<task>-<split>)
overwrite: false      # replace an existing dataset at out

log_level: WARNING

hydra:
  run:
    dir: outputs/export_lerobot/${task}-${split}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
