# Ablation "two-stream Untrained-Sem-Transporter": the CLIP image and text towers start from random
# weights and are trained with the rest (no pretraining). Otherwise as cliport.yaml.
defaults:
  - cliport
  - _self_
name: untrained_semantic
semantic:
  weights: random            # ablated: no pretraining
  freeze: false              # trained from scratch
language:
  weights: random
  freeze: false
