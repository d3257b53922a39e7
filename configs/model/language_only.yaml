# Language-only ablation (VLMbench's 6D-CLIPort variants): the RGB-D input is blanked (zeros), so
# only the instruction informs the prediction. Otherwise as cliport.yaml.
defaults:
  - cliport
  - _self_
name: language_only
input:
  blank_image: true          # ablated: zero RGB-D
