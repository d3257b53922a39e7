# python scripts/train.py task=NAME|[a,b]|GROUP [model=cliport mode=planar] n_demos=10 steps=1000 data_dir=DIR run_dir=RUN
# The defaults train without downloaded weights or a GPU: the CPU model with the offline MiniLM
# sentence encoder on the CPU-sized planar grid. CLIPort's two-stream model: model=cliport
# mode=planar (CLIP RN50 weights: model.semantic.weights / model.language.weights).
defaults:
  - mode: planar_cpu
  - model: transporter_lang_cpu
  - _self_
  - recipe: cliport    # batch size and learning-rate schedule: cliport | cpu (configs/recipe/)
  - override hydra/job_logging: cliport6d   # log_level below

task: put-blocks-in-bowls-seen-colors
n_demos: 10
n_val_demos: 5        # val-split episodes for the validation loss
data_dir: data
allow_stale_demos: false  # true: train on demos made by another version of their task's code (refused by default)
run_dir: runs/${model.name}-n${n_demos}
steps: 1000
augment: true         # SE(2) rotation (up to the mode's augment_rotation_deg) + translation of maps and labels
task_balance: tasks   # several tasks: each sample's task drawn uniformly (tasks) or all steps shuffled together (steps)
seed: 0
resume: false         # continue exactly from run_dir/checkpoints/last.pt
trust_checkpoint: false  # true: unpickle a checkpoint that holds more than tensors (runs code it carries)
stop_at: null         # end this process after this step (split a run into jobs; resume=true continues)
train_minutes: null   # the run's training budget, counted across resumes: no step starts after it
time_limit_min: null  # removed (setting it stops naming train_minutes / stop_at)
log_every: 10
logger: [tensorboard] # and/or mlflow: MLFLOW_TRACKING_URI, else RUN/mlflow.db (cliport6d/tracking.py)
val_every: 100        # 0 disables validation
save_every: 100
device: auto          # auto | cpu | cuda
threads: null         # torch CPU threads (null: torch's default)
optim:
  weight_decay: 0.0
  grad_clip: null
  # auto | true | false: update each parameter inside backward and free its gradient (the same
  # AdamW update, 1.1 GB less at full size); auto does so unless grad_clip or DDP needs all gradients
  step_in_backward: auto
  # fp32 | int8: int8 is an APPROXIMATION of AdamW, both moments in 8-bit blocks (Dettmers et al.
  # 2022): 2.2 GB of moments become 0.56 GB at full size; needs the in-backward optimiser
  moments: fp32

log_level: WARNING    # Python logging of libraries: DEBUG | INFO | WARNING | ERROR (INFO: open_clip's model building)

hydra:
  run:
    dir: ${run_dir}
  job:
    chdir: false
