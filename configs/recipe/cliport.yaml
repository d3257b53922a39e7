# @package _global_
# CLIPort's training recipe: batch 1, Adam(W) at a constant 1e-4 (its 200k GPU steps).
batch_size: 1
optim:
  lr: 1.0e-4
  schedule: constant  # constant | cosine
  warmup_steps: 0
