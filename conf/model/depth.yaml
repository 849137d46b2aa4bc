# Depth only: a deep ELM (n_layers ELM-AE layers + ELM classifier) on the 576 depth features.
defaults:
  - _common
  - _self_
name: depth
