# Primary Hydra config. `dvc repro` reads params.yaml, which is exactly what this composes to
# (tests/test_config.py checks it; `dvc exp run -S key=value` recomposes it from here).
defaults:
  - paths: default
  - data: synthetic
  - patches: default
  - splits: default
  - contact_sheet: default
  - common: default
  # Table 1's models, in its row order (one conf/models/<name>.yaml each); add one to a run with
  # `dvc exp run -S +models=<name>`
  - models: [rgb, depth, shallow_fusion, mm_delm]
  - evaluate: default
  - sweep: default
  - regime: default
  - detect: default
  - scorer: default
  - report: default
  - train: default
  - _self_

hydra:
  job:
    chdir: false
