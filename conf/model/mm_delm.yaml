# Proposed MM-DELM (Fig. 4, Algorithm 1): k1 layers per modality, concatenation, k2 shared layers.
defaults:
  - _common
  - _self_
name: mm_delm
