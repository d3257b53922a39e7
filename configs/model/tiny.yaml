# A few-channel CLIPort for tests and CI: same code paths as `cliport`, random frozen encoders.
defaults:
  - cliport
  - _self_
name: tiny
semantic:
  weights: random
  decoder_widths: [32, 16, 16, 8, 8, 8, 8]
language:
  weights: random
spatial:
  widths: [8, 8, 16, 16, 32]
  decoder_widths: [16, 16, 8, 8, 8]
  head_width: 8
heads:
  feature_dim: 4
  hidden: 16
crop_size: 32                # the smallest crop CLIP RN50 accepts (stride 32)
