"""GG-CNN trained and judged on the detection stage's folds and test images (issue 18's Table 2
reference row; run by hand, never by ``make repro``; needs ``pip install -e '.[ggcnn]'``).

For every fold of each ``--split`` of data/splits.npz: GG-CNN (:mod:`ggcnn`) is trained from
scratch on the depth of the fold's training images (those with a positive rectangle among the
training rows of data/patches.npz; their positive rectangles drawn as the target maps, random
quarter turns and flips), then detects the grasps of each test image exactly as the detection
stage chooses them (:func:`mmdelm.evaluation.detection_cv.detect_fold`: the images of the test
rows with a positive there; those positives are the truths). Per fold: top-1 by the rectangle
metric, top-1 graspable by the generator's rule, hit@5, images without a grasp, the median
seconds per image (input, forward pass, decoding; reading the files not counted) and the training
seconds. Before training, the round trip of the convention: the maps drawn from each labelled
positive alone, decoded, must match it (GG-CNN's plate = opening / 2 cannot match a rectangle
whose plate is under an eighth of its opening: IoU < 0.25).

    PYTHONPATH=$PWD/src:$PWD nice -n 19 python benchmarks/bench_ggcnn.py --split image --epochs 5
    PYTHONPATH=$PWD/src:$PWD python benchmarks/bench_ggcnn.py --smoke   # 1 fold, a few images, 1 epoch

Writes ``--out`` (benchmarks/results_ggcnn.json; with --smoke outputs/ggcnn-smoke/) atomically,
each fold's weights to ``--checkpoints`` (data/bench/ggcnn/), and prints the per-fold table.
"""

from __future__ import annotations

import argparse
import logging
import os
import platform
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT))

import mmdelm  # noqa: E402,F401  (before numpy: see mmdelm.OPENBLAS_THREAD_TIMEOUT)
import numpy as np  # noqa: E402

try:
    import torch  # noqa: E402
except ImportError:
    print("benchmarks/bench_ggcnn.py: needs torch, the optional extra: pip install -e '.[ggcnn]'", file=sys.stderr)
    sys.exit(2)

from ggcnn import CROP_PX, GGCNN, INPUT_PX, Window, centre_window, decode, depth_input, grasp_maps, map_loss, rotate_flip  # noqa: E402
from mmdelm.data.cornell import IMAGE_HEIGHT, IMAGE_WIDTH, SampleFiles, find_samples, load_sample  # noqa: E402
from mmdelm.evaluation.detection import grasp_match  # noqa: E402
from mmdelm.evaluation.detection_cv import HIT_AT  # noqa: E402
from mmdelm.evaluation.splits import fold_indices, load_splits  # noqa: E402
from mmdelm.features.dataset import PatchSet  # noqa: E402
from mmdelm.io import atomic_path, write_json  # noqa: E402
from stages.detection import oracle  # noqa: E402

METHOD = "GG-CNN (Morrison et al. 2018)"
THREADS = 1  # the machine's 2 cores are shared
SEED = 0
EPOCHS = 5  # what the budget of about an hour for 5 folds allows (benchmarks/results_ggcnn.md)
BATCH = 2  # not the public code's 8: 4 times the Adam steps at the same cost (results_ggcnn.md)
LEARNING_RATE = 1e-3  # Adam's default, as the public code
SMOKE_IMAGES = {"train": 16, "test": 8}

log = logging.getLogger("bench_ggcnn")


def positives_by_image(patches: PatchSet, rows: np.ndarray) -> dict[int, np.ndarray]:
    """image id -> the corners (R, 4, 2) image px of its positive rectangles among ``rows``, for
    every image of ``rows`` with one (as detect_fold chooses test images and their truths)."""
    out = {}
    for image_id in np.unique(patches.image_id[rows]).tolist():
        mine = rows[patches.image_id[rows] == image_id]
        positive = mine[patches.label[mine] == 1]
        if len(positive):
            out[int(image_id)] = patches.corners[positive].astype(np.float64)
    return out


def round_trip(rectangles: np.ndarray) -> float:
    """% of ``rectangles`` (N, 4, 2) image px whose own maps (:func:`~ggcnn.grasp_maps`, drawn
    alone) decode to a rectangle that matches them by the rectangle metric."""
    window = centre_window(IMAGE_HEIGHT, IMAGE_WIDTH)
    hits = [grasp_match(decode(grasp_maps(window.to_input(r)[None]), window, 1)[0].corners, r[None])
            for r in rectangles]
    return 100 * float(np.mean(hits))


def batches(inputs: list[np.ndarray], corners: list[np.ndarray], batch: int,
            rng: np.random.Generator) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
    """One epoch in a random order: (x (B, 1, S, S), target maps (B, 4, S, S)), each image
    turned by a random number of quarter turns and flipped with probability 1/2."""
    order = rng.permutation(len(inputs))
    for start in range(0, len(order), batch):
        xs, ys = [], []
        for i in order[start:start + batch]:
            image, rectangles = rotate_flip(inputs[i], corners[i], int(rng.integers(4)), bool(rng.integers(2)))
            xs.append(image[None])
            ys.append(grasp_maps(rectangles))
        yield torch.from_numpy(np.stack(xs)), torch.from_numpy(np.stack(ys))


def train(inputs: list[np.ndarray], corners: list[np.ndarray], epochs: int, batch: int, seed: int,
          name: str) -> tuple[GGCNN, list[float]]:
    """GG-CNN trained from ``seed`` on ``inputs`` (S, S) and their positives ``corners`` (R, 4, 2)
    input px with Adam; returns it and each epoch's mean loss."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = GGCNN()
    optimiser = torch.optim.Adam(net.parameters(), lr=LEARNING_RATE)
    losses = []
    for epoch in range(epochs):
        start, total, n = time.perf_counter(), 0.0, 0
        net.train()
        for x, y in batches(inputs, corners, batch, rng):
            optimiser.zero_grad()
            loss = map_loss(net(x), y)
            loss.backward()
            optimiser.step()
            total, n = total + loss.item() * len(x), n + len(x)
        losses.append(total / n)
        log.info("%s: epoch %d/%d, loss %.4f, %.0f s", name, epoch + 1, epochs, losses[-1], time.perf_counter() - start)
    return net.eval(), losses


def judge_fold(net: GGCNN, truths: Mapping[int, np.ndarray], samples: Mapping[int, SampleFiles],
               judge: Callable[[int, np.ndarray], bool]) -> list[dict[str, Any]]:
    """Per test image: whether the top-1 grasp matches a truth, one of the top HIT_AT does, the
    generator's rule calls the top-1 graspable; grasps found; seconds of input, net, decoding."""
    rows = []
    for image_id, image_truths in truths.items():
        depth = load_sample(samples[image_id], require_depth=True).depth
        start = time.perf_counter()
        window = centre_window(*depth.shape)
        with torch.no_grad():
            maps = net(torch.from_numpy(depth_input(depth, window))[None, None])[0].numpy()
        grasps = decode(maps, window, HIT_AT)
        seconds = time.perf_counter() - start
        rows.append({
            "hit": bool(grasps) and grasp_match(grasps[0].corners, image_truths),
            "hit_at_5": any(grasp_match(g.corners, image_truths) for g in grasps),
            "graspable": bool(grasps) and judge(image_id, grasps[0].corners),
            "grasps": len(grasps), "seconds": seconds,
        })
    return rows


def fold_summary(rows: list[dict[str, Any]], train_seconds: float, train_images: int, loss: float) -> dict[str, Any]:
    """One fold's entry of the results file (percentages rounded to 2 decimals)."""
    def pct(key: str) -> float:
        return round(100 * float(np.mean([r[key] for r in rows])), 2)

    return {"top1_metric": pct("hit"), "top1_graspable": pct("graspable"), "hit_at_5": pct("hit_at_5"),
            "images": len(rows), "no_grasp": sum(r["grasps"] == 0 for r in rows),
            "median_seconds": round(float(np.median([r["seconds"] for r in rows])), 4),
            "train_seconds": round(train_seconds, 1), "train_images": train_images, "final_loss": round(loss, 5)}


def split_summary(folds: dict[str, dict[str, Any]], rows: list[dict[str, Any]]) -> dict[str, Any]:
    """A split's entry: its folds, top-1 metric mean and population std over folds, top-1
    graspable over all its test images, hit@5 mean over folds."""
    metric = np.array([f["top1_metric"] for f in folds.values()])
    return {"folds": folds,
            "top1_metric": {"mean": round(float(metric.mean()), 2), "std": round(float(metric.std()), 2)},
            "top1_graspable": round(100 * float(np.mean([r["graspable"] for r in rows])), 2),
            "hit_at_5": round(float(np.mean([f["hit_at_5"] for f in folds.values()])), 2)}


def markdown(results: dict[str, Any]) -> str:
    """The per-fold table of every split in ``results``."""
    lines = ["| split | fold | top-1 rectangle metric (%) | top-1 graspable by the rule (%) | hit@5 (%) | images "
             "| no grasp | median s/image | training s |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for split in ("image", "object"):
        for fold, f in results.get(split, {}).get("folds", {}).items():
            lines.append(f"| {split} | {fold} | {f['top1_metric']:.2f} | {f['top1_graspable']:.2f} | {f['hit_at_5']:.2f} "
                         f"| {f['images']} | {f['no_grasp']} | {f['median_seconds']:.3f} | {f['train_seconds']:.0f} |")
        if split in results:
            s = results[split]
            lines.append(f"| {split} | all | {s['top1_metric']['mean']:.2f} +- {s['top1_metric']['std']:.2f} "
                         f"| {s['top1_graspable']:.2f} | {s['hit_at_5']:.2f} | | | | |")
    return "\n".join(lines)


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=ROOT / "data", help="holds patches.npz, splits.npz, raw/")
    parser.add_argument("--split", nargs="+", choices=("image", "object"), default=["image"])
    parser.add_argument("--folds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--epochs", type=int, default=EPOCHS)
    parser.add_argument("--batch", type=int, default=BATCH)
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--out", type=Path, help="results file (default benchmarks/results_ggcnn.json)")
    parser.add_argument("--checkpoints", type=Path, help="folder for each fold's weights (default data/bench/ggcnn)")
    parser.add_argument("--smoke", action="store_true",
                        help=f"fold 0 of the first split, {SMOKE_IMAGES['train']} training and "
                             f"{SMOKE_IMAGES['test']} test images, 1 epoch, into outputs/ggcnn-smoke/")
    args = parser.parse_args()
    smoke = ROOT / "outputs" / "ggcnn-smoke"
    if args.smoke:
        args.split, args.folds, args.epochs = args.split[:1], [0], 1
    args.out = args.out or (smoke / "results.json" if args.smoke else ROOT / "benchmarks" / "results_ggcnn.json")
    args.checkpoints = args.checkpoints or (smoke if args.smoke else args.data / "bench" / "ggcnn")
    for name in ("patches.npz", "splits.npz", "raw"):
        if not (args.data / name).exists():
            parser.exit(2, f"{args.data / name}: not found (the pipeline's data: dvc repro splits)\n")
    return args


def main() -> None:
    args = parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    torch.set_num_threads(THREADS)
    patches = PatchSet.load(args.data / "patches.npz")
    splits = load_splits(args.data / "splits.npz")
    samples = {s.image_id: s for s in find_samples(args.data / "raw")}
    judge = oracle(args.data / "raw")
    trip = patches.corners[patches.label == 1].astype(np.float64)
    trip_pct = round_trip(trip[:50] if args.smoke else trip)
    log.info("round trip: %.2f %% of %d labelled positives decode from their own maps to a match", trip_pct,
             50 if args.smoke else len(trip))
    results: dict[str, Any] = {
        "method": METHOD, "torch": torch.__version__, "threads": THREADS, "seed": args.seed, "epochs": args.epochs,
        "settings": {"batch": args.batch, "optimiser": f"Adam, lr {LEARNING_RATE:g}", "input_px": INPUT_PX,
                     "window": f"{CROP_PX} px square around the image centre", "augmentation": "quarter turns, flips",
                     "round_trip_match": round(trip_pct, 2), "smoke": args.smoke,
                     "machine": f"{platform.machine()}, {os.cpu_count()} cores"},
    }
    inputs: dict[int, tuple[np.ndarray, Window]] = {}  # training images' net input, its window
    for split in args.split:
        folds, all_rows = {}, []
        for fold in args.folds:
            train_rows, test_rows = fold_indices(splits[split], fold)
            train_truths, test_truths = positives_by_image(patches, train_rows), positives_by_image(patches, test_rows)
            if args.smoke:
                train_truths = dict(list(train_truths.items())[:SMOKE_IMAGES["train"]])
                test_truths = dict(list(test_truths.items())[:SMOKE_IMAGES["test"]])
            for image_id in train_truths.keys() - inputs.keys():
                depth = load_sample(samples[image_id], require_depth=True).depth
                window = centre_window(*depth.shape)
                inputs[image_id] = depth_input(depth, window), window
            ids = sorted(train_truths)
            start = time.perf_counter()
            net, losses = train([inputs[i][0] for i in ids], [inputs[i][1].to_input(train_truths[i]) for i in ids],
                                args.epochs, args.batch, args.seed, f"{split}-wise fold {fold}")
            seconds = time.perf_counter() - start
            with atomic_path(args.checkpoints / f"{split}-fold{fold}.pt") as tmp:
                torch.save(net.state_dict(), tmp)
            rows = judge_fold(net, test_truths, samples, judge)
            folds[str(fold)] = fold_summary(rows, seconds, len(ids), losses[-1])
            all_rows += rows
            log.info("%s-wise fold %d: %s", split, fold, folds[str(fold)])
        results[split] = split_summary(folds, all_rows)
    write_json(args.out, results)
    print(markdown(results))
    print(f"\nwritten: {args.out}")


if __name__ == "__main__":
    main()
