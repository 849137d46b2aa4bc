"""Benchmark: patch extraction speed at the real dataset's size (~8000 rectangles).

    .venv/bin/python benchmarks/bench_patches.py [--rectangles 8000]

Cuts patches from one random Cornell-sized RGB-D image over and over (image loading aside), with
rectangles of Cornell-like sizes and angles, and prints rectangles per second for the validity
check and for the cut, the two steps :func:`mmdelm.features.dataset.extract_patches` takes per
rectangle.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mmdelm.data.cornell import IMAGE_HEIGHT, IMAGE_WIDTH
from mmdelm.features.patches import PatchSettings, extract_patch, rgb_to_yuv
from mmdelm.geometry import rectangle_corners, rectangle_problem


def cornell_like_rectangles(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """``n`` (4, 2) rectangles: openings 30-80 px, plates 15-30 px, any angle, well inside the image."""
    return [
        rectangle_corners(
            (rng.uniform(150, IMAGE_WIDTH - 150), rng.uniform(120, IMAGE_HEIGHT - 120)),
            rng.uniform(-np.pi, np.pi), rng.uniform(30, 80), rng.uniform(15, 30),
        )
        for _ in range(n)
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rectangles", type=int, default=8000)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    rgb = (rng.random((IMAGE_HEIGHT, IMAGE_WIDTH, 3)) * 255).astype(np.uint8)
    depth = (0.6 + 0.1 * rng.random((IMAGE_HEIGHT, IMAGE_WIDTH))).astype(np.float32)
    yuv = rgb_to_yuv(rgb)
    rects = cornell_like_rectangles(rng, args.rectangles)
    settings = PatchSettings()
    start = time.perf_counter()
    valid = [corners for corners in rects if rectangle_problem(corners, rgb.shape[:2]) is None]
    check = time.perf_counter() - start
    for corners in valid:
        extract_patch(yuv, depth, corners, settings)
    cut = time.perf_counter() - start - check
    print(f"{len(valid)} of {len(rects)} rectangles valid\n")
    print("| step | rectangles | seconds | rectangles/s |\n|---|---:|---:|---:|")
    for step, n, seconds in (("validity check", len(rects), check), ("cut", len(valid), cut)):
        print(f"| {step} | {n} | {seconds:.2f} | {n / seconds:.0f} |")


if __name__ == "__main__":
    main()
