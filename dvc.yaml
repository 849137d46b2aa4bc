# download -> patches -> splits -> cross-validation of the Table 1 models -> table1
# -> sensitivity sweeps -> report. Each stage is `python -m stages.<name>` on params.yaml
# (conf/ composed by Hydra; `dvc exp run -S` recomposes it) and lists the params it reads and, as
# its first deps, every project file it imports (written by `python -m stages.dvcyaml`; run it
# after changing imports). tests/stages/test_dvc_deps.py checks both.
vars:
  - hydra: >-
      --config-dir=. --config-name=params hydra.run.dir=. hydra.output_subdir=null
      hydra/job_logging=stdout hydra/hydra_logging=none

stages:
  download:
    cmd: python -m stages.download ${hydra}
    deps:
      # code: the import closure of its cmd (python -m stages.dvcyaml writes these)
      - stages/__init__.py
      - stages/_app.py
      - stages/download.py
      - src/mmdelm/__init__.py
      - src/mmdelm/checks.py
      - src/mmdelm/config.py
      - src/mmdelm/data/__init__.py
      - src/mmdelm/data/cornell.py
      - src/mmdelm/data/download/__init__.py
      - src/mmdelm/data/download/archive.py
      - src/mmdelm/data/download/errors.py
      - src/mmdelm/data/download/http.py
      - src/mmdelm/data/download/layout.py
      - src/mmdelm/data/download/prepare.py
      - src/mmdelm/exactmath.py
      - src/mmdelm/geometry.py
      - src/mmdelm/io.py
      - src/mmdelm/legend.py
      - src/mmdelm/synthetic/__init__.py
      - src/mmdelm/synthetic/config.py
      - src/mmdelm/synthetic/dataset.py
      - src/mmdelm/synthetic/grasps.py
      - src/mmdelm/synthetic/objects.py
      - src/mmdelm/synthetic/oracle.py
      - src/mmdelm/synthetic/scene.py
    params:
      - data
    outs:
      - ${paths.raw}
      - ${paths.metrics}/download.json:
          cache: false

  contact_sheet:
    cmd: python -m stages.contact_sheet ${hydra}
    deps:
      # code: the import closure of its cmd (python -m stages.dvcyaml writes these)
      - stages/__init__.py
      - stages/_app.py
      - stages/contact_sheet.py
      - src/mmdelm/__init__.py
      - src/mmdelm/checks.py
      - src/mmdelm/config.py
      - src/mmdelm/data/__init__.py
      - src/mmdelm/data/cornell.py
      - src/mmdelm/exactmath.py
      - src/mmdelm/geometry.py
      - src/mmdelm/io.py
      - src/mmdelm/legend.py
      - src/mmdelm/report/__init__.py
      - src/mmdelm/report/contact_sheet.py
      - ${paths.raw}
      - ${paths.cornell_real}
    params:
      - contact_sheet
      - data.source   # the panels' labels
    outs:
      - ${paths.figures}/contact_sheet.png:
          cache: false

  patches:
    cmd: python -m stages.patches ${hydra}
    deps:
      # code: the import closure of its cmd (python -m stages.dvcyaml writes these)
      - stages/__init__.py
      - stages/_app.py
      - stages/patches.py
      - src/mmdelm/__init__.py
      - src/mmdelm/checks.py
      - src/mmdelm/config.py
      - src/mmdelm/data/__init__.py
      - src/mmdelm/data/cornell.py
      - src/mmdelm/exactmath.py
      - src/mmdelm/features/__init__.py
      - src/mmdelm/features/dataset.py
      - src/mmdelm/features/patches.py
      - src/mmdelm/geometry.py
      - src/mmdelm/io.py
      - src/mmdelm/legend.py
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
      # code: the import closure of its cmd (python -m stages.dvcyaml writes these)
      - stages/__init__.py
      - stages/_app.py
      - stages/splits.py
      - src/mmdelm/__init__.py
      - src/mmdelm/checks.py
      - src/mmdelm/config.py
      - src/mmdelm/data/__init__.py
      - src/mmdelm/data/cornell.py
      - src/mmdelm/evaluation/__init__.py
      - src/mmdelm/evaluation/splits.py
      - src/mmdelm/exactmath.py
      - src/mmdelm/features/__init__.py
      - src/mmdelm/features/dataset.py
      - src/mmdelm/features/patches.py
      - src/mmdelm/geometry.py
      - src/mmdelm/io.py
      - src/mmdelm/legend.py
      - ${paths.patches}
    params:
      - splits
    outs:
      - ${paths.splits}
      - ${paths.metrics}/splits.json:
          cache: false

  # Every model of `models` (one conf/models/<name>.yaml each; Table 1's rows), fitted together
  # fold by fold so that shared pieces are computed once. A stage that builds models from their
  # `_target_` depends on the whole src/mmdelm/models/ folder, where model classes live, and on
  # the `models` node (or the one model it reads); tests/stages/test_dvc_deps.py checks every stage's
  # params against what its module reads.
  cv:
    cmd: python -m stages.cv ${hydra}
    deps:
      # code: the import closure of its cmd (python -m stages.dvcyaml writes these)
      - stages/__init__.py
      - stages/_app.py
      - stages/_compute.py
      - stages/_models.py
      - stages/cv.py
      - src/mmdelm/__init__.py
      - src/mmdelm/checks.py
      - src/mmdelm/config.py
      - src/mmdelm/data/__init__.py
      - src/mmdelm/data/cornell.py
      - src/mmdelm/evaluation/__init__.py
      - src/mmdelm/evaluation/crossval.py
      - src/mmdelm/evaluation/splits.py
      - src/mmdelm/exactmath.py
      - src/mmdelm/features/__init__.py
      - src/mmdelm/features/dataset.py
      - src/mmdelm/features/patches.py
      - src/mmdelm/geometry.py
      - src/mmdelm/io.py
      - src/mmdelm/legend.py
      - src/mmdelm/models
      - src/mmdelm/profiling.py
      - ${paths.patches}
      - ${paths.splits}
    params:
      - models
      - evaluate
      - scorer.model
    outs:
      - ${paths.predictions}   # no timing in it: a rerun writes the same bytes
      - ${paths.fold_models}   # scorer.model of each fold, reused by the detection evaluation
      - ${paths.metrics}/cv_seconds.json:   # each fold's fit and predict seconds (Table 1's columns)
          cache: false
    metrics:
      - ${paths.metrics}/cv.json:
          cache: false

  table1:
    cmd: python -m stages.table1 ${hydra}
    deps:
      # code: the import closure of its cmd (python -m stages.dvcyaml writes these)
      - stages/__init__.py
      - stages/_app.py
      - stages/table1.py
      - src/mmdelm/__init__.py
      - src/mmdelm/checks.py
      - src/mmdelm/config.py
      - src/mmdelm/data/__init__.py
      - src/mmdelm/data/cornell.py
      - src/mmdelm/evaluation/__init__.py
      - src/mmdelm/evaluation/results.py
      - src/mmdelm/evaluation/splits.py
      - src/mmdelm/evaluation/sweep_analysis.py
      - src/mmdelm/evaluation/table1.py
      - src/mmdelm/exactmath.py
      - src/mmdelm/features/__init__.py
      - src/mmdelm/features/dataset.py
      - src/mmdelm/features/patches.py
      - src/mmdelm/geometry.py
      - src/mmdelm/io.py
      - src/mmdelm/legend.py
      - ${paths.patches}
      - ${paths.splits}
      - ${paths.predictions}
      - ${paths.metrics}/cv_seconds.json
      - ${paths.metrics}/download.json
    params:
      - legend   # the rows' labels and the paper's numbers
    outs:
      - ${paths.reports}/table1.md:
          cache: false
      - ${paths.metrics}/table1_folds.csv:
          cache: false
    metrics:
      - ${paths.metrics}/table1.json:
          cache: false

  # The swept model's node (its n_hidden says which grid column Table 1's fold models encode,
  # lam_scope=classifier; the grid sets n_hidden and lambda itself).
  sweep:
    cmd: python -m stages.sweep ${hydra}
    deps:
      # code: the import closure of its cmd (python -m stages.dvcyaml writes these)
      - stages/__init__.py
      - stages/_app.py
      - stages/_compute.py
      - stages/_models.py
      - stages/sweep.py
      - src/mmdelm/__init__.py
      - src/mmdelm/checks.py
      - src/mmdelm/config.py
      - src/mmdelm/data/__init__.py
      - src/mmdelm/data/cornell.py
      - src/mmdelm/evaluation/__init__.py
      - src/mmdelm/evaluation/crossval.py
      - src/mmdelm/evaluation/results.py
      - src/mmdelm/evaluation/splits.py
      - src/mmdelm/evaluation/sweep.py
      - src/mmdelm/evaluation/sweep_analysis.py
      - src/mmdelm/evaluation/table1.py
      - src/mmdelm/exactmath.py
      - src/mmdelm/features/__init__.py
      - src/mmdelm/features/dataset.py
      - src/mmdelm/features/patches.py
      - src/mmdelm/geometry.py
      - src/mmdelm/io.py
      - src/mmdelm/legend.py
      - src/mmdelm/models
      - src/mmdelm/profiling.py
      - ${paths.patches}
      - ${paths.splits}
      - ${paths.predictions}   # Table 1's point of the swept model is reused, not refitted
      - ${paths.fold_models}   # (lam_scope=classifier: its encoders too)
    params:
      - sweep.model
      - sweep.n_hidden
      - sweep.lam
      - sweep.lam_scope
      - sweep.split
      - models.${sweep.model}
      - scorer.model   # whose fold models cv keeps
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
      # code: the import closure of its cmd (python -m stages.dvcyaml writes these)
      - stages/__init__.py
      - stages/_app.py
      - stages/_checked.py
      - stages/_compute.py
      - stages/_models.py
      - stages/detection.py
      - src/mmdelm/__init__.py
      - src/mmdelm/checks.py
      - src/mmdelm/config.py
      - src/mmdelm/data/__init__.py
      - src/mmdelm/data/cornell.py
      - src/mmdelm/detection/__init__.py
      - src/mmdelm/detection/candidates.py
      - src/mmdelm/detection/detector.py
      - src/mmdelm/detection/ranker.py
      - src/mmdelm/detection/region.py
      - src/mmdelm/detection/scoring.py
      - src/mmdelm/detection/settings.py
      - src/mmdelm/evaluation/__init__.py
      - src/mmdelm/evaluation/crossval.py
      - src/mmdelm/evaluation/detection.py
      - src/mmdelm/evaluation/detection_cv.py
      - src/mmdelm/evaluation/splits.py
      - src/mmdelm/exactmath.py
      - src/mmdelm/features/__init__.py
      - src/mmdelm/features/dataset.py
      - src/mmdelm/features/patches.py
      - src/mmdelm/geometry.py
      - src/mmdelm/io.py
      - src/mmdelm/legend.py
      - src/mmdelm/models
      - src/mmdelm/profiling.py
      - src/mmdelm/synthetic/__init__.py
      - src/mmdelm/synthetic/config.py
      - src/mmdelm/synthetic/dataset.py
      - src/mmdelm/synthetic/grasps.py
      - src/mmdelm/synthetic/objects.py
      - src/mmdelm/synthetic/oracle.py
      - src/mmdelm/synthetic/scene.py
      - ${paths.raw}
      - ${paths.patches}
      - ${paths.splits}
      - ${paths.fold_models}
    params:
      - detect
      - scorer
      - evaluate
      - data.source   # Table 2's title
      - patches.size
      - patches.depth_outlier_sigma
      - patches.depth_std_floor
      - models   # scorer.prune and scorer.prefilter may be null, which DVC cannot template into models.${...}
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
      # code: the import closure of its cmd (python -m stages.dvcyaml writes these)
      - stages/__init__.py
      - stages/_app.py
      - stages/_checked.py
      - stages/_compute.py
      - stages/_models.py
      - stages/ship.py
      - src/mmdelm/__init__.py
      - src/mmdelm/checks.py
      - src/mmdelm/config.py
      - src/mmdelm/data/__init__.py
      - src/mmdelm/data/cornell.py
      - src/mmdelm/detection/__init__.py
      - src/mmdelm/detection/candidates.py
      - src/mmdelm/detection/detector.py
      - src/mmdelm/detection/ranker.py
      - src/mmdelm/detection/region.py
      - src/mmdelm/detection/scoring.py
      - src/mmdelm/detection/settings.py
      - src/mmdelm/evaluation/__init__.py
      - src/mmdelm/evaluation/crossval.py
      - src/mmdelm/evaluation/detection.py
      - src/mmdelm/evaluation/detection_cv.py
      - src/mmdelm/exactmath.py
      - src/mmdelm/features/__init__.py
      - src/mmdelm/features/dataset.py
      - src/mmdelm/features/patches.py
      - src/mmdelm/geometry.py
      - src/mmdelm/io.py
      - src/mmdelm/legend.py
      - src/mmdelm/models
      - src/mmdelm/profiling.py
      - src/mmdelm/shipping.py
      - ${paths.raw}   # the ranker is mined from the images
      - ${paths.patches}
      - ${paths.metrics}/download.json
    params:
      - scorer
      - detect
      - patches
      - models   # (as detection)
    outs:
      - ${paths.model}
    metrics:
      - ${paths.metrics}/ship.json:
          cache: false

  # `mmdelm predict` on the real samples with depth (a qualitative look, in the report).
  predict_real:
    cmd: python -m stages.predict_real ${hydra}
    deps:
      # code: the import closure of its cmd (python -m stages.dvcyaml writes these)
      - stages/__init__.py
      - stages/_app.py
      - stages/predict_real.py
      - src/mmdelm/__init__.py
      - src/mmdelm/checks.py
      - src/mmdelm/config.py
      - src/mmdelm/data/__init__.py
      - src/mmdelm/data/cornell.py
      - src/mmdelm/detection/__init__.py
      - src/mmdelm/detection/candidates.py
      - src/mmdelm/detection/detector.py
      - src/mmdelm/detection/ranker.py
      - src/mmdelm/detection/region.py
      - src/mmdelm/detection/scoring.py
      - src/mmdelm/detection/settings.py
      - src/mmdelm/evaluation/__init__.py
      - src/mmdelm/evaluation/crossval.py
      - src/mmdelm/evaluation/detection.py
      - src/mmdelm/evaluation/detection_cv.py
      - src/mmdelm/exactmath.py
      - src/mmdelm/features/__init__.py
      - src/mmdelm/features/dataset.py
      - src/mmdelm/features/patches.py
      - src/mmdelm/geometry.py
      - src/mmdelm/io.py
      - src/mmdelm/legend.py
      - src/mmdelm/models
      - src/mmdelm/predict.py
      - src/mmdelm/profiling.py
      - src/mmdelm/shipping.py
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
      # code: the import closure of its cmd (python -m stages.dvcyaml writes these)
      - stages/__init__.py
      - stages/_app.py
      - stages/_compute.py
      - stages/_models.py
      - stages/regime.py
      - src/mmdelm/__init__.py
      - src/mmdelm/checks.py
      - src/mmdelm/config.py
      - src/mmdelm/data/__init__.py
      - src/mmdelm/data/cornell.py
      - src/mmdelm/evaluation/__init__.py
      - src/mmdelm/evaluation/crossval.py
      - src/mmdelm/evaluation/regime.py
      - src/mmdelm/evaluation/results.py
      - src/mmdelm/evaluation/splits.py
      - src/mmdelm/evaluation/sweep.py
      - src/mmdelm/evaluation/sweep_analysis.py
      - src/mmdelm/evaluation/table1.py
      - src/mmdelm/exactmath.py
      - src/mmdelm/features/__init__.py
      - src/mmdelm/features/dataset.py
      - src/mmdelm/features/patches.py
      - src/mmdelm/geometry.py
      - src/mmdelm/io.py
      - src/mmdelm/legend.py
      - src/mmdelm/models
      - src/mmdelm/profiling.py
      - ${paths.patches}
    params:
      - regime
      - splits
      - models.${regime.model}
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
      # code: the import closure of its cmd (python -m stages.dvcyaml writes these)
      - stages/__init__.py
      - stages/_app.py
      - stages/_checked.py
      - stages/report.py
      - src/mmdelm/__init__.py
      - src/mmdelm/checks.py
      - src/mmdelm/config.py
      - src/mmdelm/data/__init__.py
      - src/mmdelm/data/cornell.py
      - src/mmdelm/detection/__init__.py
      - src/mmdelm/detection/candidates.py
      - src/mmdelm/detection/detector.py
      - src/mmdelm/detection/region.py
      - src/mmdelm/detection/scoring.py
      - src/mmdelm/detection/settings.py
      - src/mmdelm/evaluation/__init__.py
      - src/mmdelm/evaluation/regime.py
      - src/mmdelm/evaluation/results.py
      - src/mmdelm/evaluation/splits.py
      - src/mmdelm/evaluation/sweep_analysis.py
      - src/mmdelm/evaluation/table1.py
      - src/mmdelm/exactmath.py
      - src/mmdelm/features/__init__.py
      - src/mmdelm/features/dataset.py
      - src/mmdelm/features/patches.py
      - src/mmdelm/geometry.py
      - src/mmdelm/io.py
      - src/mmdelm/legend.py
      - src/mmdelm/models
      - src/mmdelm/profiling.py
      - src/mmdelm/report/__init__.py
      - src/mmdelm/report/figures/__init__.py
      - src/mmdelm/report/figures/bars.py
      - src/mmdelm/report/figures/detections.py
      - src/mmdelm/report/figures/failures.py
      - src/mmdelm/report/figures/fig10.py
      - src/mmdelm/report/figures/fig11_12.py
      - src/mmdelm/report/figures/fig9_verdicts.py
      - src/mmdelm/report/figures/regime.py
      - src/mmdelm/report/figures/style.py
      - src/mmdelm/report/figures/table1.py
      - src/mmdelm/report/figures/timings.py
      - src/mmdelm/report/index.py
      - src/mmdelm/report/provenance.py
      - ${paths.metrics}/table1_folds.csv
      - ${paths.metrics}/download.json
      - ${paths.metrics}/sweep.csv
      - ${paths.metrics}/regime.csv
      - ${paths.metrics}/detection.json
      - ${paths.ggcnn_results}
      - ${paths.metrics}/detection_images.csv
      - ${paths.reports}/table2.md
      - ${paths.reports}/predict
      - ${paths.figures}/contact_sheet.png   # linked from index.md
      - ${paths.predictions}
      - ${paths.patches}
      - ${paths.splits}
      - ${paths.raw}
    params:
      - report.n_verdict_images
      - report.n_detection_images
      - report.n_failure_images
      - data
      - patches
      - splits
      - common
      - models
      - legend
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
      - ${paths.figures}/failures.png:
          cache: false
      - ${paths.figures}/failures.svg:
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
