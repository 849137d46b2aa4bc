# The final ELM classifier of each Table 1 model (eqs. 12, 15), and the layers the single-modality
# networks add on top of the shared branch encodings to reach n_layers.
lam: ${model.lam}
n_layers: ${model.n_layers}
n_hidden: ${model.n_hidden}
lam_ae: ${model.lam_ae}
dtype: ${model.dtype}
random_state: ${model.random_state}
