# RGB only: a deep ELM (n_layers ELM-AE layers + ELM classifier) on the 1728 YUV features.
defaults:
  - _common
  - _self_
name: rgb
