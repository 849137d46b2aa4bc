# Per-input ELM-AE stacks, fitted per fold on that fold's training rectangles only. Each entry is
# its own DVC params dependency: changing encode.depth reruns the depth branch, not the RGB one.
# Defaults follow the shared model hyper-parameters.
inputs: [rgb, depth, concat]  # which inputs a direct run encodes (dvc.yaml runs one per stage)
rgb:     # MM-DELM's RGB branch; the RGB-only network continues it (stages.classify)
  n_layers: ${model.k1}
  n_hidden: ${model.n_hidden}
  lam: ${model.lam_ae}
  dtype: ${model.dtype}
  random_state: ${model.random_state}
depth:   # MM-DELM's depth branch; the depth-only network continues it
  n_layers: ${model.k1}
  n_hidden: ${model.n_hidden}
  lam: ${model.lam_ae}
  dtype: ${model.dtype}
  random_state: ${model.random_state}
concat:  # the shallow-fusion network's stack on the concatenated features (Fig. 3)
  n_layers: ${model.n_layers}
  n_hidden: ${model.n_hidden}
  lam: ${model.lam_ae}
  dtype: ${model.dtype}
  random_state: ${model.random_state}
