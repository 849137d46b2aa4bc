"""Generation speed of the synthetic Cornell stand-in (:func:`mmdelm.synthetic.generate_dataset`).

Generates the same small set (default 5 objects x 4 images) once per depth format into a
temporary folder and prints seconds per image, total and for rendering alone (render + label,
no file writing), so the cost of the writers shows up separately, and the mean size of the
scene files the oracle reads (:mod:`mmdelm.synthetic.oracle`).

    .venv/bin/python benchmarks/bench_synthetic.py [--objects 5] [--images-per-object 4] [--formats tiff pcd]

Target: well under 0.3 s per image with ``depth_format="tiff"`` (point clouds are slower: the
ASCII writer dominates).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from mmdelm.synthetic import SyntheticConfig, generate_dataset
from mmdelm.synthetic.dataset import make_backdrop, make_object_model, plan_dataset, render_image
from mmdelm.synthetic.oracle import SCENE_FOLDER


def render_only(config: SyntheticConfig) -> tuple[int, float]:
    """Images rendered and labelled (not written), seconds."""
    objects, images = plan_dataset(config)
    by_id = {o.object_id: o for o in objects}
    t0 = time.perf_counter()
    backdrops, models = {}, {}
    for image in images:
        if image.session not in backdrops:
            backdrops[image.session] = make_backdrop(config, image.session)
        if image.object_id not in models:
            models[image.object_id] = make_object_model(config, by_id[image.object_id], backdrops[image.session])
        render_image(config, image, backdrops[image.session], models[image.object_id])
    return len(images), time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=5)
    parser.add_argument("--images-per-object", type=float, default=4.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--formats", nargs="+", default=["tiff", "pcd"], choices=["tiff", "pcd", "both"])
    args = parser.parse_args()
    base = dict(n_objects=args.objects, images_per_object=args.images_per_object, seed=args.seed)

    n, seconds = render_only(SyntheticConfig(**base))
    print(f"render + label only   : {n} images, {seconds:.2f} s, {seconds / n:.3f} s/image")
    for fmt in args.formats:
        config = SyntheticConfig(**base, depth_format=fmt)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            summary = generate_dataset(Path(tmp) / "raw", config, progress=False)
            seconds = time.perf_counter() - t0
            scene_bytes = sum(p.stat().st_size for p in (Path(tmp) / "raw" / SCENE_FOLDER).iterdir())
        n = summary["images"]
        print(f"depth_format={fmt:<5}     : {n} images, {seconds:.2f} s, {seconds / n:.3f} s/image "
              f"({summary['rectangles']} rectangles; scene files {scene_bytes / n / 1e3:.0f} kB/image)")


if __name__ == "__main__":
    main()
