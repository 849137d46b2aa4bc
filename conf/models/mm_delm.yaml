# @package _global_
# Proposed MM-DELM (Fig. 4, Algorithm 1): k1 ELM-AE layers per modality, concatenation, k2 shared layers.
models:
  mm_delm:
    _target_: mmdelm.models.MMDELM
    inputs: [rgb, depth]
    n_hidden: ${common.n_hidden}
    k1: 2                           # ELM-AE layers per modality
    k2: 2                           # shared ELM-AE layers after fusion
    lam: ${common.lam}
    lam_ae: ${common.lam_ae}
    dtype: ${common.dtype}
    random_state: ${common.random_state}
legend:
  mm_delm: {label: Proposed method (MM-DELM), colour: "#0072B2", paper_accuracy: 92.58}
