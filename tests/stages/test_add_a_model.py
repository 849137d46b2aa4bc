"""Adding a model the way a user does: one new module and one new config file, nothing else edited.

In a tiny copy of this repository the test writes a model class with a hyper-parameter no other
model has (``gain``) into ``src/mmdelm/models/`` and its ``conf/models/gain_elm.yaml``, runs it
through DVC as the detection's scoring model too (``dvc exp run -S +models=gain_elm -S
scorer.model=gain_elm table1 predict_real``) and checks the new row of Table 1, that the model
was shipped (saved as its fitted attributes, with no persistence code) and ``mmdelm predict``
loaded it, that ``models.gain_elm.gain`` is a param of exactly the stages that read it, and that
editing the new module makes ``dvc status`` report cv stale. (Slow: one tiny pipeline run and
one experiment.)
"""

from __future__ import annotations

import json
import re
import textwrap

import pytest
import yaml

from tests.helpers import TINY_PROJECT, dvc, sh, tiny_project

pytestmark = pytest.mark.slow

#: Appended to conf/config.yaml of the copy: a few images, tiny models.
TINY = TINY_PROJECT + """common:
  n_hidden: 12
"""

#: The user's model: an ELM on inputs scaled by `gain`, fitted alone (no joint protocol).
MODULE = '''
"""An ELM classifier on its input multiplied by ``gain`` (a user's model)."""

import numpy as np

from mmdelm.models import BaseModel, ELMClassifier


class GainELM(BaseModel):
    def __init__(self, n_hidden: int = 20, gain: float = 1.0, random_state: int = 0):
        self.n_hidden = n_hidden
        self.gain = gain
        self.random_state = random_state

    def _elm(self) -> ELMClassifier:
        return ELMClassifier(n_hidden=self.n_hidden, random_state=self.random_state)

    def fit(self, X, y):
        self.elm_ = self._elm().fit(np.asarray(X) * self.gain, y)
        self.classes_ = self.elm_.classes_
        self.n_features_in_ = self.elm_.n_features_in_
        return self

    def predict(self, X):
        return self.elm_.predict(np.asarray(X) * self.gain)

    def decision_function(self, X):
        return self.elm_.decision_function(np.asarray(X) * self.gain)
'''

CONFIG = """# @package _global_
# A user's model: an ELM on the depth features scaled by `gain`.
models:
  gain_elm:
    _target_: mmdelm.models.gain_elm.GainELM
    inputs: [depth]
    n_hidden: 16
    gain: 2.0
    random_state: 0
legend:
  gain_elm: {label: Gain ELM (ours), colour: "#E69F00", paper_accuracy: null}
"""

ADDED = {"src/mmdelm/models/gain_elm.py", "conf/models/gain_elm.yaml"}


def params_of(stage: dict, params: dict) -> set[str]:
    """The leaf keys a dvc.yaml stage declares as params (templates resolved from ``params``)."""

    def value(key: str):
        node = params
        for part in key.split("."):
            node = node[part]
        return node

    def leaves(key: str, node) -> set[str]:
        if not isinstance(node, dict):
            return {key}
        return {leaf for k, v in node.items() for leaf in leaves(f"{key}.{k}", v)}

    out: set[str] = set()
    for entry in stage.get("params", []):
        key = re.sub(r"\$\{([\w.]+)\}", lambda m: str(value(m.group(1))), entry)
        out |= leaves(key, value(key))
    return out


def test_a_new_model_is_one_module_and_one_config_file(tmp_path):
    repo = tmp_path / "repo"
    tiny_project(repo, TINY)

    # the user's two files, and nothing else
    (repo / "src/mmdelm/models/gain_elm.py").write_text(MODULE)
    (repo / "conf/models/gain_elm.yaml").write_text(CONFIG)
    status = sh(repo, "git", "status", "--porcelain", "--untracked-files=all").splitlines()
    assert {line[3:] for line in status} == ADDED and all(line.startswith("??") for line in status)

    out = dvc(repo, "exp", "run", "-S", "+models=gain_elm", "-S", "scorer.model=gain_elm", "table1", "predict_real")
    assert all(f"Running stage '{stage}'" in out for stage in ("cv", "table1", "ship", "predict_real")), out

    table1 = (repo / "reports" / "table1.md").read_text()
    assert re.search(r"^\| Gain ELM \(ours\) \| \d+\.\d\d \+- \d+\.\d\d \|", table1, re.M), table1
    metrics = json.loads((repo / "metrics" / "table1.json").read_text())
    assert list(metrics["image"]) == ["rgb", "depth", "shallow_fusion", "mm_delm", "gain_elm"]

    # shipped as the scoring model and its ranker, and loaded by `mmdelm predict` (predict_real)
    assert {p.name for p in (repo / "data" / "model").iterdir()} == {
        "gain_elm.npz", "gain_elm.prune.npz", "gain_elm.prefilter.npz", "gain_elm.rank.npz"}
    prediction = json.loads((repo / "reports" / "predict" / "pcd0100r.json").read_text())
    assert prediction["model"]["model"] == "gain_elm" and prediction["model"]["ranker"]["model"] == "gain_elm"
    assert prediction["model"]["model_config"]["_target_"] == "mmdelm.models.gain_elm.GainELM"
    assert 1 <= len(prediction["grasps"]) <= prediction["top_k"]

    # the new key is a param of exactly the stages that read the whole `models` node
    params = yaml.safe_load((repo / "params.yaml").read_text())
    assert params["models"]["gain_elm"]["gain"] == 2.0
    stages = yaml.safe_load((repo / "dvc.yaml").read_text())["stages"]
    reading = {name for name, stage in stages.items() if "models.gain_elm.gain" in params_of(stage, params)}
    assert reading == {"cv", "detection", "ship", "report"}
    lock = yaml.safe_load((repo / "dvc.lock").read_text())["stages"]
    assert lock["cv"]["params"]["params.yaml"]["models"]["gain_elm"]["gain"] == 2.0
    assert "models" not in lock["table1"]["params"]["params.yaml"]
    assert "up to date" in dvc(repo, "status", "cv", "table1")

    # editing the new module makes cv stale (DVC tracks src/mmdelm/models/ whole for it)
    with open(repo / "src/mmdelm/models/gain_elm.py", "a") as fh:
        fh.write(textwrap.dedent("""
            # a user's edit
        """))
    status = dvc(repo, "status", "cv")
    assert re.search(r"cv:\s+changed deps:\s+modified:\s+src/mmdelm/models", status), status
