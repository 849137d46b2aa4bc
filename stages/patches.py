"""Stage: cut every labelled rectangle of data/raw into gripper-aligned 24x24 patches."""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig

from mmdelm.features.dataset import extract_patches
from mmdelm.features.patches import PatchSettings
from mmdelm.io import write_json
from stages._app import hydra_app

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> None:
    p = cfg.patches
    patches, summary = extract_patches(
        cfg.paths.raw,
        PatchSettings.from_config(p),
        depth_source=p.depth_source,
        on_missing_depth=p.on_missing_depth,
        on_invalid_rectangle=p.on_invalid_rectangle,
    )
    patches.save(cfg.paths.patches)
    write_json(Path(cfg.paths.metrics) / "patches.json", summary)
    log.info("%d rectangles (%d positive) from %d images -> %s; %d invalid rectangle(s) skipped",
             summary["rectangles"], summary["positives"], summary["images"], cfg.paths.patches,
             summary["invalid_rectangles"])


main = hydra_app(run)

if __name__ == "__main__":
    main()
