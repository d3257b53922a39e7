# Sentence-encoder ablation (CLIPort's "RN50-BERT"): CLIP RN50 image tower with a BERT-family
# sentence encoder instead of CLIP's text tower. Default: the offline MiniLM package
# (all-MiniLM-L6-v2, 384-d); for a BERT/DistilBERT use encoder: transformers, weights: <hub id or folder>.
defaults:
  - cliport
  - _self_
name: rn50_bert
language:
  encoder: minilm
  weights: null              # minilm ships its weights; transformers: hub id or folder
