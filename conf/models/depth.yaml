# @package _global_
# Depth only (Table 1): a deep ELM, n_layers ELM-AE layers + the ridge readout, on the 576 depth features.
models:
  depth:
    _target_: mmdelm.models.DeepELM
    inputs: [depth]
    name: depth                     # stack name, for seeding: its first k1 layers are MM-DELM's depth branch
    n_hidden: ${common.n_hidden}
    n_layers: ${common.n_layers}
    lam: ${common.lam}
    lam_ae: ${common.lam_ae}
    dtype: ${common.dtype}
    random_state: ${common.random_state}
legend:
  depth: {label: Depth, colour: "#009E73", paper_accuracy: 90.52}
