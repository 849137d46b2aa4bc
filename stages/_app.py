"""What every stage shares: the Hydra entry point and config access helpers."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from mmdelm.models import linalg

# Relative to this file: stages/../conf. `dvc repro` points Hydra at params.yaml instead
# (see dvc.yaml), which is the same config composed once.
CONFIG_PATH = str(Path(__file__).resolve().parent.parent / "conf")


def hydra_app(run: Callable[[DictConfig], object]) -> Callable[[], None]:
    """Wrap ``run(cfg)`` as a Hydra app reading ``conf/config.yaml``."""

    @hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="config")
    def main(cfg: DictConfig) -> None:
        run(cfg)

    return main


def to_dict(node: DictConfig) -> dict:
    """Plain resolved dict of a config node (for library calls and for recording with results)."""
    return OmegaConf.to_container(node, resolve=True)  # type: ignore[return-value]


@contextmanager
def compute_record(stage: str) -> Iterator[dict[str, float]]:
    """Time the block and count the flops of the model kernels it runs
    (:func:`mmdelm.models.linalg.profile`); at exit the yielded dict holds ``<stage>_s`` (wall
    seconds), ``gflop`` (the kernels' analytic count) and ``gflop_per_s`` (their ratio), for the
    stage's metrics file: how far the stage runs from the machine's matrix-multiply peak."""
    record: dict[str, float] = {}
    start = time.perf_counter()
    with linalg.profile() as phases:
        yield record
    seconds = time.perf_counter() - start
    gflop = linalg.executed_gflop(phases)
    record.update({f"{stage}_s": round(seconds, 2), "gflop": round(gflop, 3),
                   "gflop_per_s": round(gflop / seconds, 1) if seconds > 0 else 0.0})
