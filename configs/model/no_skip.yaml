# Ablation "two-stream CLIP-Transporter w/o skips": the semantic decoder does not receive CLIP's
# intermediate-layer skips (only the pre-pool map). Otherwise as cliport.yaml.
defaults:
  - cliport
  - _self_
name: no_skip
skip: false                  # ablated: no CLIP skip connections
