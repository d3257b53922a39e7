# Vision-only ablation (VLMbench's 6D-CLIPort variants): the instruction is replaced by the empty
# string, so only the image informs the prediction. Otherwise as cliport.yaml.
defaults:
  - cliport
  - _self_
name: vision_only
input:
  blank_instruction: true    # ablated: empty instruction
