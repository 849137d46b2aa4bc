"""A model as the config names it: its class, the patch modalities it reads, its own parameters.

Every model of the pipeline is one class and one config file, ``conf/models/<name>.yaml``,
composed into two nodes of the config:

- ``models.<name>``: ``_target_``, the dotted name of the class (inside :data:`MODEL_PACKAGE`,
  so that DVC, which tracks that package whole for every stage that builds models from the
  config, sees the code it runs); ``inputs``, the modalities ``fit`` takes in order
  (:data:`MODALITIES`); every other key a constructor parameter of that class, and nothing else
  (a key the class does not take is refused by name). :func:`model_specs` reads this node.
- ``legend.<name>``: ``label``, ``colour`` and ``paper_accuracy``, what tables and figures show
  (:mod:`mmdelm.legend`). Kept apart so that relabelling a model reruns the report, not the models.

A model class follows the scikit-learn estimator API of :class:`~mmdelm.models.BaseModel`; one
that also implements the protocol of :mod:`mmdelm.models.joint` shares its pieces with the other
models when they are fitted together.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._base import BaseModel

__all__ = ["MODALITIES", "MODEL_PACKAGE", "ModelSpec", "model_class", "model_input", "model_spec", "model_specs"]

#: The patch modalities a model may read: 1728 YUV colour features, 576 depth features.
MODALITIES = ("rgb", "depth")
#: Where a ``_target_`` must live: the package DVC tracks whole for the model-building stages.
MODEL_PACKAGE = "mmdelm.models"
#: Keys of ``models.<name>`` that are not constructor parameters.
SPEC_KEYS = ("_target_", "inputs")


def model_class(target: Any, where: str = "_target_") -> type[BaseModel]:
    """The model class named by the dotted ``target`` (``mmdelm.models.deep.MMDELM``); ValueError
    naming ``where`` when it is not a class of :data:`MODEL_PACKAGE` derived from BaseModel."""
    if not isinstance(target, str) or not target.startswith(MODEL_PACKAGE + ".") or target.count(".") < 2:
        raise ValueError(f"{where} = {target!r}: expected the dotted name of a model class in "
                         f"{MODEL_PACKAGE} (src/mmdelm/models/, which DVC tracks), e.g. mmdelm.models.MMDELM")
    module_name, _, class_name = target.rpartition(".")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"{where} = {target}: cannot import {module_name} ({exc})") from None
    cls = getattr(module, class_name, None)
    if not (inspect.isclass(cls) and issubclass(cls, BaseModel)):
        raise ValueError(f"{where} = {target}: {module_name} has no model class {class_name} "
                         "(a subclass of mmdelm.models.BaseModel)")
    return cls


@dataclass(frozen=True)
class ModelSpec:
    """One model of the config: ``name`` (its key in every artifact), ``target`` (the dotted
    class name), ``inputs`` (modalities, in the order ``fit`` takes them: one means
    ``fit(X, y)``, several ``fit([X, ...], y)``) and ``params`` (its constructor parameters)."""

    name: str
    target: str
    inputs: tuple[str, ...]
    params: Mapping[str, Any] = field(default_factory=dict)

    def model_class(self) -> type[BaseModel]:
        return model_class(self.target, f"models.{self.name}._target_")

    def build(self) -> BaseModel:
        """The unfitted model."""
        return self.model_class()(**self.params)

    def replace(self, **params: Any) -> "ModelSpec":
        """This spec with ``params`` set (a stage's grid point); ValueError for a parameter the
        class does not take."""
        _check_params(self.name, self.model_class(), params)
        return ModelSpec(self.name, self.target, self.inputs, {**self.params, **params})

    def config(self) -> dict[str, Any]:
        """The ``models.<name>`` node this spec reads from (what results record)."""
        return {"_target_": self.target, "inputs": list(self.inputs), **self.params}


def model_input(inputs: Sequence[str], data: Mapping[str, np.ndarray],
                rows: np.ndarray | None = None) -> np.ndarray | list[np.ndarray]:
    """What a model that reads the modalities ``inputs`` takes in ``fit`` / ``predict``: the
    (N, d) array of its one modality, or the list of them in ``inputs`` order; ``data`` maps a
    modality to its feature matrix, ``rows`` picks rows of each (default: all)."""
    arrays = [data[m] if rows is None else data[m][rows] for m in inputs]
    return arrays[0] if len(arrays) == 1 else arrays


def _check_params(name: str, cls: type[BaseModel], params: Mapping[str, Any]) -> None:
    accepted = cls._get_param_names()
    unknown = [key for key in params if key not in accepted]
    if unknown:
        raise ValueError(f"models.{name}.{unknown[0]}: not a parameter of {cls.__module__}.{cls.__name__} "
                         f"(its parameters: {', '.join(accepted)})")


def model_spec(name: str, node: Mapping[str, Any]) -> ModelSpec:
    """The spec of ``models.<name>`` (a plain mapping); ValueError naming the key at fault."""
    if not isinstance(node, Mapping):
        raise ValueError(f"models.{name}: expected a mapping with _target_, inputs and the model's "
                         f"parameters, got {node!r}")
    if "_target_" not in node:
        raise ValueError(f"models.{name}._target_ is missing: the dotted name of the model class")
    cls = model_class(node["_target_"], f"models.{name}._target_")
    inputs = node.get("inputs")
    if (not isinstance(inputs, (list, tuple)) or not inputs or len(set(inputs)) != len(inputs)
            or any(m not in MODALITIES for m in inputs)):
        raise ValueError(f"models.{name}.inputs = {inputs!r}: expected distinct modalities of "
                         f"{', '.join(MODALITIES)}, in the order fit takes them")
    params = {k: (tuple(v) if isinstance(v, list) else v) for k, v in node.items() if k not in SPEC_KEYS}
    _check_params(name, cls, params)
    return ModelSpec(name, node["_target_"], tuple(inputs), params)


def model_specs(models: Mapping[str, Any]) -> dict[str, ModelSpec]:
    """Every model of the ``models`` node, in its order (Table 1's row order)."""
    if not isinstance(models, Mapping) or not models:
        raise ValueError("models: expected at least one model (conf/models/<name>.yaml)")
    return {name: model_spec(name, node) for name, node in models.items()}
