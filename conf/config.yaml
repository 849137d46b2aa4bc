# Primary Hydra config. `dvc repro` reads params.yaml, which is exactly what this composes to
# (tests/test_config.py checks it; `dvc exp run -S key=value` recomposes it from here).
defaults:
  - paths: default
  - data: synthetic
  - patches: default
  - splits: default
  - contact_sheet: default
  - model: mm_delm
  - evaluate: default
  - sweep: default
  - regime: default
  - detect: default
  - scorer: default
  - report: default
  - _self_

hydra:
  job:
    chdir: false
