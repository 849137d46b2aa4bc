# Shallow fusion (Fig. 3): n_layers ELM-AE layers on the concatenated 2304 features.
defaults:
  - _common
  - _self_
name: shallow_fusion
