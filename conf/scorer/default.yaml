# Which models score detection candidates (issue 9): `model` ranks them, `prune` (a smaller
# model of `models`, or null) first keeps its best `detect.cascade_keep` (Lenz et al.'s two-stage
# cascade). Both are built from their `models.<name>` node; the pruner's n_h is `prune_n_hidden`.
# The pruner mm_delm at 250 keeps the final model's own best candidate among its best 150 far more
# often than rgb at 250 did (held-out training images, benchmarks/bench_pruner.py and
# benchmarks/results_detection.md).
# `prefilter` (a model of `models`, or null) ranks every candidate before the pruner, which then
# sees only its best `detect.prefilter_keep`: depth at 250 needs only the cheap depth patches.
model: mm_delm
prefilter: depth
prefilter_n_hidden: 250
prune: mm_delm
prune_n_hidden: 250
# The pruning model's share of a final candidate's score (the final model's and the ranker's
# scale by 1 - prune_weight; 0: it only chooses the candidates; ignored when prune is null): a
# third, independently drawn model of the labelled rectangles. 0.2 (0.4 / 0.4 / 0.2): chosen on
# dumps of image-wise folds 0 and 1 among five re-rankings (benchmarks/results_detection.md).
prune_weight: 0.2
# The ranker (mmdelm.detection.ranker, issue 18): `model` at `ranker.n_hidden` fitted on the
# candidates detection proposes in training images, a candidate being positive when it overlaps
# a labelled positive by IoU > positive_iou (closing edges within max_angle_deg) and negative at
# IoU <= negative_iou; a candidate's final score is (1 - weight) x the recognition model's (cv's
# fold model) + weight x the ranker's. null: the recognition model alone.
ranker:
  n_hidden: 2000
  images: 300        # training images mined per fold (a sample drawn with seed; null: all)
  positive_iou: 0.35
  negative_iou: 0.25
  max_angle_deg: 30.0
  labelled: false    # also fit on the labelled rectangles themselves
  seed: 0
  weight: 0.5
