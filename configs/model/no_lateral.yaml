# Ablation without lateral connections: the two streams meet only where their outputs are fused
# (CLIPort's non-"lat" two-stream model). Otherwise as cliport.yaml.
defaults:
  - cliport
  - _self_
name: no_lateral
lateral: false               # ablated: streams fused at the output only
