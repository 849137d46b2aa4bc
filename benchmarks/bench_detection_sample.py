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
        [--detect KEY=VALUE ...]

It also runs on the code before issue 18's first step (no ``reason``, ``hit_at_5``, ``covered``
nor per-fold openings there): those columns are then computed here from the same pieces.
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

from mmdelm.data.cornell import find_samples, load_sample  # noqa: E402
from mmdelm.detection import DetectionSettings, find_candidates, object_region, rotate_views, scorer_specs  # noqa: E402
from mmdelm.evaluation import detection_cv  # noqa: E402
from mmdelm.evaluation.crossval import cross_validate_fold  # noqa: E402
from mmdelm.evaluation.detection import grasp_match  # noqa: E402
from mmdelm.evaluation.splits import fold_indices, load_splits  # noqa: E402
from mmdelm.features.dataset import PatchSet  # noqa: E402
from mmdelm.features.patches import PatchSettings, rgb_to_yuv  # noqa: E402
from mmdelm.models import load_model  # noqa: E402
from mmdelm.models.spec import model_specs  # noqa: E402
from stages.detection import oracle  # noqa: E402


def fold_model(cfg, patches: PatchSet, train: np.ndarray, test: np.ndarray, path: Path):
    """The scorer.model fitted on ``train`` (loaded from ``path`` when there, else fitted and saved)."""
    if not path.exists():
        spec = model_specs(OmegaConf.to_container(cfg.models, resolve=True))[cfg.scorer.model]
        fitted = cross_validate_fold([spec], patches, train, test[:1], keep=(spec.name,))
        path.parent.mkdir(parents=True, exist_ok=True)
        fitted[spec.name].model.save(path)
    return load_model(path)


def covered_before(raw_samples, results, patches, test, settings, background) -> list[bool]:
    """Candidate recall on the code before issue 18 (which does not report it): whether some
    candidate of the image matches a labelled positive, brute force over the candidates."""
    out = []
    for r in results:
        rows = test[patches.image_id[test] == r.image_id]
        truths = patches.corners[rows[patches.label[rows] == 1]]
        sample = load_sample(raw_samples[r.image_id], require_depth=True)
        bg = background(r.image_id)
        region = object_region(sample.depth, settings, None if bg is None else sample.rgb, bg)
        if not region.any():
            out.append(False)
            continue
        views = rotate_views(rgb_to_yuv(sample.rgb), sample.depth, region, settings)
        cands = find_candidates(views, settings, sample.depth.shape)
        # Farther apart than the two half-diagonals, two rectangles do not overlap.
        reach = 0.5 * (np.hypot(*cands.size.T)[:, None] + np.linalg.norm(truths[:, 2] - truths[:, 0], axis=1)[None])
        near = (np.linalg.norm(cands.centre[:, None] - truths.mean(axis=1)[None], axis=2) < reach).any(axis=1)
        out.append(any(grasp_match(cands.corners[k], truths) for k in np.flatnonzero(near)))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", default="image")
    parser.add_argument("--fold", type=int, default=0)
    parser.add_argument("--images", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--model", type=Path, default=ROOT / "data" / "bench" / "mm_delm-image-0.npz")
    parser.add_argument("--detect", nargs="*", default=[], metavar="KEY=VALUE",
                        help="detect settings over params.yaml's (YAML values), e.g. min_on_object=0.5")
    args = parser.parse_args()

    cfg = OmegaConf.load(ROOT / "params.yaml")
    patches = PatchSet.load(ROOT / cfg.paths.patches)
    train, test = fold_indices(load_splits(ROOT / cfg.paths.splits)[args.split], args.fold)
    raw = ROOT / cfg.paths.raw
    samples = {s.image_id: s for s in find_samples(raw)}
    final = fold_model(cfg, patches, train, test, args.model)
    final_spec, prune_spec = scorer_specs(model_specs(OmegaConf.to_container(cfg.models, resolve=True)),
                                          cfg.scorer.model, cfg.scorer.prune, cfg.scorer.prune_n_hidden)
    prune = detection_cv.pruning_model(prune_spec, patches, train)
    overrides = OmegaConf.from_dotlist(args.detect)
    settings = DetectionSettings.from_config(OmegaConf.to_container(OmegaConf.merge(cfg.detect, overrides), resolve=True))
    new = hasattr(detection_cv, "fold_settings")
    if new:
        settings = detection_cv.fold_settings(settings, patches, train)
    with_positives = np.unique(patches.image_id[test][patches.label[test] == 1])
    chosen = np.random.default_rng(args.seed).choice(with_positives, size=args.images, replace=False)
    sample_rows = test[np.isin(patches.image_id[test], chosen)]
    background = detection_cv.backgrounds(raw)
    start = time.perf_counter()
    results = detection_cv.detect_fold(args.split, args.fold, final, final_spec, prune, patches, sample_rows,
                                       samples, PatchSettings.from_config(cfg.patches), settings, background,
                                       oracle(raw))
    wall = time.perf_counter() - start
    if new:
        covered = [r.covered for r in results]
        hit5 = f"{100 * np.mean([r.hit_at_5 for r in results]):.1f}"
        reasons = collections.Counter(r.reason for r in results if r.reason)
    else:
        covered = covered_before(samples, results, patches, sample_rows, settings, background)
        hit5 = "(not reported)"
        reasons = collections.Counter("no grasp" for r in results if not np.isfinite(r.score))
    n = len(results)
    print(f"{args.split}-wise fold {args.fold}, {n} test images (seed {args.seed}), {cfg.scorer.model} scoring, "
          f"{cfg.scorer.prune} pruning; openings {list(settings.openings_px)} px, min_on_object "
          f"{settings.min_on_object:g}{f', --detect {args.detect}' if args.detect else ''}; {platform.node()}, "
          f"detection wall {wall:.0f} s\n")
    print("| top-1 rectangle metric (%) | top-1 graspable by the rule (%) | hit@5 (%) | candidate recall (%) "
          "| no grasp (images, by reason) | median candidates | median s/image |")
    print("|---:|---:|---:|---:|---|---:|---:|")
    no_grasp = sum(reasons.values())
    by_reason = ", ".join(f"{k} {v}" for k, v in sorted(reasons.items()))
    print(f"| {100 * np.mean([r.hit for r in results]):.1f} | {100 * np.mean([r.oracle for r in results]):.1f} "
          f"| {hit5} | {100 * np.mean(covered):.1f} | {no_grasp}{f' ({by_reason})' if by_reason else ''} "
          f"| {int(np.median([r.n_candidates for r in results]))} | {np.median([r.seconds for r in results]):.3f} |")


if __name__ == "__main__":
    main()
