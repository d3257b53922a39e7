# python scripts/eval.py task=NAME split=val|test checkpoint=PATH|best|all|last n_episodes=100 run_dir=RUN [agent=random|oracle]
defaults:
  - mode: planar_cpu  # train.yaml's default; pass a model's training mode and mode.* overrides (a mismatch is an error naming it)
  - camera: five      # use the rig the demonstrations were made with
  - _self_
  - override hydra/job_logging: cliport6d   # log_level below

task: put-blocks-in-bowls-seen-colors
split: test
agent: model          # model | random | oracle | oracle_labels (the oracle rounded to the mode's labels)
checkpoint: best      # best (highest val score) | all | last | /path/to/checkpoint.pt
trust_checkpoint: false  # true: unpickle a checkpoint that holds more than tensors (runs code it carries)
best_by: score        # checkpoint=best ranks val results by: score (mean, CLIPort) | success (success rate)
best_over: null       # checkpoint=best ranks by the val results of these tasks (a name, list or group; null: the tasks evaluated), e.g. a multi-task model on unseen tasks
n_episodes: 100
demo_seeds: null      # DATA_DIR: evaluate on the seeds of the demos there (split=train: the fit check)
skip_done: false      # true: keep a result JSON already written for this checkpoint (same SHA-256), config and seeds
run_dir: runs/${agent}
seed: 0               # the random agent's seed
threads: null
backend: local        # local: episodes in this process | ray: one Ray task per seed, results written here (cliport6d/cluster.py)
ray:
  address: null       # null: a local Ray instance; auto: the cluster `ray start` joined on this machine; HOST:PORT: its head
  num_cpus: null      # the local Ray instance's CPUs (null: every core)
save_viz: false       # pick heatmap and place volume PNGs for each step
save_3d: true         # with save_viz: each step's point cloud and keypoints (page 3D view, PLY files)
save_video: false     # GIF of the front camera at each decision point
viz_episodes: 3       # how many episodes get pictures
video_camera: front
turn_unreachable: true   # an action with a pose no posture reaches runs turned a half turn about its tool axes, if that reaches (cliport6d/sim/robot.py)
lift_below_table: false  # true: a keypoint whose TCP is below the table top (refused as unreachable) runs at the table top (cliport6d/sim/robot.py)
# VLMbench's protocol reads the oracle at test time; these are privileged and marked in reports.
privileged_keypoint_count: false
privileged_gripper: false

log_level: WARNING    # Python logging of libraries: DEBUG | INFO | WARNING | ERROR (INFO: open_clip's model building)

hydra:
  run:
    dir: ${run_dir}/hydra/eval-${split}-${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
