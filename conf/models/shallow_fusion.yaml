# @package _global_
# Shallow fusion (Fig. 3): n_layers ELM-AE layers on the concatenated 2304 features, then the readout.
models:
  shallow_fusion:
    _target_: mmdelm.models.ShallowFusionELM
    inputs: [rgb, depth]
    n_hidden: ${common.n_hidden}
    n_layers: ${common.n_layers}
    lam: ${common.lam}
    lam_ae: ${common.lam_ae}
    dtype: ${common.dtype}
    random_state: ${common.random_state}
legend:
  shallow_fusion: {label: Shallow fusion, colour: "#CC79A7", paper_accuracy: 90.39}
