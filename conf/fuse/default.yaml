# MM-DELM's shared ELM-AE layers on the joined RGB and depth codes (eqs. 10-11).
n_layers: ${model.k2}
n_hidden: ${model.n_hidden}
lam: ${model.lam_ae}
dtype: ${model.dtype}
random_state: ${model.random_state}
