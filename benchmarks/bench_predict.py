"""Benchmark of grasp detection / `mmdelm predict` (run by hand; prints a Markdown table).

For the shipped model of the pipeline (``dvc repro ship``: ``data/model/<scorer.model>.npz`` and
its pruning model) it detects the grasps of test images of the data set (every ``--every``-th
image of data/raw) and of the real samples in tests/data/cornell-real, and prints per image
kind the median seconds of each step (object region, rotations, candidates, each scoring
stage's patches and scores, NMS, total) and the number of candidates, against the target of
0.5 s per image. Then the same with the final model alone on every candidate (no cascade), for
comparison. The matrix-multiply peak of the same run is printed as this machine's anchor.

    python benchmarks/bench_predict.py [--model data/model/mm_delm.npz] [--every 50] [--repeats 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import mmdelm  # noqa: E402,F401  (before numpy: see mmdelm.OPENBLAS_THREAD_TIMEOUT)
import numpy as np  # noqa: E402

from mmdelm.data.cornell import find_samples, load_sample  # noqa: E402
from mmdelm.detection import Scorer, detect  # noqa: E402
from mmdelm.predict import DEFAULT_MODEL, load_shipped  # noqa: E402

TARGET_S = 0.5


def matmul_peak(n: int = 2000, repeats: int = 3) -> float:
    """Best float32 GFLOP/s of an n x n matmul here (the anchor)."""
    a = np.random.default_rng(0).standard_normal((n, n)).astype(np.float32)
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        a @ a
        best = min(best, time.perf_counter() - t)
    return 2 * n**3 / best / 1e9


def images(raw: Path, every: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
    samples = find_samples(raw)[::every]
    real = [s for s in find_samples(ROOT / "tests" / "data" / "cornell-real") if s.depth_tiff is not None]
    out = []
    for kind, group in (("data", samples), ("real", real)):
        for s in group:
            sample = load_sample(s, require_depth=True)
            out.append((kind, sample.rgb, sample.depth))
    return out


def run(scorer: Scorer, settings, pictures, repeats: int) -> dict[str, list[dict[str, float]]]:
    """kind -> per image the median over repeats of every timing, and the candidate count."""
    out: dict[str, list[dict[str, float]]] = {}
    for kind, rgb, depth in pictures:
        runs = [detect(rgb, depth, scorer, settings, top_k=5) for _ in range(repeats)]
        timings = {k: float(np.median([r.timings[k] for r in runs])) for k in runs[0].timings}
        out.setdefault(kind, []).append({**timings, "candidates": runs[0].n_candidates})
    return out


def table(title: str, results: dict[str, list[dict[str, float]]]) -> list[str]:
    keys = [k for k in next(iter(results.values()))[0] if k not in ("total", "candidates")]
    lines = [f"### {title}", "", "| images | n | candidates (median) | " + " | ".join(f"{k} (ms)" for k in keys)
             + " | total (s), median | max | <= 0.5 s |", "|---|---:|---:|" + "---:|" * len(keys) + "---:|---:|---|"]
    for kind, rows in results.items():
        med = {k: float(np.median([r.get(k, 0.0) for r in rows])) for k in rows[0]}
        total = med["total"]
        lines.append(f"| {kind} | {len(rows)} | {med['candidates']:.0f} | "
                     + " | ".join(f"{1e3 * med[k]:.1f}" for k in keys)
                     + f" | {total:.3f} | {max(r['total'] for r in rows):.3f} | {'yes' if total <= TARGET_S else 'no'} |")
    return lines + [""]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=ROOT / DEFAULT_MODEL)
    parser.add_argument("--raw", type=Path, default=ROOT / "data" / "raw")
    parser.add_argument("--every", type=int, default=50, help="take every n-th image of --raw")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    shipped = load_shipped(args.model)
    pictures = images(args.raw, args.every)
    peak = matmul_peak()
    lines = [
        "# Detection benchmark (`mmdelm predict`)", "",
        f"- command: `python benchmarks/bench_predict.py --every {args.every} --repeats {args.repeats}`",
        f"- machine: {platform.machine()}, {os.cpu_count()} cores; float32 matmul peak (2000^3) "
        f"**{peak:.0f} GFLOP/s**; load average before: {os.getloadavg()[0]:.2f}",
        f"- model: {args.model} ({shipped.metadata['model']}, n_h = {shipped.metadata['model_config']['n_hidden']}), "
        f"pruning: {shipped.metadata['prune']['model'] if shipped.metadata['prune'] else 'none'}; "
        f"cascade_keep = {shipped.settings.cascade_keep}", "",
    ]
    lines += table("Default: the shipped cascade", run(shipped.scorer, shipped.settings, pictures, args.repeats))
    alone = dataclasses.replace(shipped.scorer, prune=None)
    few = [p for p in pictures if p[0] == "real"] + [p for p in pictures if p[0] == "data"][:3]
    lines += table("For comparison: the final model alone on every candidate (no cascade)",
                   run(alone, shipped.settings, few, 1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
