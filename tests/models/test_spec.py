"""A model as the config names it (mmdelm.models.spec) and its legend (mmdelm.legend): what is
accepted, and every refusal in one line naming the key at fault."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mmdelm.legend import Legend, legends
from mmdelm.models import MMDELM, DeepELM, ShallowFusionELM
from mmdelm.models.spec import model_input, model_spec, model_specs
from tests.helpers import compose_conf


@pytest.fixture(scope="module")
def conf():
    return compose_conf()


def _refused(call, key: str) -> str:
    """The message of the ValueError ``call()`` raises: one line, starting with ``key``."""
    with pytest.raises(ValueError) as info:
        call()
    message = str(info.value)
    assert message.startswith(key) and "\n" not in message, message
    return message


def test_the_configured_models_are_their_classes_with_their_parameters(conf):
    specs = model_specs(conf["models"])
    assert list(specs) == ["rgb", "depth", "shallow_fusion", "mm_delm"]  # conf/config.yaml's order
    assert [type(s.build()) for s in specs.values()] == [DeepELM, DeepELM, ShallowFusionELM, MMDELM]
    assert specs["rgb"].inputs == ("rgb",) and specs["mm_delm"].inputs == ("rgb", "depth")
    model = specs["mm_delm"].build()
    assert {k: model.get_params()[k] for k in specs["mm_delm"].params} == specs["mm_delm"].params
    assert model.n_hidden == conf["common"]["n_hidden"] and model.k1 == conf["models"]["mm_delm"]["k1"]


def test_config_round_trips_through_model_spec_and_json(conf):
    specs = list(model_specs(conf["models"]).values())
    named = specs[-1].replace(modality_names=("colour", "range"), n_hidden=(8, 8, 6, 6))  # tuple parameters
    for spec in [*specs, named]:
        assert model_spec(spec.name, spec.config()) == spec
        # as results record it (predictions.npz, a shipped model's metadata): lists for tuples
        assert model_spec(spec.name, json.loads(json.dumps(spec.config()))) == spec
    assert named.config() == {**conf["models"]["mm_delm"], "modality_names": ("colour", "range"),
                              "n_hidden": (8, 8, 6, 6)}


def test_replace_sets_parameters_and_leaves_the_spec_as_it_was(conf):
    spec = model_spec("mm_delm", conf["models"]["mm_delm"])
    other = spec.replace(n_hidden=31, lam=7.0)
    assert other.build().get_params()["n_hidden"] == 31 and other.params["lam"] == 7.0
    assert (other.name, other.target, other.inputs) == (spec.name, spec.target, spec.inputs)
    assert spec.params == model_spec("mm_delm", conf["models"]["mm_delm"]).params


@pytest.mark.parametrize("name,params,key", [
    ("mm_delm", {"n_layers": 2}, "models.mm_delm.n_layers"),  # a DeepELM parameter MMDELM lacks
    ("rgb", {"lam": 2.0, "k1": 1}, "models.rgb.k1"),
])
def test_replace_refuses_a_parameter_the_class_does_not_take(conf, name, params, key):
    spec = model_spec(name, conf["models"][name])
    message = _refused(lambda: spec.replace(**params), key)
    assert "not a parameter of mmdelm.models.deep." in message and "(its parameters: n_hidden, lam" in message


def _node(**changes):
    node = {"_target_": "mmdelm.models.DeepELM", "inputs": ["depth"], "n_hidden": 8, "n_layers": 1}
    node.update(changes)
    return {k: v for k, v in node.items() if v is not None}


@pytest.mark.parametrize("node,key,problem", [
    (_node(k1=2), "models.m.k1", "not a parameter of mmdelm.models.deep.DeepELM"),
    (_node(layer_sizes=[8, 8]), "models.m.layer_sizes", "not a parameter of"),  # the old DeepELM's
    (_node(_target_=None), "models.m._target_", "is missing"),
    (_node(_target_="os.system"), "models.m._target_", "expected the dotted name of a model class in mmdelm.models"),
    (_node(_target_="builtins.eval"), "models.m._target_", "expected the dotted name of a model class"),
    (_node(_target_="mmdelm.config.check_config"), "models.m._target_", "in mmdelm.models"),
    (_node(_target_="mmdelm.models"), "models.m._target_", "expected the dotted name"),
    (_node(_target_=3), "models.m._target_", "expected the dotted name"),
    (_node(_target_="mmdelm.models.spec.ModelSpec"), "models.m._target_", "has no model class ModelSpec"),
    (_node(_target_="mmdelm.models.scratch.take"), "models.m._target_", "has no model class take"),
    (_node(_target_="mmdelm.models.NoSuchELM"), "models.m._target_", "has no model class NoSuchELM"),
    (_node(_target_="mmdelm.models.nosuch.ELM"), "models.m._target_", "cannot import mmdelm.models.nosuch"),
    (_node(inputs=None), "models.m.inputs", "expected distinct modalities of rgb, depth"),
    (_node(inputs=[]), "models.m.inputs", "expected distinct modalities"),
    (_node(inputs=["ir"]), "models.m.inputs", "expected distinct modalities"),
    (_node(inputs=["depth", "depth"]), "models.m.inputs", "expected distinct modalities"),
    (_node(inputs="depth"), "models.m.inputs", "expected distinct modalities"),
    (["depth"], "models.m:", "expected a mapping with _target_, inputs"),
])
def test_model_spec_refuses_a_bad_node_naming_the_key(node, key, problem):
    assert problem in _refused(lambda: model_spec("m", node), key)


def test_model_specs_refuses_no_models_and_names_the_model_at_fault(conf):
    _refused(lambda: model_specs({}), "models: expected at least one model")
    models = {**conf["models"], "depth": {**conf["models"]["depth"], "k2": 1}}
    _refused(lambda: model_specs(models), "models.depth.k2")


def test_legends_of_the_config(conf):
    labels = legends(conf["legend"])
    assert list(labels) == ["rgb", "depth", "shallow_fusion", "mm_delm"]
    assert labels["mm_delm"] == Legend("Proposed method (MM-DELM)", "#0072B2", 92.58)
    assert legends({"x": {"label": "X", "colour": "#000000", "paper_accuracy": None}})["x"].paper_accuracy is None
    assert legends({"x": {"label": "X", "colour": "#000000"}})["x"] == Legend("X", "#000000", None)
    assert legends({"x": {"label": "X", "colour": "#000000", "paper_accuracy": 90}})["x"].paper_accuracy == 90.0


@pytest.mark.parametrize("entry,key", [
    ({"colour": "#000000"}, "legend.x:"),
    ({"label": "X"}, "legend.x:"),
    ({"label": "X", "colour": "#000000", "color": "#111111"}, "legend.x:"),
    ("X", "legend.x:"),
    ({"label": "X", "colour": "#000000", "paper_accuracy": "92%"}, "legend.x.paper_accuracy = '92%'"),
    ({"label": "X", "colour": "#000000", "paper_accuracy": True}, "legend.x.paper_accuracy = True"),
])
def test_legends_refuse_a_bad_entry_naming_it(entry, key):
    message = _refused(lambda: legends({"rgb": {"label": "RGB", "colour": "#D55E00"}, "x": entry}), key)
    assert "expected" in message


def test_model_input_is_the_one_array_or_the_list_in_input_order():
    data = {"rgb": np.arange(12.0).reshape(4, 3), "depth": -np.arange(8.0).reshape(4, 2)}
    assert model_input(("rgb",), data) is data["rgb"]
    both = model_input(("depth", "rgb"), data, np.array([3, 1]))
    assert isinstance(both, list) and len(both) == 2
    np.testing.assert_array_equal(both[0], data["depth"][[3, 1]])
    np.testing.assert_array_equal(both[1], data["rgb"][[3, 1]])
