# CLIP-only (CLIPort's one-stream baseline): the semantic stream alone (frozen CLIP RN50 + language
# U-Net decoder on RGB), no spatial stream and so no laterals. Otherwise as cliport.yaml (its
# spatial section is inherited and unused).
defaults:
  - cliport
  - _self_
name: clip_only
streams: [semantic]          # ablated: semantic stream only
lateral: false               # no spatial stream to take laterals from
