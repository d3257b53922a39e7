mode:
  name: sixdof_cpu
  sixdof: true
  max_keypoints: 8
  heightmap:
    bounds:
    - - -0.465
      - 0.255
    - - -0.45
      - 0.45
    - - 0.0
      - 0.6
    pixel_size: 0.005625
  n_rotations: 12
  roll_pitch_bins: 24
  approach: 0.0
  augment_rotation_deg: 15
model:
  name: transporter_lang_cpu_sixdof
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
    language_roles: 0
  n_rotations: null
  crop_size: 64
  transport:
    kernel_dim: 3
    correlation: fft
    query_rotation: features
    query_microbatch: null
    query_frame: world
  heads:
    pick_yaw: true
    pick_yaw_crop: 0
    z: true
    z_from: table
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
task: pour-water-color-seen-colors
n_demos: 100
n_val_demos: 20
data_dir: /work/exp/pour/pour-water-color-seen-colors-table/pour-water-color-seen-colors/data
run_dir: /work/exp/pour/pour-water-color-seen-colors-table/pour-water-color-seen-colors/run-n100
steps: 2800
augment: true
task_balance: tasks
seed: 0
resume: true
trust_checkpoint: false
stop_at: null
train_minutes: 40
time_limit_min: null
log_every: 10
logger:
- tensorboard
val_every: 560
save_every: 560
device: auto
threads: 2
optim:
  weight_decay: 0.0
  grad_clip: null
  step_in_backward: auto
  moments: fp32
  lr: 0.0005
  schedule: cosine
  warmup_steps: 50
log_level: WARNING
batch_size: 8
