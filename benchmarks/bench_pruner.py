"""Which pruning model keeps the grasps that work: recall at k on held-out training images (run by hand).

Issue 18's pruning question, asked without a test image: the cascade's first model ranks every
candidate of an image and only its best ``detect.cascade_keep`` reach the final model, so a
pruner is as good as the share of images whose best k candidates still hold one that matches
a labelled positive (the rectangle metric of Lenz et al.: what real Cornell data offers; the
generator's rule is not used). For fold ``--fold`` of ``--split``, ``--images`` of the fold's
*training* images (drawn with ``--seed``) are held out; each pruner ``NAME:N_HIDDEN`` (a model of
params.yaml's ``models`` at that n_h) is fitted on the fold's other training rows, ranks every
candidate of the held-out images, and the table gives, per pruner and k, the share of those
images with a matching candidate among its best k (``all``: the candidate recall, the ceiling),
the pruner's model GFLOP per image and its patch and scoring seconds per image.

With ``--final PATH`` (a fitted final model, e.g. the cv stage's fold model
``data/fold-models/image-0.npz``, of params.yaml's ``scorer.model``), that model also scores
every candidate of each held-out image, and a second table gives the share of images whose
best candidate by the final model alone is among the pruner's best k: how often the cascade
keeps what scoring everything would choose (no label is used; the fold model was fitted on
these images' rectangles too, which does not matter for this agreement).

    python benchmarks/bench_pruner.py [--split image] [--fold 0] [--images 150] [--seed 0]
        [--pruners rgb:250 depth:250 ...] [--keep 25 50 100 200 300] [--final PATH]

A pruner can be a chain, ``depth:250/1000,mm_delm:250``: the first model ranks every candidate
and keeps its best 1000, the next ranks those (a cascade with one more level).
"""

from __future__ import annotations

import argparse
import re
import platform
import sys
import time
from collections.abc import Iterable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT))

import mmdelm  # noqa: E402,F401  (before numpy: see mmdelm.OPENBLAS_THREAD_TIMEOUT)
import numpy as np  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402
from tqdm import tqdm  # noqa: E402

from mmdelm import profiling  # noqa: E402
from mmdelm.detection import DetectionSettings, ScoringModel  # noqa: E402
from mmdelm.detection.candidates import MODALITIES, CandidatePatches, cut_patches  # noqa: E402
from mmdelm.detection.detector import propose  # noqa: E402
from mmdelm.detection.ranker import near_truth  # noqa: E402
from mmdelm.detection.scoring import score_candidates  # noqa: E402
from mmdelm.evaluation import detection_cv  # noqa: E402
from mmdelm.evaluation.detection import MAX_ANGLE_DEG, grasp_match  # noqa: E402
from mmdelm.evaluation.splits import fold_indices, load_splits  # noqa: E402
from mmdelm.features.dataset import PatchSet  # noqa: E402
from mmdelm.features.patches import PatchSettings  # noqa: E402
from mmdelm.models import load_model  # noqa: E402
from mmdelm.models.spec import model_specs  # noqa: E402


def matching(corners: np.ndarray, angles: np.ndarray, truths: np.ndarray) -> np.ndarray:
    """(M,) bool: which candidates match one of the positive rectangles ``truths`` (R, 4, 2)."""
    out = np.zeros(len(corners), dtype=bool)
    for truth in truths:
        for k in np.flatnonzero(near_truth(corners, angles, truth, MAX_ANGLE_DEG) & ~out):
            out[k] = grasp_match(corners[k], truth[None])
    return out


PRUNER = re.compile(r"^([A-Za-z_][\w-]*):([1-9][0-9]*)(?:/([1-9][0-9]*))?$")


def parse_pruner(item: str, names: Iterable[str]) -> list[tuple[str, int, int | None]]:
    """``NAME:N_HIDDEN[/KEEP],...`` -> [(model name, n_h, keep or None)], one per level; ValueError
    (one line, naming the item) for a bad level, an unknown model, or a KEEP on the last level."""
    levels = []
    for level in item.split(","):
        match = PRUNER.match(level)
        if match is None:
            raise ValueError(f"--pruners {item!r}: {level!r} is not NAME:N_HIDDEN or NAME:N_HIDDEN/KEEP")
        name, n_hidden, keep = match.groups()
        if name not in names:
            raise ValueError(f"--pruners {item!r}: {name!r} is not a model of params.yaml ({', '.join(names)})")
        levels.append((name, int(n_hidden), None if keep is None else int(keep)))
    if any(keep is None for _, _, keep in levels[:-1]) or levels[-1][2] is not None:
        raise ValueError(f"--pruners {item!r}: every level but the last keeps /KEEP candidates, the last none")
    return levels


def chain_order(chain: list[tuple[ScoringModel, int | None]], features: CandidatePatches) -> np.ndarray:
    """Candidate indices, best first, by the last model of ``chain`` among the rows the models
    before it kept (each ``(model, keep)``: it keeps its best ``keep``); rows dropped on the way
    are left out."""
    rows = np.arange(len(features))
    for model, keep in chain:
        part = features if len(rows) == len(features) else select_rows(features, rows)
        scores = score_candidates(model.model, model.spec, part)
        rows = rows[np.argsort(-scores, kind="stable")[:keep]]
    return rows


def select_rows(features: CandidatePatches, rows: np.ndarray) -> CandidatePatches:
    """The candidates ``rows`` of ``features`` (a :class:`CandidatePatches`)."""
    return CandidatePatches(rows=features.rows[rows], x_rgb=None if features.x_rgb is None else features.x_rgb[rows],
                            x_depth=None if features.x_depth is None else features.x_depth[rows])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", default="image")
    parser.add_argument("--fold", type=int, default=0)
    parser.add_argument("--images", type=int, default=150)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--pruners", nargs="+", default=["rgb:250", "depth:250", "shallow_fusion:250", "mm_delm:250"])
    parser.add_argument("--keep", nargs="+", type=int, default=[25, 50, 100, 200, 300])
    parser.add_argument("--final", type=Path, default=None, help="a fitted scorer.model: the agreement table")
    args = parser.parse_args()

    cfg = OmegaConf.load(ROOT / "params.yaml")
    try:
        chains = {item: parse_pruner(item, list(cfg.models)) for item in args.pruners}
    except ValueError as exc:
        parser.error(str(exc))
    patches = PatchSet.load(ROOT / cfg.paths.patches)
    train, _ = fold_indices(load_splits(ROOT / cfg.paths.splits)[args.split], args.fold)
    patch_settings = PatchSettings.from_config(cfg.patches)
    images = detection_cv.LabelledImages.from_folder(patches, ROOT / cfg.paths.raw, patch_settings)
    with_positive = np.unique(patches.image_id[train[patches.label[train] == 1]])
    held = np.sort(np.random.default_rng(args.seed).choice(with_positive, size=args.images, replace=False))
    inner = train[~np.isin(patches.image_id[train], held)]
    settings = detection_cv.fold_settings(
        DetectionSettings.from_config(OmegaConf.to_container(cfg.detect, resolve=True)), patches, inner)

    specs = model_specs(OmegaConf.to_container(cfg.models, resolve=True))
    fitted: dict[str, ScoringModel] = {}
    pruners: dict[str, list[tuple[ScoringModel, int | None]]] = {}
    for item, levels in chains.items():
        pruners[item] = []
        for name, n_hidden, keep in levels:
            key = f"{name}:{n_hidden}"
            if key not in fitted:
                fitted[key] = detection_cv.pruning_model(specs[name].replace(n_hidden=n_hidden), patches, inner)
            pruners[item].append((fitted[key], keep))

    final = None
    if args.final is not None:
        final = ScoringModel(load_model(args.final), specs[cfg.scorer.model])
    found = {item: {k: 0 for k in args.keep} for item in pruners}
    agreed = {item: {k: 0 for k in args.keep} for item in pruners}
    covered = 0
    seconds = {item: 0.0 for item in pruners}
    gflop = {item: 0.0 for item in pruners}
    patch_seconds = {m: 0.0 for m in MODALITIES}
    for image_id in tqdm(held.tolist(), desc=f"held-out training images ({args.split}-wise fold {args.fold})"):
        rgb, depth, background = images.load(image_id)
        proposal = propose(rgb, depth, settings, background)
        if proposal.reason:
            continue
        candidates = proposal.candidates
        matched = matching(candidates.corners, candidates.angle_deg, images.positives(train, image_id))
        covered += bool(matched.any())
        cut = {}
        for modality in MODALITIES:  # one modality at a time, to time each
            start = time.perf_counter()
            cut[modality] = cut_patches(proposal.views, candidates, patch_settings, (modality,))
            patch_seconds[modality] += time.perf_counter() - start
        both = CandidatePatches(rows=cut["rgb"].rows, x_rgb=cut["rgb"].x_rgb, x_depth=cut["depth"].x_depth)
        best = None if final is None else int(np.argmax(score_candidates(final.model, final.spec, both)))
        for item, chain in pruners.items():
            start = time.perf_counter()
            with profiling.profile() as phases:
                order = chain_order(chain, both)
            seconds[item] += time.perf_counter() - start
            gflop[item] += profiling.executed_gflop(phases)
            for k in args.keep:
                found[item][k] += bool(matched[order[:k]].any())
                agreed[item][k] += best is not None and best in order[:k]
    n = len(held)
    print(f"{args.split}-wise fold {args.fold}: {n} held-out training images (seed {args.seed}), pruners fitted on "
          f"the fold's other {len(inner)} training rows; openings {list(settings.openings_px)} px; "
          f"{platform.node()}; patches per image: "
          + ", ".join(f"{m} {patch_seconds[m] / n:.3f} s" for m in MODALITIES) + "\n")
    print("| pruner (model:n_h) | " + " | ".join(f"recall@{k} (%)" for k in args.keep)
          + " | recall, all candidates (%) | model GFLOP / image | scoring s / image |")
    print("|---|" + "---:|" * (len(args.keep) + 3))
    for item in pruners:
        print(f"| {item} | " + " | ".join(f"{100 * found[item][k] / n:.1f}" for k in args.keep)
              + f" | {100 * covered / n:.1f} | {gflop[item] / n:.2f} | {seconds[item] / n:.3f} |")
    if final is not None:
        print(f"\nThe final model alone ({args.final}) on every candidate: share of the images whose best candidate "
              "is among the pruner's best k\n")
        print("| pruner (model:n_h) | " + " | ".join(f"kept@{k} (%)" for k in args.keep) + " |")
        print("|---|" + "---:|" * len(args.keep))
        for item in pruners:
            print(f"| {item} | " + " | ".join(f"{100 * agreed[item][k] / n:.1f}" for k in args.keep) + " |")


if __name__ == "__main__":
    main()
