"""Stage: a contact sheet of a few dataset images with their rectangles beside real Cornell ones."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from mmdelm.data.cornell import SampleFiles, find_samples, load_sample
from mmdelm.report.contact_sheet import draw_rectangles, write_contact_sheet
from stages._app import hydra_app

log = logging.getLogger(__name__)


def _panel(files: SampleFiles, label: str) -> tuple[str, np.ndarray]:
    sample = load_sample(files, fill_depth=False)
    title = f"{label} pcd{files.image_id:04d}: {len(sample.positives)} pos, {len(sample.negatives)} neg"
    return title, draw_rectangles(sample.rgb, sample.positives, sample.negatives)


def run(cfg: DictConfig) -> None:
    samples = find_samples(cfg.paths.raw)
    picks = np.linspace(0, len(samples) - 1, min(cfg.contact_sheet.n_synthetic, len(samples)))
    panels = [_panel(samples[int(round(i))], cfg.data.source) for i in picks]
    real_dir = Path(cfg.paths.cornell_real)
    real = {s.image_id: s for s in find_samples(real_dir)} if real_dir.is_dir() else {}
    for image_id in cfg.contact_sheet.real_ids:
        if image_id in real:
            panels.append(_panel(real[image_id], "real"))
        else:
            log.warning("real Cornell image %04d not found under %s: left out", image_id, real_dir)
    out = Path(cfg.paths.figures) / "contact_sheet.png"
    write_contact_sheet(panels, out, title="Dataset samples (green: graspable, red: not)")
    log.info("contact sheet -> %s", out)


main = hydra_app(run)

if __name__ == "__main__":
    main()
