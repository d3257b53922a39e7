# CLIPort at a CPU-sized width: the same two-stream architecture (frozen CLIP RN50, Transporter
# ResNet, lateral and skip connections, language fusion by product) with 1/4 of the trainable
# channels, for the learning experiments (docs/experiments.md) on a 2-core machine.
defaults:
  - cliport
  - _self_
name: cliport_cpu
semantic:
  weights: random            # no pretrained CLIP can be downloaded offline; see docs/models.md
  decoder_widths: [256, 128, 64, 32, 16, 16, 16]
language:
  encoder: minilm            # a real pretrained sentence encoder that loads offline
  weights: null
spatial:
  widths: [16, 32, 64, 128, 256]
  decoder_widths: [128, 64, 32, 16, 16]
  head_width: 16
crop_size: 32
