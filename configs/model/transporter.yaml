# Transporter-only (Zeng et al. 2020; CLIPort's "Transporter-only" baseline): the spatial stream on
# RGB-D alone, no language and no CLIP. Otherwise as cliport.yaml.
name: transporter
init_seed: 0                 # seeds every initialisation (frozen random encoders included)
precision: fp32              # fp32 | bf16 (autocast for the conv streams; correlation, heads, losses stay fp32)
streams: [spatial]          # spatial stream only
lateral: false               # no semantic stream to feed
skip: false                  # no CLIP
norm: none                   # none (CLIPort's batchnorm: False) | batch | group, in every trainable block
spatial:
  widths: [64, 128, 256, 512, 1024]          # stem/level 0 at 1x, then one stride-2 level each (to 1/16)
  decoder_widths: [512, 256, 128, 64, 32]    # back up to 1x; the maps entering them are the laterals
  head_width: 16                             # bottleneck width of the output head
fusion:
  language: mult             # sentence -> semantic decoder: mult | add | max | concat | film
  attention: add             # attention streams: add | mult | max | concat
  transport: concat          # transport streams (CLIPort's "conv": concat, ReLU, 1x1 conv)
  language_input: 0          # one-stream models: sentence-matched per-pixel maps added to the input (LanguageMatch)
  language_roles: 0          # k learned queries pooling the instruction's token states, appended to its embedding (LanguageRoles; minilm / transformers)
n_rotations: null            # null: the mode's n_rotations (yaw bins, transport rotations; CLIPort: 36)
crop_size: 64                # transport query crop (pixels, even)
transport:
  kernel_dim: 3              # correlated channels (CLIPort: 3; one key map serves every 6-DoF step, more helps there)
  correlation: fft           # fft | unfold | conv (CLIPort's F.conv2d; slow backward)
  query_rotation: input      # input (exact, CLIPort) | features (APPROXIMATION: rotate query features)
  query_microbatch: null     # training: the query network on at most this many crops at a time, recomputed in backward (exact; less memory, slower)
  query_frame: world         # world (Transporter: rotation = yaw change) | gripper (crop turned by the pick's yaw; rotation = the place's yaw)
heads:
  pick_yaw: true             # keypoint-0 yaw bins from the attention map (a parallel gripper needs it)
  pick_yaw_crop: 0           # odd side in cells: add RotatedYaw's scores of the pick's crop turned by each bin (0: off)
  z: true                    # 6-DoF only: height regression
  z_from: height             # height: an offset from the heightmap at the cell | table: metres above z_min
  roll_pitch: true           # 6-DoF only: roll and pitch bins
  roll_pitch_bins: null      # null: the mode's roll_pitch_bins (must equal it if set)
  gripper: true              # 6-DoF only: gripper closed/open
  stop: true                 # 6-DoF only: learned end of sequence
  feature_dim: 16            # head channels added to the attention / transport outputs
  hidden: 128
max_keypoints: null          # null: the mode's max_keypoints (planar: 2)
input:
  blank_image: false         # language-only ablation: zero RGB-D
  blank_instruction: false   # vision-only ablation: empty instruction
loss_weights: {attention: 1.0, pick_yaw: 1.0, transport: 1.0, z: 1.0, roll: 1.0, pitch: 1.0, gripper: 1.0, stop: 1.0}
