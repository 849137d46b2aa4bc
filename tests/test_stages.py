"""Smoke test: every stage of dvc.yaml, in order, runs its `run(cfg)` on a tiny synthetic set and
writes every output dvc.yaml declares for it (so the code and the pipeline file agree)."""

from __future__ import annotations

import importlib
import json

import pytest
import yaml
from hydra import compose, initialize_config_dir

from tests.helpers import ROOT, stage_paths

@pytest.mark.slow
def test_every_stage_runs_and_writes_its_declared_outputs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # relative outputs (e.g. reports/plots) land here, not in the repo
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=[
            f"paths.data={tmp_path}/data", f"paths.metrics={tmp_path}/metrics", f"paths.reports={tmp_path}/reports",
            f"paths.cornell_real={ROOT}/tests/data/cornell-real",
            "data.synthetic.n_objects=6", "data.synthetic.images_per_object=2", "common.n_hidden=16",
            "splits.n_folds=3", "sweep.n_hidden=[8,16]", "sweep.lam=[1,100]", "sweep.fixed_n_hidden=16",
            "regime.fraction=0.5", "scorer.ranker.n_hidden=16",
        ])
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    for name, stage in stages.items():
        importlib.import_module(f"stages.{name}").run(cfg)
        for out in stage_paths(stage, ("outs", "metrics", "plots"), cfg.paths):
            assert (tmp_path / out).exists(), f"stage {name} did not write {out}"
    # the stages that fit or run models record their seconds and the flops of those kernels
    for name in ("cv", "sweep", "detection", "ship", "regime"):
        record = json.loads((tmp_path / "metrics" / f"{name}.json").read_text())
        assert record[f"{name}_s"] > 0 and record["gflop"] > 0, (name, record)
        # the ratio of the unrounded values; the seconds are recorded to 0.01 s (tiny stages here)
        seconds = record[f"{name}_s"]
        low, high = record["gflop"] / (seconds + 0.005), record["gflop"] / max(seconds - 0.005, 1e-9)
        assert low - 0.05 <= record["gflop_per_s"] <= high + 0.05, (name, record)
