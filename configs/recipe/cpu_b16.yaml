# @package _global_
# The cpu recipe at batch 16: on the planar CPU model a sample costs 0.77x what it costs at batch 8
# (benchmarks/bench_train.py), and the learning rate grows by sqrt(2) with the batch. It trained
# put-blocks-in-bowls-seen-colors to 98.0 and open-drawer to 94% success on 50 test episodes in 15
# minutes each (docs/experiments.md, "Fifteen minutes"); the quickstart uses it.
defaults:
  - cpu
batch_size: 16
optim:
  lr: 7.0e-4
