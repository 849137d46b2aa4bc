"""The whole config is checked when a stage starts (mmdelm.config): a refused value is one line on
stderr naming the key, the value and what is allowed, exit status 2, no traceback, nothing written."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.initialize import get_gh_backup, restore_gh_from_backup
from omegaconf import OmegaConf

from mmdelm.config import (EXIT_CONFIG, FLOAT_DTYPES, MODEL_PARAMETERS, RULES, ConfigError, check_config,
                           exit_on_config_error)
from mmdelm.evaluation.splits import make_splits, save_splits
from mmdelm.models.linalg.common import float_dtype
from mmdelm.models.spec import model_spec
from tests.helpers import ROOT, small_patches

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
                                       ["data=local", "data.path=/some/archive.zip", "common.lam=null"],
                                       ["common.lam=inf", "common.lam_ae=1e3", "models.mm_delm.k1=0",
                                        "scorer.prune=null"],
                                       ["models.rgb.n_hidden=[24,16]", "models.depth.lam=null",
                                        "legend.rgb.paper_accuracy=null"]])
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
        ("common.n_hidden", 2.5, "config: common.n_hidden = 2.5: expected an integer >= 1"),
        ("common.n_hidden", 0, "config: common.n_hidden = 0: expected an integer >= 1"),
        ("common.n_hidden", True, "config: common.n_hidden = true: expected an integer >= 1"),
        ("common.lam", 0, "config: common.lam = 0: expected a number > 0, inf or null"),
        ("common.lam", "abc", "config: common.lam = abc: expected a number > 0, inf or null"),
        ("common.lam_ae", -1, "config: common.lam_ae = -1: expected a number > 0, inf or null"),
        ("common.dtype", "float16", "config: common.dtype = float16: expected one of float32, float64"),
        ("common.n_layers", -1, "config: common.n_layers = -1: expected an integer >= 0"),
        ("common.random_state", 0.5, "config: common.random_state = 0.5: expected an integer >= 0"),
        # one model's own parameters: MODEL_PARAMETERS, whichever model sets them
        ("models.mm_delm.k1", 2.5, "config: models.mm_delm.k1 = 2.5: expected an integer >= 0"),
        ("models.mm_delm.k2", -1, "config: models.mm_delm.k2 = -1: expected an integer >= 0"),
        ("models.rgb.n_hidden", 0, "config: models.rgb.n_hidden = 0: expected an integer >= 1, or a list of them"),
        ("models.rgb.n_hidden", [24, 2.5],
         "config: models.rgb.n_hidden = [24, 2.5]: expected an integer >= 1, or a list of them"),
        ("models.depth.lam", "abc", "config: models.depth.lam = abc: expected a number > 0, inf or null"),
        ("models.shallow_fusion.dtype", "float16",
         "config: models.shallow_fusion.dtype = float16: expected one of float32, float64"),
        ("models.depth.random_state", -1, "config: models.depth.random_state = -1: expected an integer >= 0"),
        ("legend.mm_delm.paper_accuracy", "abc",
         "config: legend.mm_delm.paper_accuracy = 'abc': expected a number or null"),
        ("legend.rgb", {"label": "RGB"}, "config: legend.rgb: expected label, colour and (optionally) paper_accuracy"),
        ("sweep.n_hidden", [500, 2.5], "config: sweep.n_hidden = [500, 2.5]: expected a non-empty list, each an integer >= 1"),
        ("sweep.lam", [], "config: sweep.lam = []: expected a non-empty list, each a number > 0 or inf"),
        ("sweep.lam", [1, None], "config: sweep.lam = [1, null]: expected a non-empty list, each a number > 0 or inf"),
        ("sweep.lam_scope", "some", "config: sweep.lam_scope = some: expected one of all, classifier"),
        ("evaluate.splits", ["imag"], 'config: evaluate.splits = ["imag"]: expected a non-empty list, each one of image, object'),
        ("patches.on_invalid_rectangle", "raise", "config: patches.on_invalid_rectangle = raise: expected one of skip, error"),
        ("patches.depth_source", "kinect", "config: patches.depth_source = kinect: expected one of auto, tiff, pcd"),
        ("splits.n_folds", 1, "config: splits.n_folds = 1: expected an integer >= 2"),
        ("regime.fraction", 0, "config: regime.fraction = 0: expected a number in (0, 1]"),
        ("scorer.prune_weight", 1.0, "config: scorer.prune_weight = 1.0: expected a number in [0, 1)"),
        ("scorer.prune_weight", "0.2", "config: scorer.prune_weight = 0.2: expected a number in [0, 1)"),
        ("data.source", "local", "config: data.path is not set: data=local needs the path of an archive or a folder"),
    ],
)
def test_a_refused_value_is_one_line_naming_key_value_and_what_is_allowed(default, key, value, message):
    cfg = default.copy()
    OmegaConf.update(cfg, key, value, merge=False)  # a mapping replaces the node
    with pytest.raises(ConfigError) as info:
        check_config(cfg)
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


def test_a_config_without_models_is_refused(default):
    cfg = default.copy()
    OmegaConf.update(cfg, "models", {}, merge=False)
    with pytest.raises(ConfigError) as info:
        check_config(cfg)
    assert str(info.value) == "config: models: expected at least one model (conf/models/<name>.yaml)"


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


def test_every_model_parameter_rule_names_a_parameter_of_a_configured_model(default):
    models = OmegaConf.to_container(default.models, resolve=True)
    assert set(MODEL_PARAMETERS) <= {key for node in models.values() for key in node}


def test_the_models_refuse_a_non_integral_size_instead_of_cutting_it(default):
    models = OmegaConf.to_container(default.models, resolve=True)
    for name in ("rgb", "mm_delm"):
        with pytest.raises(ValueError, match="n_hidden must be an int >= 1, got 2.5"):
            model_spec(name, {**models[name], "n_hidden": 2.5}).build().plan()


def test_exit_on_config_error_prints_one_line_and_exits_2(default, capsys):
    cfg = default.copy()
    cfg.common.lam = 0
    with pytest.raises(SystemExit) as info:
        exit_on_config_error(cfg)
    assert info.value.code == EXIT_CONFIG == 2
    assert capsys.readouterr().err == "config: common.lam = 0: expected a number > 0, inf or null\n"


def _stage(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    """``python -m <args>`` run from an empty folder ``tmp_path/run`` with this checkout on the path."""
    run = tmp_path / "run"
    run.mkdir()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(ROOT)])}
    return subprocess.run([sys.executable, "-m", *args], cwd=run, env=env, capture_output=True, text=True,
                          timeout=300)


def test_a_stage_refuses_its_config_before_any_work(tmp_path):
    done = _stage(tmp_path, "stages.cv", "common.n_hidden=2.5", *HYDRA_QUIET)
    assert done.returncode == EXIT_CONFIG, done.stderr
    assert done.stderr == "config: common.n_hidden = 2.5: expected an integer >= 1\n"
    assert not any((tmp_path / "run").iterdir())  # no data/, metrics/ or Hydra output


def test_a_multirun_job_refuses_its_config(tmp_path):
    done = _stage(tmp_path, "stages.train", "-m", "common.n_hidden=2.5,100", f"hydra.sweep.dir={tmp_path}/sweep",
                  "hydra/hydra_logging=none", "hydra/job_logging=stdout")
    assert done.returncode == EXIT_CONFIG, done.stderr
    assert done.stderr.strip().splitlines() == ["config: common.n_hidden = 2.5: expected an integer >= 1"]
    assert not list(tmp_path.rglob("result.json")) and not any((tmp_path / "run").iterdir())


@pytest.fixture
def stage_inputs(tmp_path, monkeypatch):
    """The working directory ``tmp_path``, holding what the model-building stages read (the
    patch and splits artifacts, metrics/download.json), so that only the config can stop them."""
    monkeypatch.chdir(tmp_path)
    patches = small_patches()
    patches.save("data/patches.npz")
    save_splits("data/splits.npz", make_splits(patches.image_id, patches.object_id, patches.label))
    Path("metrics").mkdir()
    Path("metrics/download.json").write_text(json.dumps({"source": "test", "counts": {"images": 40}}))
    return tmp_path


def _run_in_process(module: str, overrides: list[str], monkeypatch) -> int | str | None:
    """``python -m <module> <overrides>`` run in this process (its Hydra entry point, without a
    new interpreter's seconds of imports); its exit status."""
    # as HYDRA_QUIET, but leaving this process's logging as pytest set it up
    monkeypatch.setattr(sys, "argv", [module, *overrides, "hydra.run.dir=.", "hydra.output_subdir=null",
                                      "hydra/job_logging=none", "hydra/hydra_logging=none"])
    backup = get_gh_backup()  # the module's Hydra (_hydra): the entry point initialises its own
    GlobalHydra.instance().clear()
    try:
        with pytest.raises(SystemExit) as info:
            importlib.import_module(module).main()
    finally:
        restore_gh_from_backup(backup)
    return info.value.code


@pytest.mark.parametrize("stage, override, message", [
    ("stages.sweep", "sweep.model=nope", "config: sweep.model = nope: expected a model of `models` (rgb, depth, "),
    ("stages.cv", "scorer.model=nope", "config: scorer.model = nope: expected a model of `models`"),
    ("stages.ship", "scorer.model=nope", "config: scorer.model = nope: expected a model of `models`"),
    ("stages.ship", "scorer.prune=nope", "config: scorer.prune = nope: expected a model of `models`"),
    ("stages.detection", "scorer.prune=nope", "config: scorer.prune = nope: expected a model of `models`"),
    ("stages.detection", "scorer.prefilter=nope", "config: scorer.prefilter = nope: expected a model of `models`"),
    ("stages.ship", "detect.prefilter_keep=100",
     "config: invalid detection settings: prefilter_keep (100) must be >= cascade_keep (170)"),
    ("stages.detection", "detect.smooth_weight=1.5",
     "config: invalid detection settings: smooth_weight must be in [0, 1], got 1.5"),
    ("stages.regime", "regime.model=nope", "config: regime.model = nope: expected a model of `models`"),
    ("stages.cv", "models.mm_delm._target_=os.system",
     "config: models.mm_delm._target_ = 'os.system': expected the dotted name of a model class in mmdelm.models"),
    ("stages.cv", "+models.rgb.bogus=1", "config: models.rgb.bogus: not a parameter of mmdelm.models.deep.DeepELM"),
    # the settings the library refuses (stages/_checked.py), before any work too
    ("stages.detection", "scorer.ranker.images=0", "config: scorer.ranker.images must be an int >= 1, got 0"),
    ("stages.ship", "scorer.ranker.positive_iou=0.1",
     "config: scorer.ranker: negative_iou (0.25) must be below positive_iou (0.1)"),
    ("stages.ship", "+scorer.ranker.colour=1", "config: scorer.ranker: unknown keys ['colour']"),
    ("stages.report", "report.n_failure_images=0", "config: report.n_failure_images must be an int >= 1, got 0"),
])
def test_a_stage_refuses_a_model_it_cannot_build_before_any_work(stage_inputs, monkeypatch, capsys, stage,
                                                                  override, message):
    before = sorted(stage_inputs.rglob("*"))
    assert _run_in_process(stage, [override], monkeypatch) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert err.startswith(message) and err.count("\n") == 1 and err.endswith("\n"), err  # no traceback
    assert sorted(stage_inputs.rglob("*")) == before  # nothing written
