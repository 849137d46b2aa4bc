"""Detection on a seeded sample of one fold's test images (run by hand; prints a Markdown table).

Issue 18's measurement, on the data of ``dvc repro splits`` (data/patches.npz, data/splits.npz,
data/raw): fold ``--fold`` of the ``--split`` split, its scorer.model (params.yaml's
``scorer.model``, fitted on the fold's training rows alone and saved to ``--model``, reused when
it exists) and the cascade's pruning model, then the detection stage's own code path
(:func:`mmdelm.evaluation.detection_cv.detect_fold`, the generator's rule as the judge) on
``--images`` test images drawn with ``--seed``. Prints top-1 by the rectangle metric, top-1
graspable by the rule, hit@5, candidate recall, images without a grasp (by reason) and the
median seconds per image.

    python benchmarks/bench_detection_sample.py [--split image] [--fold 0] [--images 100] [--seed 0]
        [--detect KEY=VALUE ...] [--scorer KEY=VALUE ...] [--batch-images N] [--model PATH]

``--batch-images``: how many images' final scoring runs as one product (the stage's
``BATCH_IMAGES`` by default; 1 scores each image alone, as ``mmdelm predict`` does). The
detection's wall seconds, the GFLOP its model kernels ran and their ratio are printed with the
machine's sgemm peak, measured in the same process just before. ``--model`` can be the cv
stage's fold model (``data/fold-models/image-0.npz`` for fold 0).

The pruning model and the ranker (``scorer.ranker``, unless null) are fitted on the fold's
training rows as the stage fits them.
"""

from __future__ import annotations

import argparse
import collections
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

from mmdelm.detection import DetectionSettings, ScoringModel  # noqa: E402
from mmdelm.detection.ranker import ranker_settings  # noqa: E402
from mmdelm.evaluation import detection_cv  # noqa: E402
from mmdelm.evaluation.crossval import cross_validate_fold  # noqa: E402
from mmdelm.evaluation.splits import fold_indices, load_splits  # noqa: E402
from mmdelm.features.dataset import PatchSet  # noqa: E402
from mmdelm.features.patches import PatchSettings  # noqa: E402
from mmdelm.models import load_model  # noqa: E402
from mmdelm.models.spec import model_specs  # noqa: E402
from mmdelm import profiling  # noqa: E402
from mmdelm.profiling import sgemm_peak  # noqa: E402
from stages._models import scorer_models  # noqa: E402
from stages.detection import oracle  # noqa: E402


def fold_model(cfg, patches: PatchSet, train: np.ndarray, test: np.ndarray, path: Path):
    """The scorer.model fitted on ``train`` (loaded from ``path`` when there, else fitted and saved)."""
    if not path.exists():
        spec = model_specs(OmegaConf.to_container(cfg.models, resolve=True))[cfg.scorer.model]
        fitted = cross_validate_fold([spec], patches, train, test[:1], keep=(spec.name,))
        path.parent.mkdir(parents=True, exist_ok=True)
        fitted[spec.name].model.save(path)
    return load_model(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", default="image")
    parser.add_argument("--fold", type=int, default=0)
    parser.add_argument("--images", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--model", type=Path, default=ROOT / "data" / "bench" / "mm_delm-image-0.npz")
    parser.add_argument("--detect", nargs="*", default=[], metavar="KEY=VALUE",
                        help="detect settings over params.yaml's (YAML values), e.g. min_on_object=0.5")
    parser.add_argument("--scorer", nargs="*", default=[], metavar="KEY=VALUE",
                        help="scorer settings over params.yaml's, e.g. ranker=null or ranker.weight=0.25")
    parser.add_argument("--batch-images", type=int, default=detection_cv.BATCH_IMAGES,
                        help="images whose final scoring runs as one product (default: the stage's)")
    args = parser.parse_args()

    cfg = OmegaConf.load(ROOT / "params.yaml")
    cfg.scorer = OmegaConf.merge(cfg.scorer, OmegaConf.from_dotlist(args.scorer))
    cfg.detect = OmegaConf.merge(cfg.detect, OmegaConf.from_dotlist(args.detect))
    patches = PatchSet.load(ROOT / cfg.paths.patches)
    train, test = fold_indices(load_splits(ROOT / cfg.paths.splits)[args.split], args.fold)
    raw = ROOT / cfg.paths.raw
    images = detection_cv.LabelledImages.from_folder(patches, raw, PatchSettings.from_config(cfg.patches))
    final_spec, prune_spec, prefilter_spec = scorer_models(cfg.models, cfg.scorer)
    final = ScoringModel(fold_model(cfg, patches, train, test, args.model), final_spec)
    ranker = ranker_settings(OmegaConf.to_container(cfg.scorer, resolve=True))
    settings = detection_cv.fold_settings(
        DetectionSettings.from_config(OmegaConf.to_container(cfg.detect, resolve=True)), patches, train)
    start = time.perf_counter()
    scorer = detection_cv.fold_scorer(final, prune_spec, ranker, images, train, settings,
                                      prefilter_spec=prefilter_spec, prune_weight=float(cfg.scorer.prune_weight))
    fit_seconds = time.perf_counter() - start
    with_positives = np.unique(patches.image_id[test][patches.label[test] == 1])
    chosen = np.random.default_rng(args.seed).choice(with_positives, size=args.images, replace=False)
    sample_rows = test[np.isin(patches.image_id[test], chosen)]
    peak = sgemm_peak()
    start = time.perf_counter()
    with profiling.profile() as phases:
        results = detection_cv.detect_fold(args.split, args.fold, scorer, images, sample_rows, settings, oracle(raw),
                                           batch_images=args.batch_images)
    wall = time.perf_counter() - start
    gflop = profiling.executed_gflop(phases)
    reasons = collections.Counter(r.reason for r in results if r.reason)
    n = len(results)
    changed = [f"--{k} {v}" for k, v in (("scorer", args.scorer), ("detect", args.detect)) if v]
    print(f"{args.split}-wise fold {args.fold}, {n} test images (seed {args.seed}), {cfg.scorer.model} scoring"
          f"{'' if ranker is None else f' with its ranker (n_h {ranker.n_hidden}, {ranker.images} images)'}, "
          f"{cfg.scorer.prune} pruning after a {cfg.scorer.prefilter or 'no'} prefilter; openings "
          f"{list(settings.openings_px)} px, min_on_object "
          f"{settings.min_on_object:g}{'; ' + ', '.join(changed) if changed else ''}; {platform.node()}; "
          f"pruning model and ranker fitted in {fit_seconds:.0f} s; detection ({args.batch_images} images per "
          f"final product): wall {wall:.0f} s, {gflop:.0f} GFLOP, {gflop / wall:.1f} GFLOP/s = "
          f"{100 * gflop / wall / peak:.0f} % of the sgemm peak ({peak:.0f} GFLOP/s, just before)\n")
    print("| top-1 rectangle metric (%) | top-1 graspable by the rule (%) | hit@5 (%) | candidate recall (%) "
          "| no grasp (images, by reason) | median candidates | median s/image |")
    print("|---:|---:|---:|---:|---|---:|---:|")
    no_grasp = sum(reasons.values())
    by_reason = ", ".join(f"{k} {v}" for k, v in sorted(reasons.items()))
    print(f"| {100 * np.mean([r.hit for r in results]):.1f} | {100 * np.mean([r.oracle for r in results]):.1f} "
          f"| {100 * np.mean([r.hit_at_5 for r in results]):.1f} | {100 * np.mean([r.covered for r in results]):.1f} | {no_grasp}{f' ({by_reason})' if by_reason else ''} "
          f"| {int(np.median([r.n_candidates for r in results]))} | {np.median([r.seconds for r in results]):.3f} |")


if __name__ == "__main__":
    main()
