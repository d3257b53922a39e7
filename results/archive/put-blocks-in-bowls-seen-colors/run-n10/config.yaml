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
  pick_depth: 0.02
  place_clearance: 0.05
  min_z: 0.01
  window: 1
model:
  name: cliport_cpu
  init_seed: 0
  precision: fp32
  streams:
  - spatial
  - semantic
  lateral: true
  skip: true
  norm: none
  spatial:
    widths:
    - 16
    - 32
    - 64
    - 128
    - 256
    decoder_widths:
    - 128
    - 64
    - 32
    - 16
    - 16
    head_width: 16
  semantic:
    backbone: clip_rn50
    weights: random
    freeze: true
    decoder_widths:
    - 256
    - 128
    - 64
    - 32
    - 16
    - 16
    - 16
    config: {}
  language:
    encoder: minilm
    weights: null
    freeze: true
    config: {}
  fusion:
    language: mult
    attention: add
    transport: concat
  n_rotations: null
  crop_size: 32
  transport:
    kernel_dim: 3
    correlation: fft
    query_rotation: input
  heads:
    pick_yaw: true
    z: true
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
task: put-blocks-in-bowls-seen-colors
n_demos: 10
n_val_demos: 5
data_dir: /work/exp2/data
run_dir: /work/exp2/run-n10
steps: 100000
batch_size: 1
augment: true
seed: 0
resume: false
stop_at: null
time_limit_min: 45
log_every: 10
val_every: 300
save_every: 300
device: auto
threads: 1
optim:
  lr: 0.0001
  weight_decay: 0.0
  schedule: constant
  warmup_steps: 0
  grad_clip: null
