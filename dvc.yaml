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
