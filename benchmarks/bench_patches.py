"""Benchmark: patch extraction speed at the real dataset's size (~8000 rectangles).

    .venv/bin/python benchmarks/bench_patches.py [--rectangles 8000]

Cuts patches from one synthetic 640x480 RGB-D image over and over (image loading aside), with
rectangles of Cornell-like sizes and angles, and prints rectangles per second.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mmdelm.features.patches import PatchSettings, extract_patch, rgb_to_yuv


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rectangles", type=int, default=8000)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    rgb = (rng.random((480, 640, 3)) * 255).astype(np.uint8)
    depth = (0.6 + 0.1 * rng.random((480, 640))).astype(np.float32)
    yuv = rgb_to_yuv(rgb)
    rects = []
    for _ in range(args.rectangles):
        cx, cy = rng.uniform(150, 490), rng.uniform(120, 360)
        w, h, a = rng.uniform(30, 80), rng.uniform(15, 30), rng.uniform(-np.pi, np.pi)
        u = np.array([np.cos(a), np.sin(a)])
        v = np.array([-u[1], u[0]])
        c = np.array([cx, cy])
        rects.append([c - w / 2 * u - h / 2 * v, c + w / 2 * u - h / 2 * v,
                      c + w / 2 * u + h / 2 * v, c - w / 2 * u + h / 2 * v])
    settings = PatchSettings()
    start = time.perf_counter()
    for corners in rects:
        extract_patch(yuv, depth, np.asarray(corners), settings)
    seconds = time.perf_counter() - start
    print(f"| rectangles | seconds | rectangles/s |\n|---:|---:|---:|\n"
          f"| {args.rectangles} | {seconds:.2f} | {args.rectangles / seconds:.0f} |")


if __name__ == "__main__":
    main()
