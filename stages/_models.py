"""What the stages that build models share: the configured models as specs, refused in one line.

A model is one class and one config file (:mod:`mmdelm.models.spec`); its node ``models.<name>``
is checked here, before any work: a bad ``_target_``, ``inputs`` or parameter, or a model name
(``sweep.model``, ``scorer.*``, ``regime.model``, ``train.model``) that is not a key of
``models``, prints one line naming the key and exits with status 2, as the config check does.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from typing import Any, NoReturn

from omegaconf import DictConfig

from mmdelm.config import EXIT_CONFIG
from mmdelm.models.spec import ModelSpec, model_spec, model_specs
from stages._app import to_dict


def _refuse(message: str) -> NoReturn:
    print(f"config: {message}", file=sys.stderr)
    raise SystemExit(EXIT_CONFIG)


def all_models(models: DictConfig) -> dict[str, ModelSpec]:
    """Every model of the ``models`` node, in Table 1's order."""
    try:
        return model_specs(to_dict(models))
    except ValueError as exc:
        _refuse(str(exc))


def one_model(models: DictConfig, name: Any, key: str) -> ModelSpec:
    """The model ``name`` of the ``models`` node, which the config key ``key`` names."""
    node: Mapping[str, Any] = to_dict(models)
    if not isinstance(name, str) or name not in node:
        _refuse(f"{key} = {name}: expected a model of `models` ({', '.join(node)}; "
                "add one with conf/models/<name>.yaml and -S +models=<name>)")
    try:
        return model_spec(name, node[name])
    except ValueError as exc:
        _refuse(str(exc))


def scorer_models(models: DictConfig, scorer: DictConfig) -> tuple[ModelSpec, ModelSpec | None, ModelSpec | None]:
    """The detection's final scoring model ``scorer.model``, its pruning model ``scorer.prune``
    at ``scorer.prune_n_hidden`` and its prefilter ``scorer.prefilter`` at
    ``scorer.prefilter_n_hidden`` (None for null), checked with every model of ``models``."""
    specs = all_models(models)
    for key in ("model", "prune", "prefilter"):
        name = scorer[key]
        if not (name in specs or (key != "model" and name is None)):
            _refuse(f"scorer.{key} = {name}: expected a model of `models` ({', '.join(specs)})"
                    + ("" if key == "model" else " or null"))

    def level(key: str) -> ModelSpec | None:
        name = scorer[key]
        return None if name is None else specs[name].replace(n_hidden=int(scorer[f"{key}_n_hidden"]))

    return specs[scorer.model], level("prune"), level("prefilter")
