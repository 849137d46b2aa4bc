# download -> patches -> splits -> per-modality encoding -> fusion -> classification -> table1
# -> sensitivity sweeps -> report. Each stage is `python -m stages.<name>` on params.yaml
# (the composed conf/), and depends only on its own params group.
vars:
  - hydra: >-
      --config-dir=. --config-name=params hydra.run.dir=. hydra.output_subdir=null
      hydra/job_logging=stdout hydra/hydra_logging=none

stages:
  download:
    cmd: python -m stages.download ${hydra}
    deps:
      - stages/download.py
      - src/mmdelm/data
    params:
      - data
    outs:
      - ${paths.raw}
      - ${paths.metrics}/download.json:
          cache: false

  contact_sheet:
    cmd: python -m stages.contact_sheet ${hydra}
    deps:
      - stages/contact_sheet.py
      - src/mmdelm/report/contact_sheet.py
      - ${paths.raw}
    params:
      - contact_sheet
    outs:
      - ${paths.figures}/contact_sheet.png:
          cache: false

  patches:
    cmd: python -m stages.patches ${hydra}
    deps:
      - stages/patches.py
      - src/mmdelm/features
      - src/mmdelm/data/cornell.py
      - ${paths.raw}
    params:
      - patches
    outs:
      - ${paths.patches}
    metrics:
      - ${paths.metrics}/patches.json:
          cache: false

  splits:
    cmd: python -m stages.splits ${hydra}
    deps:
      - stages/splits.py
      - src/mmdelm/evaluation/splits.py
      - ${paths.patches}
    params:
      - splits
    outs:
      - ${paths.splits}
      - ${paths.metrics}/splits.json:
          cache: false

  encode:
    matrix:
      input: [rgb, depth, concat]
    cmd: python -m stages.encode "encode.inputs=[${item.input}]" ${hydra}
    deps:
      - stages/encode.py
      - src/mmdelm/models
      - src/mmdelm/evaluation/staged.py
      - ${paths.patches}
      - ${paths.splits}
    params:
      - encode.${item.input}
      - evaluate
    outs:
      - ${paths.encodings}/${item.input}.npz

  fuse:
    cmd: python -m stages.fuse ${hydra}
    deps:
      - stages/fuse.py
      - src/mmdelm/models
      - src/mmdelm/evaluation/staged.py
      - ${paths.encodings}/rgb.npz
      - ${paths.encodings}/depth.npz
    params:
      - fuse
      - evaluate
    outs:
      - ${paths.fused}

  classify:
    cmd: python -m stages.classify ${hydra}
    deps:
      - stages/classify.py
      - src/mmdelm/models
      - src/mmdelm/evaluation/staged.py
      - ${paths.patches}
      - ${paths.splits}
      - ${paths.encodings}/rgb.npz
      - ${paths.encodings}/depth.npz
      - ${paths.encodings}/concat.npz
      - ${paths.fused}
    params:
      - classify
      - evaluate
      - encode.rgb.n_layers
      - encode.depth.n_layers
    outs:
      - ${paths.predictions}

  table1:
    cmd: python -m stages.table1 ${hydra}
    deps:
      - stages/table1.py
      - src/mmdelm/evaluation
      - ${paths.patches}
      - ${paths.splits}
      - ${paths.predictions}
      - ${paths.metrics}/download.json
    params:
      - evaluate
      - classify.n_hidden
      - classify.lam
      - classify.lam_ae
    outs:
      - ${paths.reports}/table1.md:
          cache: false
      - ${paths.metrics}/table1_folds.csv:
          cache: false
    metrics:
      - ${paths.metrics}/table1.json:
          cache: false

  sweep:
    cmd: python -m stages.sweep ${hydra}
    deps:
      - stages/sweep.py
      - src/mmdelm/models
      - src/mmdelm/evaluation/sweep.py
      - src/mmdelm/evaluation/staged.py
      - ${paths.patches}
      - ${paths.splits}
    params:
      - sweep
      - model
    outs:
      # one cached row per (grid point, fold); kept between runs so only new points are computed
      - ${paths.sweep_cache}:
          persist: true
          cache: false
      - ${paths.metrics}/sweep.csv:
          cache: false
