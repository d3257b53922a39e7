# @package _global_
# The recipe for a 2-core CPU and an hour (docs/experiments.md, "Policies trained on 2 CPU cores"): batch 8, and a
# larger learning rate decayed over the run, for a run of a few thousand steps instead of 200k.
batch_size: 8
optim:
  lr: 5.0e-4
  schedule: cosine
  warmup_steps: 50
