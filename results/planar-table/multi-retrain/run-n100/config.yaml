mode:
  name: planar_cpu
  sixdof: false
  max_keypoints: 2
  heightmap:
    bounds:
    - - -0.365
      - 0.135
    - - -0.5
      - 0.5
    - - 0.0
      - 0.3
    pixel_size: 0.00625
  n_rotations: 12
  roll_pitch_bins: 1
  approach: 0.1
  augment_rotation_deg: 180
  pick_depth: 0.02
  place_clearance: 0.05
  min_z: 0.01
  window: 1
model:
  name: transporter_lang_cpu
  init_seed: 0
  precision: auto
  streams:
  - spatial
  lateral: false
  skip: false
  norm: none
  spatial:
    widths:
    - 16
    - 32
    - 64
    - 128
    decoder_widths:
    - 64
    - 32
    - 16
    head_width: 16
  fusion:
    language: film
    attention: add
    transport: concat
    language_input: 4
    language_roles: 4
  n_rotations: null
  crop_size: 32
  transport:
    kernel_dim: 3
    correlation: fft
    query_rotation: features
    query_microbatch: null
    query_frame: gripper
  heads:
    pick_yaw: true
    pick_yaw_crop: 25
    z: true
    z_from: height
    roll_pitch: true
    roll_pitch_bins: null
    gripper: true
    stop: true
    feature_dim: 16
    hidden: 128
  max_keypoints: null
  input:
    blank_image: false
    blank_instruction: false
  loss_weights:
    attention: 1.0
    pick_yaw: 1.0
    transport: 1.0
    z: 1.0
    roll: 1.0
    pitch: 1.0
    gripper: 1.0
    stop: 1.0
  language:
    encoder: minilm
    weights: null
    freeze: true
    config: {}
task: cliport-planar-seen
n_demos: 100
n_val_demos: 10
data_dir: /work/exp/table/data
allow_stale_demos: false
run_dir: /work/exp/table/multi/run-n100
steps: 15000
augment: true
task_balance: tasks
seed: 0
resume: true
trust_checkpoint: false
stop_at: null
train_minutes: 180
time_limit_min: null
log_every: 10
logger:
- tensorboard
val_every: 3000
save_every: 3000
device: auto
threads: 2
optim:
  weight_decay: 0.0
  grad_clip: null
  step_in_backward: auto
  moments: fp32
  lr: 0.0007
  schedule: cosine
  warmup_steps: 50
log_level: WARNING
batch_size: 16
