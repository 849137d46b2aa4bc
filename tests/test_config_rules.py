"""The whole config is checked when a stage starts (mmdelm.config): a refused value is one line on
stderr naming the key, the value and what is allowed, exit status 2, no traceback, nothing written."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from mmdelm.config import EXIT_CONFIG, FLOAT_DTYPES, RULES, ConfigError, check_config, exit_on_config_error
from mmdelm.models.linalg.common import float_dtype
from mmdelm.models.registry import build_model
from tests.helpers import ROOT

# How dvc.yaml runs a stage: the run folder is the working directory, no Hydra output, logs on stdout.
HYDRA_QUIET = ["hydra.run.dir=.", "hydra.output_subdir=null", "hydra/job_logging=stdout", "hydra/hydra_logging=none"]


@pytest.fixture(scope="module", autouse=True)
def _hydra():
    """Hydra initialised once for the module's many compositions."""
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        yield


def _cfg(overrides: list[str]):
    return compose("config", overrides=overrides)


def _refusal(overrides: list[str]) -> str:
    with pytest.raises(ConfigError) as info:
        check_config(_cfg(overrides))
    return str(info.value)


@pytest.mark.parametrize("overrides", [[], ["sweep=paper"], ["data=cornell"],
                                       ["data=local", "data.path=/some/archive.zip", "model.lam=null"],
                                       ["model.lam=inf", "model.lam_ae=1e3", "model.k1=0", "scorer.prune=null"]])
def test_the_shipped_configs_pass(overrides):
    check_config(_cfg(overrides))


def test_params_yaml_passes():
    check_config(OmegaConf.create(yaml.safe_load((ROOT / "params.yaml").read_text())))


@pytest.fixture(scope="module")
def default(_hydra):
    """The default composed config (one composition; each test edits a copy)."""
    return _cfg([])


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("model.n_hidden", 2.5, "config: model.n_hidden = 2.5: expected an integer >= 1"),
        ("model.n_hidden", 0, "config: model.n_hidden = 0: expected an integer >= 1"),
        ("model.n_hidden", True, "config: model.n_hidden = true: expected an integer >= 1"),
        ("model.lam", 0, "config: model.lam = 0: expected a number > 0, inf or null"),
        ("model.lam", "abc", "config: model.lam = abc: expected a number > 0, inf or null"),
        ("model.lam_ae", -1, "config: model.lam_ae = -1: expected a number > 0, inf or null"),
        ("model.dtype", "float16", "config: model.dtype = float16: expected one of float32, float64"),
        ("model.k1", 1.5, "config: model.k1 = 1.5: expected an integer >= 0"),
        ("model.n_layers", -1, "config: model.n_layers = -1: expected an integer >= 0"),
        ("model.random_state", 0.5, "config: model.random_state = 0.5: expected an integer >= 0"),
        ("sweep.n_hidden", [500, 2.5], "config: sweep.n_hidden = [500, 2.5]: expected a non-empty list, each an integer >= 1"),
        ("sweep.lam", [], "config: sweep.lam = []: expected a non-empty list, each a number > 0 or inf"),
        ("sweep.lam", [1, None], "config: sweep.lam = [1, null]: expected a non-empty list, each a number > 0 or inf"),
        ("sweep.lam_scope", "some", "config: sweep.lam_scope = some: expected one of all, classifier"),
        ("evaluate.splits", ["imag"], 'config: evaluate.splits = ["imag"]: expected a non-empty list, each one of image, object'),
        ("patches.on_invalid_rectangle", "raise", "config: patches.on_invalid_rectangle = raise: expected one of skip, error"),
        ("patches.depth_source", "kinect", "config: patches.depth_source = kinect: expected one of auto, tiff, pcd"),
        ("splits.n_folds", 1, "config: splits.n_folds = 1: expected an integer >= 2"),
        ("regime.fraction", 0, "config: regime.fraction = 0: expected a number in (0, 1]"),
        ("data.source", "local", "config: data.path is not set: data=local needs the path of an archive or a folder"),
    ],
)
def test_a_refused_value_is_one_line_naming_key_value_and_what_is_allowed(default, key, value, message):
    cfg = default.copy()
    OmegaConf.update(cfg, key, value)
    with pytest.raises(ConfigError) as info:
        check_config(cfg)
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


def test_data_local_without_a_path_is_refused():
    assert _refusal(["data=local"]).startswith("config: data.path is not set: data=local")


def test_the_dtypes_are_the_ones_the_models_take():
    assert [float_dtype(d).name for d in FLOAT_DTYPES] == list(FLOAT_DTYPES)
    with pytest.raises(ValueError):
        float_dtype("float16")


def test_every_rule_names_a_key_of_the_composed_config(default):
    config = OmegaConf.to_container(default, resolve=True)
    for key in RULES:
        group, name = key.split(".")
        assert name in config[group], key


def test_the_registry_refuses_a_non_integral_size_instead_of_cutting_it(default):
    params = {**OmegaConf.to_container(default.model, resolve=True), "n_hidden": 2.5}
    for name in ("rgb", "mm_delm"):
        with pytest.raises(ValueError, match="model.n_hidden must be an int >= 1, got 2.5"):
            build_model(name, params)


def test_exit_on_config_error_prints_one_line_and_exits_2(default, capsys):
    cfg = default.copy()
    cfg.model.lam = 0
    with pytest.raises(SystemExit) as info:
        exit_on_config_error(cfg)
    assert info.value.code == EXIT_CONFIG == 2
    assert capsys.readouterr().err == "config: model.lam = 0: expected a number > 0, inf or null\n"


def _stage(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    """``python -m <args>`` run from an empty folder ``tmp_path/run`` with this checkout on the path."""
    run = tmp_path / "run"
    run.mkdir()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(ROOT)])}
    return subprocess.run([sys.executable, "-m", *args], cwd=run, env=env, capture_output=True, text=True,
                          timeout=300)


def test_a_stage_refuses_its_config_before_any_work(tmp_path):
    done = _stage(tmp_path, "stages.cv", "model.n_hidden=2.5", *HYDRA_QUIET)
    assert done.returncode == EXIT_CONFIG, done.stderr
    assert done.stderr == "config: model.n_hidden = 2.5: expected an integer >= 1\n"
    assert not any((tmp_path / "run").iterdir())  # no data/, metrics/ or Hydra output


def test_a_multirun_job_refuses_its_config(tmp_path):
    done = _stage(tmp_path, "stages.train", "-m", "model.n_hidden=2.5,100", f"hydra.sweep.dir={tmp_path}/sweep",
                  "hydra/hydra_logging=none", "hydra/job_logging=stdout")
    assert done.returncode == EXIT_CONFIG, done.stderr
    assert done.stderr.strip().splitlines() == ["config: model.n_hidden = 2.5: expected an integer >= 1"]
    assert not list(tmp_path.rglob("result.json")) and not any((tmp_path / "run").iterdir())
