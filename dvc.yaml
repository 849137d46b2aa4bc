# download -> patches -> splits -> cross-validation of the Table 1 models -> table1
# -> sensitivity sweeps -> report. Each stage is `python -m stages.<name>` on params.yaml
# (conf/ composed by Hydra; `dvc exp run -S` recomposes it) and lists the params it reads.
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
      - src/mmdelm/synthetic
      - src/mmdelm/features/patches.py   # the generator labels rectangles with its geometry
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
      - src/mmdelm/data/cornell.py
      - ${paths.raw}
      - ${paths.cornell_real}
    params:
      - contact_sheet
      - paths.cornell_real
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
      # counts (images, rectangles, skipped); not a metric of the experiment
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

  # Every registered Table 1 model (mmdelm.models.registry), fitted together fold by fold so that
  # shared pieces are computed once. params: the union of the registry entries' `keys`
  # (tests/test_pipeline_config.py checks it).
  cv:
    cmd: python -m stages.cv ${hydra}
    deps:
      - stages/cv.py
      - src/mmdelm/models
      - src/mmdelm/evaluation/staged.py
      - ${paths.patches}
      - ${paths.splits}
    params:
      - model.n_hidden
      - model.lam
      - model.lam_ae
      - model.k1
      - model.k2
      - model.n_layers
      - model.dtype
      - model.random_state
      - evaluate
      - scorer.model
    outs:
      - ${paths.predictions}
      - ${paths.fold_models}   # scorer.model of each fold, reused by the detection evaluation
    metrics:
      - ${paths.metrics}/cv.json:
          cache: false

  table1:
    cmd: python -m stages.table1 ${hydra}
    deps:
      - stages/table1.py
      - src/mmdelm/evaluation/results.py
      - src/mmdelm/evaluation/table1.py
      - src/mmdelm/models/registry.py
      - ${paths.patches}
      - ${paths.splits}
      - ${paths.predictions}
      - ${paths.metrics}/download.json
    outs:
      - ${paths.reports}/table1.md:
          cache: false
      - ${paths.metrics}/table1_folds.csv:
          cache: false
    metrics:
      - ${paths.metrics}/table1.json:
          cache: false

  # The grid sets n_hidden and lambda itself, so model.n_hidden and model.lam are not deps.
  sweep:
    cmd: python -m stages.sweep ${hydra}
    deps:
      - stages/sweep.py
      - src/mmdelm/models
      - src/mmdelm/evaluation
      - ${paths.patches}
      - ${paths.splits}
      - ${paths.predictions}   # Table 1's point of the swept model is reused, not refitted
      - ${paths.fold_models}   # (lam_scope=classifier: its encoders too)
    params:
      - sweep
      - model.lam_ae
      - model.k1
      - model.k2
      - model.n_layers
      - model.dtype
      - model.random_state
    outs:
      # One row per (grid point, fold), keyed by a hash of everything that determines it. DVC
      # caches it (and restores it in temporary and queued experiments); persist: the stage adds
      # to it instead of starting empty, so only new grid points are computed.
      - ${paths.sweep_cache}:
          persist: true
      - ${paths.metrics}/sweep.csv:
          cache: false
    metrics:
      - ${paths.metrics}/sweep.json:
          cache: false

  # Grasp detection on each fold's test images with the fold's model saved by cv (Table 2).
  detection:
    cmd: python -m stages.detection ${hydra}
    deps:
      - stages/detection.py
      - src/mmdelm/detection
      - src/mmdelm/evaluation/detection.py
      - src/mmdelm/evaluation/detection_cv.py
      - src/mmdelm/data/cornell.py
      - src/mmdelm/features/patches.py
      - ${paths.raw}
      - ${paths.patches}
      - ${paths.splits}
      - ${paths.fold_models}
    params:
      - detect
      - scorer
      - evaluate
      - patches.size
      - patches.depth_outlier_sigma
      - patches.depth_std_floor
      - model.lam
      - model.lam_ae
      - model.k1
      - model.k2
      - model.n_layers
      - model.dtype
      - model.random_state
    outs:
      - ${paths.metrics}/detection_images.csv:
          cache: false
      - ${paths.reports}/table2.md:
          cache: false
    metrics:
      - ${paths.metrics}/detection.json:
          cache: false

  # The detection's scoring models fitted on every rectangle, shipped for `mmdelm predict`.
  ship:
    cmd: python -m stages.ship ${hydra}
    deps:
      - stages/ship.py
      - src/mmdelm/models
      - src/mmdelm/predict.py
      - src/mmdelm/detection/settings.py
      - ${paths.patches}
      - ${paths.metrics}/download.json
    params:
      - scorer
      - detect
      - patches
      - model.n_hidden
      - model.lam
      - model.lam_ae
      - model.k1
      - model.k2
      - model.n_layers
      - model.dtype
      - model.random_state
    outs:
      - ${paths.model}
    metrics:
      - ${paths.metrics}/ship.json:
          cache: false

  # `mmdelm predict` on the real samples with depth (a qualitative look, in the report).
  predict_real:
    cmd: python -m stages.predict_real ${hydra}
    deps:
      - stages/predict_real.py
      - src/mmdelm/predict.py
      - src/mmdelm/detection
      - ${paths.model}
      - ${paths.cornell_real}
    params:
      - scorer.model
      - report.predict_real_ids
      - report.predict_top_k
    outs:
      - ${paths.reports}/predict:
          cache: false

  # The sweep's lambda curve at one n_h on a quarter of the objects: n_h against N (report figure).
  regime:
    cmd: python -m stages.regime ${hydra}
    deps:
      - stages/regime.py
      - src/mmdelm/models
      - src/mmdelm/evaluation
      - ${paths.patches}
    params:
      - regime
      - splits
      - model.lam_ae
      - model.k1
      - model.k2
      - model.n_layers
      - model.dtype
      - model.random_state
    outs:
      - ${paths.regime_cache}:
          persist: true
      - ${paths.metrics}/regime.csv:
          cache: false
    metrics:
      - ${paths.metrics}/regime.json:
          cache: false

  report:
    cmd: python -m stages.report ${hydra}
    deps:
      - stages/report.py
      - src/mmdelm/report/figures
      - src/mmdelm/report/index.py
      - src/mmdelm/report/provenance.py
      - src/mmdelm/report/contact_sheet.py
      - src/mmdelm/evaluation/sweep_analysis.py
      - src/mmdelm/evaluation/regime.py
      - src/mmdelm/evaluation/results.py
      - src/mmdelm/evaluation/detection_cv.py
      - src/mmdelm/evaluation/table1.py
      - src/mmdelm/models/registry.py
      - ${paths.metrics}/table1_folds.csv
      - ${paths.metrics}/download.json
      - ${paths.metrics}/sweep.csv
      - ${paths.metrics}/regime.csv
      - ${paths.metrics}/detection_images.csv
      - ${paths.reports}/table2.md
      - ${paths.reports}/predict
      - ${paths.figures}/contact_sheet.png   # linked from index.md
      - ${paths.predictions}
      - ${paths.patches}
      - ${paths.splits}
      - ${paths.raw}
    params:
      - report
      - data
      - patches
      - splits
      - model
      - evaluate
      - sweep
      - regime
      - detect
      - scorer
    outs:
      - ${paths.reports}/index.md:
          cache: false
      - ${paths.reports}/plots:
          cache: false
      - ${paths.figures}/table1.png:
          cache: false
      - ${paths.figures}/table1.svg:
          cache: false
      - ${paths.figures}/timings.png:
          cache: false
      - ${paths.figures}/timings.svg:
          cache: false
      - ${paths.figures}/fig10_surface.png:
          cache: false
      - ${paths.figures}/fig10_surface.svg:
          cache: false
      - ${paths.figures}/fig10_heatmap.png:
          cache: false
      - ${paths.figures}/fig10_heatmap.svg:
          cache: false
      - ${paths.figures}/fig11.png:
          cache: false
      - ${paths.figures}/fig11.svg:
          cache: false
      - ${paths.figures}/fig12.png:
          cache: false
      - ${paths.figures}/fig12.svg:
          cache: false
      - ${paths.figures}/fig9_verdicts.png:
          cache: false
      - ${paths.figures}/fig9_verdicts.svg:
          cache: false
      - ${paths.figures}/regime.png:
          cache: false
      - ${paths.figures}/regime.svg:
          cache: false
      - ${paths.figures}/detections.png:
          cache: false
      - ${paths.figures}/detections.svg:
          cache: false

# `dvc plots show` draws the sweep curves (written by the report stage; mean over folds, %).
plots:
  - Fig. 11 - accuracy against n_h at fixed lambda:
      x: n_hidden
      y:
        reports/plots/fig11_accuracy_vs_n_hidden.csv: accuracy_mean
      x_label: number of hidden nodes n_h
      y_label: accuracy (%)
  - Fig. 12 - accuracy against lambda at fixed n_h:
      x: log10_lambda
      y:
        reports/plots/fig12_accuracy_vs_lambda.csv: accuracy_mean
      x_label: log10 lambda
      y_label: accuracy (%)
