# Semantic backbone ablation: a CLIP ViT-B/16 image and text tower through transformers instead of
# open_clip RN50. Its patch tokens from three depths form the /16, /8, /4 skip pyramid.
# Otherwise as cliport.yaml.
defaults:
  - cliport
  - _self_
name: clip_vit
semantic:
  backbone: clip_vit
  weights: openai/clip-vit-base-patch16  # hub id | local folder | random
  config: {patch_size: 16, hidden_size: 768, intermediate_size: 3072, num_hidden_layers: 12, num_attention_heads: 12}  # used with weights: random
language:
  encoder: hf_clip
  weights: openai/clip-vit-base-patch16  # hub id | local folder | random
  config: {hidden_size: 512, intermediate_size: 2048, num_hidden_layers: 12, num_attention_heads: 8, projection_dim: 512}  # used with weights: random
