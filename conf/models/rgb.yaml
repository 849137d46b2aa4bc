# @package _global_
# RGB only (Table 1): a deep ELM, n_layers ELM-AE layers + the ridge readout, on the 1728 YUV features.
models:
  rgb:
    _target_: mmdelm.models.DeepELM
    inputs: [rgb]
    name: rgb                       # stack name, for seeding: its first k1 layers are MM-DELM's RGB branch
    n_hidden: ${common.n_hidden}
    n_layers: ${common.n_layers}
    lam: ${common.lam}
    lam_ae: ${common.lam_ae}
    dtype: ${common.dtype}
    random_state: ${common.random_state}
legend:
  rgb: {label: RGB, colour: "#D55E00", paper_accuracy: 87.47}
