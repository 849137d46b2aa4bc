"""Stage: bring the dataset into data/raw in the normalised Cornell layout, with a manifest.

`data.source` picks where it comes from: `synthetic` (the embedded default, generated here in
the exact Cornell format), `cornell` (the real release, downloaded from `data.urls`) or `local`
(`data.path`: an archive or an extracted folder you already have). `data.limits` bounds what
the archives may expand to.
"""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig

from mmdelm.data.download import ExtractLimits, prepare_raw
from mmdelm.synthetic import SyntheticConfig, generate_dataset
from mmdelm.io import write_json
from stages._app import hydra_app, to_dict

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> None:
    data = to_dict(cfg.data)
    generated: dict = {}
    populate = None
    if data["source"] == "synthetic":
        synthetic = SyntheticConfig(**data["synthetic"])

        def populate(folder: Path) -> None:
            generated.update(generate_dataset(folder, synthetic))

    manifest = prepare_raw(
        Path(cfg.paths.raw),
        data["source"],
        urls=data["urls"],
        cache_dir=Path(cfg.paths.download_cache),
        local_path=Path(data["path"]) if data["path"] else None,
        populate=populate,
        limits=ExtractLimits(**data["limits"]),
    )
    write_json(
        Path(cfg.paths.metrics) / "download.json",
        {"source": data["source"], "counts": manifest["counts"], "generated": generated},
    )
    log.info("data/raw ready from %s: %s", data["source"], manifest["counts"])


main = hydra_app(run)

if __name__ == "__main__":
    main()
