# python scripts/diagnose.py checkpoint=PATH data_dir=DIR task=NAME split=train n_demos=10 out_dir=OUT [execute=true]
# The mode (grid, bins) is the checkpoint's; the demo files must have been made on the same grid.
defaults:
  - camera: null      # execute=true: null = the rig recorded in the demo files; camera=five|cliport3 to override
  - _self_
  - override hydra/job_logging: cliport6d   # log_level below

checkpoint: ???       # a training run's checkpoints/stepNNNNNNN.pt or last.pt
trust_checkpoint: false  # true: unpickle a checkpoint that holds more than tensors (runs code it carries)
data_dir: data
task: put-blocks-in-bowls-seen-colors
split: train          # the demo folder <data_dir>/<task>-<split>/ (and the split the simulator uses)
n_demos: 10           # the first n_demos episode files, in seed order
out_dir: runs/diagnose/${task}-${split}
teacher_forced: true  # also the teacher-forced decode (labelled predecessors, heads at the labelled cells)
execute: false        # also run the model policy in the simulator on the demos' seeds
device: auto          # auto | cpu | cuda
threads: null         # torch CPU threads (null: torch's default)
progress: true        # tqdm bars
turn_unreachable: true   # execute=true: as evaluation (configs/eval.yaml)
# VLMbench's protocol reads the oracle at test time (execute=true only); marked in the output.
privileged_keypoint_count: false
privileged_gripper: false

log_level: WARNING    # Python logging of libraries: DEBUG | INFO | WARNING | ERROR (INFO: open_clip's model building)

hydra:
  run:
    dir: ${out_dir}/hydra/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
