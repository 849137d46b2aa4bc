# Every artifact location derives from here, so a run can be pointed elsewhere (paths.data=/scratch/x).
data: data
raw: ${paths.data}/raw
download_cache: ${paths.data}/download-cache
patches: ${paths.data}/patches.npz
splits: ${paths.data}/splits.npz
predictions: ${paths.data}/predictions.npz
model: ${paths.data}/model   # the ship stage's models for `mmdelm predict` (<scorer.model>.npz)
fold_models: ${paths.data}/fold-models   # scorer.model fitted on each fold (detection reuses them)
sweep_cache: ${paths.data}/sweep-cache
regime_cache: ${paths.data}/regime-cache
reports: reports
figures: ${paths.reports}/figures
metrics: metrics
# the few real Cornell files shown by the contact sheet and read by the tests: vendored in the
# repository (see their SOURCES.md); a missing one is an error
cornell_real: tests/data/cornell-real
# GG-CNN trained and judged on the detection stage's folds and images (benchmarks/bench_ggcnn.py,
# run by hand: `make repro` does not train it); the report shows it beside Table 2
ggcnn_results: benchmarks/results_ggcnn.json
