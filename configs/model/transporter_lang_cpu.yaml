# The model for a 2-core CPU: one Transporter ResNet stream on RGB-D with the MiniLM sentence
# embedding fused (FiLM) into the map entering each decoder stage, as CLIPort's semantic decoder
# fuses language, and matched against every pixel for four extra input channels; no CLIP tower
# (offline its weights are random: most of cliport_cpu's compute for no semantics). Widths, crop and norm were chosen by benchmarks/bench_train.py and the learning
# experiments (docs/models.md, docs/benchmarks.md).
defaults:
  - transporter
  - _self_
name: transporter_lang_cpu
precision: auto              # bf16 (an approximation, docs/models.md; 1.3-1.4x the fp32 step) where the CPU has native bf16, else fp32 (emulated bf16: ~8x slower)
norm: none                   # GroupNorm cost 1.6x the step time (benchmarks/bench_train.py)
spatial:
  widths: [16, 32, 64, 128]      # stem/level 0 at 1x, then /2, /4, /8: full-resolution work dominates
  decoder_widths: [64, 32, 16]
  head_width: 16
language:
  encoder: minilm            # a real pretrained sentence encoder that loads offline
  weights: null
  freeze: true
  config: {}
fusion:
  language: film
  attention: add
  transport: concat
  language_input: 4          # sentence-matched input maps (LanguageMatch): put-blocks test 78.7 -> 96.0 (docs/experiments.md)
crop_size: 32
transport:
  # an approximation (docs/models.md): the query network once on an unrotated crop, its features
  # rotated; 1.2x the step with every rotated crop through it, and the 15-minute put-blocks recipe's
  # test score (docs/experiments.md)
  query_rotation: features
