"""Point-cloud parse speed of :func:`mmdelm.data.cornell.read_point_cloud`.

Writes a realistic Cornell-sized cloud (640 x 480 image, 253,674 points as in the real
pcd0100.txt, i.e. 17 % of the pixels without a point) with ``write_point_cloud`` into a
temporary folder, parses it several times and prints MB/s (file bytes / wall time).

    .venv/bin/python benchmarks/bench_pointcloud.py [--repeat 5]

The target is >= 30 MB/s (a full release of 1035 clouds, ~12 GB of text, in minutes).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from mmdelm.data.cornell import IMAGE_HEIGHT, IMAGE_WIDTH, read_point_cloud, write_point_cloud

N_POINTS = 253_674  # pcd0100.txt of the real release
FX = FY = 585.0  # Kinect v1 focal length in pixels
CX, CY = 319.5, 239.5


def synthetic_scene(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A tilted table (0.75-2.0 m, like the real scenes) with holes: depth (H, W) m, rgb (H, W, 3)."""
    rows = np.arange(IMAGE_HEIGHT, dtype=np.float64)[:, None]
    cols = np.arange(IMAGE_WIDTH, dtype=np.float64)[None, :]
    noise = rng.normal(0, 0.002, (IMAGE_HEIGHT, IMAGE_WIDTH))
    depth = 2.0 - 1.25 * rows / IMAGE_HEIGHT + 0.02 * np.sin(cols / 40.0) + noise
    missing = rng.choice(depth.size, size=depth.size - N_POINTS, replace=False)
    depth.ravel()[missing] = np.nan
    rgb = rng.integers(0, 256, (IMAGE_HEIGHT, IMAGE_WIDTH, 3), dtype=np.uint8)
    return depth, rgb


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="timed parses (default 5)")
    args = parser.parse_args()

    depth, rgb = synthetic_scene(np.random.default_rng(0))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "pcd0100.txt"
        write_point_cloud(path, depth, rgb, FX, FY, CX, CY)
        size_mb = path.stat().st_size / 1e6
        read_point_cloud(path)  # warm-up: page cache and pandas' lazy imports
        times = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            parsed = read_point_cloud(path)
            times.append(time.perf_counter() - start)
    error = float(np.nanmax(np.abs(parsed - depth)))
    best, median = min(times), statistics.median(times)
    print(f"file: {N_POINTS} points, {size_mb:.1f} MB; round-trip max error {error:.2e} m")
    print(
        f"read_point_cloud: median {median * 1e3:.0f} ms = {size_mb / median:.0f} MB/s "
        f"(best {size_mb / best:.0f} MB/s, {args.repeat} runs)"
    )


if __name__ == "__main__":
    main()
