"""Benchmark of grasp detection / `mmdelm predict` (run by hand; prints a Markdown table).

For the shipped model of the pipeline (``dvc repro ship``: ``data/model/<scorer.model>.npz``, its
pruning model and its ranker) it detects the grasps of test images of the data set (every
``--every``-th image of data/raw) and of the real samples in tests/data/cornell-real, and prints
per image kind the median seconds of each step (object region, rotations, candidates, each
scoring stage's patches and scores, NMS, total), the number of candidates, and the GFLOP of the
model kernels per image with the seconds they take at the matrix-multiply peak measured in the
same run (the floor that a faster implementation of the same models cannot go below), against
issue 18's target of 0.3 s per image. ``--ranker-weight`` scores with another weight than the
shipped one (1: the ranker alone, the recognition model not evaluated). Then the final model
alone on every candidate (no cascade), for comparison. The BLAS library and kernel that ran
are printed (threadpoolctl, the ``bench`` extra); ``benchmarks/both_kernels.py`` runs it as these
machines set the environment and as a user's machine has it (issue 19).

    python benchmarks/bench_predict.py [--model data/model/mm_delm.npz] [--every 50] [--repeats 3]
        [--ranker-weight W] [--no-comparison]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT))

import mmdelm  # noqa: E402,F401  (before numpy: see mmdelm.OPENBLAS_THREAD_TIMEOUT)
import numpy as np  # noqa: E402

from mmdelm.data.cornell import find_samples, load_sample  # noqa: E402
from mmdelm.detection import Scorer, detect  # noqa: E402
from mmdelm.predict import DEFAULT_MODEL, load_shipped  # noqa: E402
from mmdelm.profiling import executed_gflop, profile  # noqa: E402

from benchmarks.blas import blas_kernel  # noqa: E402
from mmdelm.profiling import sgemm_peak  # noqa: E402

TARGET_S = 0.3  # issue 18: median seconds per image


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
        runs = []
        for _ in range(repeats):
            with profile() as phases:
                runs.append(detect(rgb, depth, scorer, settings, top_k=5))
        timings = {k: float(np.median([r.timings[k] for r in runs])) for k in runs[0].timings}
        out.setdefault(kind, []).append({**timings, "candidates": runs[0].n_candidates,
                                         "gflop": executed_gflop(phases)})
    return out


def table(title: str, results: dict[str, list[dict[str, float]]], peak: float) -> list[str]:
    keys = [k for k in next(iter(results.values()))[0] if k not in ("total", "candidates", "gflop")]
    lines = [f"### {title}", "", "| images | n | candidates (median) | " + " | ".join(f"{k} (ms)" for k in keys)
             + f" | total (s), median | max | <= {TARGET_S} s | model GFLOP, median | their floor at the peak (s) |",
             "|---|---:|---:|" + "---:|" * len(keys) + "---:|---:|---|---:|---:|"]
    for kind, rows in results.items():
        med = {k: float(np.median([r.get(k, 0.0) for r in rows])) for k in rows[0]}
        total = med["total"]
        lines.append(f"| {kind} | {len(rows)} | {med['candidates']:.0f} | "
                     + " | ".join(f"{1e3 * med[k]:.1f}" for k in keys)
                     + f" | {total:.3f} | {max(r['total'] for r in rows):.3f} | {'yes' if total <= TARGET_S else 'no'}"
                     + f" | {med['gflop']:.1f} | {med['gflop'] / peak:.3f} |")
    return lines + [""]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=ROOT / DEFAULT_MODEL)
    parser.add_argument("--raw", type=Path, default=ROOT / "data" / "raw")
    parser.add_argument("--every", type=int, default=50, help="take every n-th image of --raw")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--ranker-weight", type=float, default=None, metavar="W",
                        help="score with this ranker weight, not the shipped one (1: the ranker alone)")
    parser.add_argument("--no-comparison", action="store_true", help="skip the no-cascade comparison (slow)")
    args = parser.parse_args()
    shipped = load_shipped(args.model)
    scorer = shipped.scorer
    if args.ranker_weight is not None:
        scorer = dataclasses.replace(scorer, ranker_weight=args.ranker_weight)
    pictures = images(args.raw, args.every)
    peak = sgemm_peak()
    ranker = shipped.metadata["ranker"]
    command = " ".join(sys.argv[1:])
    lines = [
        "# Detection benchmark (`mmdelm predict`)", "",
        f"- command: `python benchmarks/bench_predict.py {command}`",
        f"- machine: {platform.machine()}, {os.cpu_count()} cores; float32 matmul peak (2000^3) "
        f"**{peak:.0f} GFLOP/s**; load average before: {os.getloadavg()[0]:.2f}",
        f"- BLAS: {blas_kernel()}",
        f"- model: {args.model} ({shipped.metadata['model']}, n_h = {shipped.metadata['model_config']['n_hidden']}), "
        f"prefilter: {shipped.metadata['prefilter']['model'] if shipped.metadata['prefilter'] else 'none'}, "
        f"pruning: {shipped.metadata['prune']['model'] if shipped.metadata['prune'] else 'none'}, "
        f"ranker: {ranker['model'] + ' at weight ' + str(scorer.ranker_weight) if ranker else 'none'}; "
        f"prefilter_keep = {shipped.settings.prefilter_keep}, cascade_keep = {shipped.settings.cascade_keep}", "",
    ]
    lines += table("Default: the shipped cascade", run(scorer, shipped.settings, pictures, args.repeats), peak)
    if not args.no_comparison:
        alone = dataclasses.replace(scorer, prune=None, prefilter=None)
        few = [p for p in pictures if p[0] == "real"] + [p for p in pictures if p[0] == "data"][:3]
        lines += table("For comparison: the final model alone on every candidate (no cascade)",
                       run(alone, shipped.settings, few, 1), peak)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
