# Which models score detection candidates (issue 9): `model` ranks them, `prune` (a smaller
# model of `models`, or null) first keeps its best `detect.cascade_keep` (Lenz et al.'s two-stage
# cascade). Both are built from their `models.<name>` node; the pruner's n_h is `prune_n_hidden`.
model: mm_delm
prune: rgb
prune_n_hidden: 250
