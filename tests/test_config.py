"""The committed params.yaml (what `dvc repro` reads) is exactly what Hydra composes from conf/."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parent.parent


def compose_conf(overrides: list[str] | None = None) -> dict:
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=overrides or [])
    return OmegaConf.to_container(cfg, resolve=True)


def test_params_yaml_equals_composed_conf():
    committed = yaml.safe_load((ROOT / "params.yaml").read_text())
    assert committed == compose_conf(), "params.yaml is stale: run `python -m stages.params`"


def test_every_artifact_path_derives_from_paths_data():
    paths = compose_conf(["paths.data=/scratch/run1"])["paths"]
    for key in ("raw", "download_cache", "patches", "splits"):
        assert paths[key].startswith("/scratch/run1/"), key


@pytest.mark.parametrize("option", ["synthetic", "synthetic_full", "cornell", "local"])
def test_data_options_compose(option):
    data = compose_conf([f"data={option}"])["data"]
    assert data["source"] in ("synthetic", "cornell", "local")
    if option == "cornell":
        assert len(data["urls"]) == 11 and all(u["url"].startswith("http") for u in data["urls"])
    if option == "synthetic_full":
        assert data["synthetic"]["n_objects"] == 282


def test_dvc_config_enables_hydra_composition():
    text = (ROOT / ".dvc" / "config").read_text()
    assert "[hydra]" in text and "enabled = true" in text
