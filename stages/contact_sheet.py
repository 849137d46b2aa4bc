"""Stage: a contact sheet of a few dataset images with their rectangles beside real Cornell ones."""

from __future__ import annotations

import logging
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from mmdelm.data.cornell import SampleFiles, find_samples, load_sample
from mmdelm.geometry import rectangle_problem
from mmdelm.report.contact_sheet import draw_rectangles, write_contact_sheet
from stages._app import hydra_app

log = logging.getLogger(__name__)


def _valid(rectangles: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """The rectangles (R, 4, 2) that pass the patch stage's validity rule (the ones it cuts)."""
    keep = [rectangle_problem(r, image_size) is None for r in rectangles]
    return rectangles[np.asarray(keep, dtype=bool)] if len(rectangles) else rectangles


def _panel(files: SampleFiles, label: str) -> tuple[str, np.ndarray]:
    sample = load_sample(files, fill_depth=False)
    size = sample.rgb.shape[:2]
    positives, negatives = _valid(sample.positives, size), _valid(sample.negatives, size)
    title = f"{label} pcd{files.image_id:04d}: {len(positives)} pos, {len(negatives)} neg"
    return title, draw_rectangles(sample.rgb, positives, negatives)


def real_samples(real_dir: str | Path, image_ids: Iterable[int]) -> list[SampleFiles]:
    """The files of each real image in ``image_ids``; a missing image raises FileNotFoundError naming it."""
    real_dir, image_ids = Path(real_dir), [int(i) for i in image_ids]
    if not real_dir.is_dir():
        raise FileNotFoundError(f"{real_dir}: no such folder (paths.cornell_real, the vendored real Cornell files)")
    real = {s.image_id: s for s in find_samples(real_dir)}
    missing = [real_dir / f"pcd{i:04d}r.png" for i in image_ids if i not in real]
    if missing:
        raise FileNotFoundError(
            f"real Cornell image(s) of contact_sheet.real_ids not found: {', '.join(map(str, missing))}"
        )
    return [real[i] for i in image_ids]


def run(cfg: DictConfig) -> None:
    real = real_samples(cfg.paths.cornell_real, cfg.contact_sheet.real_ids)  # checked first: fails fast
    samples = find_samples(cfg.paths.raw)
    picks = np.linspace(0, len(samples) - 1, min(cfg.contact_sheet.n_synthetic, len(samples)))
    panels = [_panel(samples[int(round(i))], cfg.data.source) for i in picks]
    panels += [_panel(files, "real") for files in real]
    out = Path(cfg.paths.figures) / "contact_sheet.png"
    write_contact_sheet(panels, out, title="Dataset samples (green: graspable, red: not)")
    log.info("contact sheet -> %s", out)


main = hydra_app(run)

if __name__ == "__main__":
    main()
