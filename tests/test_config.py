"""The committed params.yaml (what `dvc repro` reads) is exactly what Hydra composes from conf/."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from tests.helpers import ROOT, compose_conf, stage_paths



def test_params_yaml_equals_composed_conf():
    committed = yaml.safe_load((ROOT / "params.yaml").read_text())
    assert committed == compose_conf(), "params.yaml is stale: run `python -m stages.params`"


def test_every_artifact_path_derives_from_paths_data():
    paths = compose_conf(["paths.data=/scratch/run1"])["paths"]
    for key in ("raw", "download_cache", "patches", "splits"):
        assert paths[key].startswith("/scratch/run1/"), key


@pytest.mark.parametrize("option", ["synthetic", "synthetic_small", "cornell", "local"])
def test_data_options_compose(option):
    data = compose_conf([f"data={option}"])["data"]
    assert data["source"] in ("synthetic", "cornell", "local")
    if option == "cornell":
        assert len(data["urls"]) == 11 and all(u["url"].startswith("http") for u in data["urls"])
    if option == "synthetic":
        assert data["synthetic"]["n_objects"] == 282


def test_dvc_config_enables_hydra_composition():
    text = (ROOT / ".dvc" / "config").read_text()
    assert "[hydra]" in text and "enabled = true" in text


def test_every_model_config_file_builds_its_model_and_has_a_legend():
    from mmdelm.legend import legends
    from mmdelm.models.spec import model_spec

    names = sorted(p.stem for p in (ROOT / "conf" / "models").glob("*.yaml"))
    assert set(compose_conf()["models"]) <= set(names)
    for name in names:
        cfg = compose_conf([f"models=[{name}]"])
        assert list(cfg["models"]) == [name] and list(legends(cfg["legend"])) == [name]
        model_spec(name, cfg["models"][name]).build()  # every key the file sets is a parameter of its class


def test_dvc_exp_run_set_param_selects_config_groups(tmp_path):
    """`dvc exp run -S sweep=paper` composes with the group option, as `-S key=value` does."""
    from dvc.utils.hydra import compose_and_dump

    out = tmp_path / "params.yaml"
    compose_and_dump(out, str(ROOT / "conf"), None, "config", str(ROOT), ["sweep=paper", "common.n_hidden=2000"])
    params = yaml.safe_load(out.read_text())
    assert len(params["sweep"]["n_hidden"]) == 10 and len(params["sweep"]["lam"]) == 11
    assert params["common"]["n_hidden"] == 2000
    assert {m["n_hidden"] for m in params["models"].values()} == {2000}  # every model reads common.*


def test_params_script_refuses_overrides():
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "stages.params", "sweep=paper"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode != 0 and "dvc exp run -S sweep=paper" in done.stderr


def test_predict_default_model_is_where_the_ship_stage_writes_it():
    from mmdelm.predict import DEFAULT_MODEL

    cfg = compose_conf()
    assert DEFAULT_MODEL == Path(cfg["paths"]["model"]) / f"{cfg['scorer']['model']}.npz"


def test_the_report_stage_runs_after_every_other_stage():
    # the report reads every stage's results: each must be an ancestor of it in the DAG, or DVC
    # may run the report first and never rerun it when that stage's results change
    paths = yaml.safe_load((ROOT / "params.yaml").read_text())["paths"]
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    files = {name: ({d.rstrip("/") for d in stage_paths(s, ("deps",), paths)},
                    {o.rstrip("/") for o in stage_paths(s, ("outs", "metrics"), paths)})
             for name, s in stages.items()}

    def feeds(out: str, dep: str) -> bool:
        return dep == out or dep.startswith(out + "/") or out.startswith(dep + "/")

    parents = {s: {p for p, (_, outs) in files.items() if p != s and any(feeds(o, d) for o in outs for d in deps)}
               for s, (deps, _) in files.items()}
    ancestors, todo = set(), ["report"]
    while todo:
        for p in parents[todo.pop()] - ancestors:
            ancestors.add(p)
            todo.append(p)
    assert ancestors == set(files) - {"report"}
