paths:
  data: data
  raw: data/raw
  download_cache: data/download-cache
  patches: data/patches.npz
  splits: data/splits.npz
  predictions: data/predictions.npz
  model: data/model
  fold_models: data/fold-models
  sweep_cache: data/sweep-cache
  regime_cache: data/regime-cache
  reports: reports
  figures: reports/figures
  metrics: metrics
  cornell_real: tests/data/cornell-real
  ggcnn_results: benchmarks/results_ggcnn.json
data:
  limits:
    max_bytes: 68719476736
    max_members: 50000
    max_ratio: 200.0
  source: synthetic
  path: null
  urls: []
  synthetic:
    seed: 0
    n_objects: 282
    images_per_object: 3.65
    depth_format: tiff
    rectangles_per_image: 8.0
    positive_fraction: 0.655
    label_noise: 0.03
patches:
  size: 24
  depth_source: auto
  on_missing_depth: skip
  on_invalid_rectangle: skip
  depth_outlier_sigma: 4.0
  depth_std_floor: 0.005
splits:
  n_folds: 5
  seed: 0
contact_sheet:
  n_synthetic: 6
  real_ids:
  - 100
  - 312
common:
  n_hidden: 4000
  lam: 1.0
  lam_ae: 1.0
  n_layers: 4
  dtype: float32
  random_state: 0
models:
  rgb:
    _target_: mmdelm.models.DeepELM
    inputs:
    - rgb
    name: rgb
    n_hidden: 4000
    n_layers: 4
    lam: 1.0
    lam_ae: 1.0
    dtype: float32
    random_state: 0
  depth:
    _target_: mmdelm.models.DeepELM
    inputs:
    - depth
    name: depth
    n_hidden: 4000
    n_layers: 4
    lam: 1.0
    lam_ae: 1.0
    dtype: float32
    random_state: 0
  shallow_fusion:
    _target_: mmdelm.models.ShallowFusionELM
    inputs:
    - rgb
    - depth
    n_hidden: 4000
    n_layers: 4
    lam: 1.0
    lam_ae: 1.0
    dtype: float32
    random_state: 0
  mm_delm:
    _target_: mmdelm.models.MMDELM
    inputs:
    - rgb
    - depth
    n_hidden: 4000
    k1: 2
    k2: 2
    lam: 1.0
    lam_ae: 1.0
    dtype: float32
    random_state: 0
legend:
  rgb:
    label: RGB
    colour: '#D55E00'
    paper_accuracy: 87.47
  depth:
    label: Depth
    colour: '#009E73'
    paper_accuracy: 90.52
  shallow_fusion:
    label: Shallow fusion
    colour: '#CC79A7'
    paper_accuracy: 90.39
  mm_delm:
    label: Proposed method (MM-DELM)
    colour: '#0072B2'
    paper_accuracy: 92.58
evaluate:
  splits:
  - image
sweep:
  model: mm_delm
  n_hidden:
  - 500
  - 1000
  - 2000
  lam:
  - 1.0
  - 100.0
  - 10000.0
  - 1000000.0
  - 100000000.0
  - 10000000000.0
  lam_scope: all
  split: image
  fixed_lam: 1.0
  fixed_n_hidden: 2000
regime:
  model: mm_delm
  n_hidden: 2000
  lam:
  - 1.0
  - 100.0
  - 10000.0
  - 1000000.0
  - 100000000.0
  - 10000000000.0
  fraction: 0.25
  seed: 0
detect:
  surface_degree: 3
  surface_sample_px: 2000
  ransac_iterations: 500
  ransac_threshold_m: 0.02
  min_height_m: 0.006
  low_height_m: 0.001
  despeckle_px: 5
  min_component_px: 100
  max_components: 1
  drop_border_components: true
  background_threshold: 30.0
  seed: 0
  angles_deg:
  - 0.0
  - 15.0
  - 30.0
  - 45.0
  - 60.0
  - 75.0
  - 90.0
  - 105.0
  - 120.0
  - 135.0
  - 150.0
  - 165.0
  stride_px: 12
  openings_px:
  - 20
  - 40
  - 60
  - 80
  openings_from_training: true
  opening_step_px: 20
  plate_lengths_px:
  - 15
  - 30
  min_on_object: 0.25
  prefilter_keep: 1000
  cascade_keep: 170
  smooth_weight: 0.5
  nms_iou: 0.25
scorer:
  model: mm_delm
  prefilter: depth
  prefilter_n_hidden: 250
  prune: mm_delm
  prune_n_hidden: 250
  prune_weight: 0.2
  ranker:
    n_hidden: 2000
    images: 300
    positive_iou: 0.35
    negative_iou: 0.25
    max_angle_deg: 30.0
    labelled: false
    seed: 0
    weight: 0.5
report:
  n_verdict_images: 4
  n_detection_images: 8
  n_failure_images: 4
  predict_real_ids:
  - 100
  - 101
  predict_top_k: 5
train:
  model: mm_delm
