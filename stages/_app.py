"""What every stage shares: the Hydra entry point and config access helpers."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from mmdelm.config import exit_on_config_error

# Relative to this file: stages/../conf. `dvc repro` points Hydra at params.yaml instead
# (see dvc.yaml), which is the same config composed once.
CONFIG_PATH = str(Path(__file__).resolve().parent.parent / "conf")


def hydra_app(run: Callable[[DictConfig], object]) -> Callable[[], None]:
    """Wrap ``run(cfg)`` as a Hydra app reading ``conf/config.yaml`` that first checks the
    config (:func:`mmdelm.config.check_config`)."""

    @hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="config")
    def main(cfg: DictConfig) -> None:
        exit_on_config_error(cfg)  # the whole config, before any work: one line and exit 2 if refused
        run(cfg)

    return main


def to_dict(node: DictConfig) -> dict:
    """Plain resolved dict of a config node (for library calls and for recording with results)."""
    return OmegaConf.to_container(node, resolve=True)  # type: ignore[return-value]
