"""Which smoothing of the final scores: chosen on held-out training objects, never a test image (run by hand).

Issue 18's re-ranking question, asked where no test image is seen. For each fold of ``--split``,
``--share`` of the fold's *training objects* (drawn with ``--seed`` plus the fold number) are held
out; the recognition model (``scorer.model``, fitted from scratch: the cv stage's fold model has
seen those objects), the cascade's prefilter and pruning model and the ranker are fitted on the
fold's other training rows exactly as the detection stage fits them on a whole training fold
(:func:`~mmdelm.evaluation.detection_cv.fold_scorer`, ``scorer.*`` and ``detect.*`` of
params.yaml). Every held-out image with a labelled positive is then proposed and its final
candidates scored once (:meth:`~mmdelm.detection.Scorer.rank`); each ``detect.smooth_weight`` of
``--weights`` ranks them (:func:`~mmdelm.detection.scoring.smoothed_scores` over
:func:`~mmdelm.detection.scoring.lattice_neighbours`, then non-maximum suppression, as
:func:`~mmdelm.detection.detect` does), and its top-1 is judged by the generator's rule
(synthetic data) and by the rectangle metric against the image's labelled positives. The table
gives, per fold and pooled over the folds, both rates and the images each weight gains and loses
against the first of ``--weights``.

    python benchmarks/select_smoothing.py [--split image] [--folds 0 1 2 3 4] [--share 0.2]
        [--seed 0] [--weights 0 0.25 0.5 0.75]

Run in a clone whose pipeline has run (it reads params.yaml, data/patches, data/splits and data/raw).
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT))

import mmdelm  # noqa: E402,F401  (before numpy: see mmdelm.OPENBLAS_THREAD_TIMEOUT)
import numpy as np  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402
from tqdm import tqdm  # noqa: E402

from mmdelm.detection import DetectionSettings, ScoringModel  # noqa: E402
from mmdelm.detection.candidates import cut_patches  # noqa: E402
from mmdelm.detection.detector import final_rows, propose  # noqa: E402
from mmdelm.detection.ranker import ranker_settings  # noqa: E402
from mmdelm.detection.scoring import lattice_neighbours, non_maximum_suppression, smoothed_scores  # noqa: E402
from mmdelm.evaluation import detection_cv  # noqa: E402
from mmdelm.evaluation.crossval import model_inputs  # noqa: E402
from mmdelm.evaluation.detection import grasp_match  # noqa: E402
from mmdelm.evaluation.splits import fold_indices, load_splits  # noqa: E402
from mmdelm.features.dataset import PatchSet  # noqa: E402
from mmdelm.features.patches import PatchSettings  # noqa: E402
from mmdelm.synthetic.oracle import load_scene, judge  # noqa: E402
from stages._models import scorer_models  # noqa: E402


def held_out_rows(patches: PatchSet, train: np.ndarray, share: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows of ``train`` kept for fitting, rows held out): ``share`` of the objects of ``train``
    drawn with ``seed``, every row of a drawn object held out."""
    objects = np.unique(patches.object_id[train])
    drawn = np.random.default_rng(seed).choice(objects, size=max(1, round(share * len(objects))), replace=False)
    out = np.isin(patches.object_id[train], drawn)
    return train[~out], train[out]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", default="image")
    parser.add_argument("--folds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--share", type=float, default=0.2, help="share of each fold's training objects held out")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--weights", nargs="+", type=float, default=[0.0, 0.25, 0.5, 0.75])
    args = parser.parse_args()
    if not 0 < args.share < 1:
        parser.error(f"--share {args.share}: expected a number in (0, 1)")

    cfg = OmegaConf.load(ROOT / "params.yaml")
    scorer_cfg = OmegaConf.to_container(cfg.scorer, resolve=True)
    final_spec, prune_spec, prefilter_spec = scorer_models(cfg.models, cfg.scorer)
    patches = PatchSet.load(ROOT / cfg.paths.patches)
    raw = ROOT / cfg.paths.raw
    images = detection_cv.LabelledImages.from_folder(patches, raw, PatchSettings.from_config(cfg.patches))
    base = DetectionSettings.from_config(OmegaConf.to_container(cfg.detect, resolve=True))
    folds = load_splits(ROOT / cfg.paths.splits)[args.split]
    # verdicts[weight] -> per held-out image (fold, image id, graspable by the rule, metric hit)
    verdicts: dict[float, list[tuple[int, int, bool, bool]]] = {w: [] for w in args.weights}
    start = time.perf_counter()
    for fold in args.folds:
        train, _ = fold_indices(folds, fold)
        inner, held = held_out_rows(patches, train, args.share, args.seed + fold)
        settings = detection_cv.fold_settings(base, patches, inner)
        final = ScoringModel(final_spec.build().fit(model_inputs(final_spec, patches, inner), patches.label[inner]),
                             final_spec)
        scorer = detection_cv.fold_scorer(
            final, prune_spec, ranker_settings(scorer_cfg), images, inner, settings,
            progress=lambda ids: tqdm(ids, desc=f"mine (fold {fold}, inner)", unit="image"),
            prefilter_spec=prefilter_spec, prune_weight=float(cfg.scorer.prune_weight))
        held_images = np.unique(patches.image_id[held[patches.label[held] == 1]]).tolist()
        for image_id in tqdm(held_images, desc=f"held-out training images (fold {fold})", unit="image"):
            truths = images.positives(held, image_id)
            rgb, depth, background = images.load(image_id)
            proposal = propose(rgb, depth, settings, background)
            if proposal.reason:
                for weight in args.weights:
                    verdicts[weight].append((fold, image_id, False, False))
                continue
            candidates = proposal.candidates
            rows = final_rows(proposal, scorer.cascade(settings), scorer.patches)
            scores = scorer.rank(cut_patches(proposal.views, candidates, scorer.patches, scorer.final_inputs(), rows))
            near = lattice_neighbours(candidates, rows, settings)
            scene = load_scene(raw, image_id)
            for weight in args.weights:
                top = rows[non_maximum_suppression(candidates.corners[rows], smoothed_scores(scores, near, weight),
                                                   settings.nms_iou, 1)[0]]
                corners = candidates.corners[top]
                verdicts[weight].append((fold, image_id, judge(scene, corners).positive,
                                         grasp_match(corners, truths)))
    print(f"{args.split}-wise folds {args.folds}: {args.share:.0%} of each fold's training objects held out "
          f"(seed {args.seed} + fold), every model fitted on the fold's other training rows; "
          f"{len(verdicts[args.weights[0]])} held-out images; {platform.node()}, {time.perf_counter() - start:.0f} s\n")
    print("| detect.smooth_weight | " + " | ".join(f"fold {f}: rule / metric (%)" for f in args.folds)
          + f" | pooled: rule / metric (%) | images gained / lost by the rule against {args.weights[0]:g} |")
    print("|---|" + "---|" * len(args.folds) + "---:|---:|")
    first = verdicts[args.weights[0]]
    for weight in args.weights:
        rows_ = verdicts[weight]
        cells = []
        for f in args.folds:
            own = [v for v in rows_ if v[0] == f]
            cells.append(f"{100 * np.mean([v[2] for v in own]):.1f} / {100 * np.mean([v[3] for v in own]):.1f}")
        gained = sum(v[2] and not u[2] for v, u in zip(rows_, first))
        lost = sum(u[2] and not v[2] for v, u in zip(rows_, first))
        print(f"| {weight:g} | " + " | ".join(cells) + f" | {100 * np.mean([v[2] for v in rows_]):.2f} / "
              f"{100 * np.mean([v[3] for v in rows_]):.2f} | +{gained} -{lost} |")


if __name__ == "__main__":
    main()
