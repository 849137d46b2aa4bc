"""The one registry of the Table 1 models: name, label, paper accuracy, colour, inputs, factory.

Every consumer (the DVC stages, ``stages.train``, the sweep, Table 1, the report and its figures)
reads the models from :data:`REGISTRY`; nothing else lists them. A model is built from the
``model`` config group (``conf/model/<name>.yaml``: n_hidden, lam, lam_ae, k1, k2, n_layers,
dtype, random_state), so the mapping from config keys to estimator parameters, and with it the
seeding, lives in each entry's ``build`` alone.

Adding a model: one :class:`ModelSpec` in :data:`REGISTRY` plus ``conf/model/<name>.yaml``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from ..checks import check_int
from ..config import INTEGER_KEYS
from ._base import BaseModel
from .deep import MMDELM, DeepELM, ShallowFusionELM

#: Hyper-parameters every model reads from the ``model`` config group.
COMMON_KEYS = ("n_hidden", "lam", "lam_ae", "dtype", "random_state")


@dataclass(frozen=True)
class ModelSpec:
    """One Table 1 model.

    name : registry key (also ``model.name`` and the key in every artifact)
    label : how tables and figures name it
    colour : its colour in every figure (hex)
    inputs : the patch modalities ``fit`` takes, in order (``"rgb"`` 1728 YUV features,
        ``"depth"`` 576 features); one input means ``fit(X, y)``, several ``fit([X, ...], y)``
    keys : the ``model.*`` config keys the model reads (its DVC params dependencies)
    build : the unfitted estimator from the ``model`` config group
    paper_accuracy : the paper's Table 1 accuracy (%, real Cornell data, image-wise), if any
    """

    name: str
    label: str
    colour: str
    inputs: tuple[str, ...]
    keys: tuple[str, ...]
    build: Callable[[Mapping[str, Any]], BaseModel]
    paper_accuracy: float | None = None


def _int(params: Mapping[str, Any], key: str) -> int:
    """``params[key]`` as an int within :data:`INTEGER_KEYS`; ValueError for anything else (2.5
    is refused, not cut to 2)."""
    return check_int(params[key], f"model.{key}", INTEGER_KEYS[key])


def _common(params: Mapping[str, Any]) -> dict[str, Any]:
    return dict(lam=params["lam"], lam_ae=params["lam_ae"], random_state=_int(params, "random_state"),
                dtype=params["dtype"])


def _deep(modality: str) -> Callable[[Mapping[str, Any]], BaseModel]:
    # Named after its modality: its first k1 layers are then MM-DELM's branch of that modality.
    def build(params: Mapping[str, Any]) -> BaseModel:
        return DeepELM(layer_sizes=(_int(params, "n_hidden"),) * _int(params, "n_layers"), name=modality,
                       **_common(params))

    return build


def _shallow_fusion(params: Mapping[str, Any]) -> BaseModel:
    return ShallowFusionELM(n_hidden=_int(params, "n_hidden"), n_layers=_int(params, "n_layers"), **_common(params))


def _mm_delm(params: Mapping[str, Any]) -> BaseModel:
    return MMDELM(n_hidden=_int(params, "n_hidden"), k1=_int(params, "k1"), k2=_int(params, "k2"), **_common(params))


#: Table 1's models in its row order. Colours: Okabe-Ito (colour-blind safe).
REGISTRY: dict[str, ModelSpec] = {
    spec.name: spec
    for spec in (
        ModelSpec("rgb", "RGB", "#D55E00", ("rgb",), COMMON_KEYS + ("n_layers",), _deep("rgb"), 87.47),
        ModelSpec("depth", "Depth", "#009E73", ("depth",), COMMON_KEYS + ("n_layers",), _deep("depth"), 90.52),
        ModelSpec("shallow_fusion", "Shallow fusion", "#CC79A7", ("rgb", "depth"), COMMON_KEYS + ("n_layers",),
                  _shallow_fusion, 90.39),
        ModelSpec("mm_delm", "Proposed method (MM-DELM)", "#0072B2", ("rgb", "depth"),
                  COMMON_KEYS + ("k1", "k2"), _mm_delm, 92.58),
    )
}


def get_spec(name: str) -> ModelSpec:
    """The registry entry ``name`` (a clear error for unknown names)."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown model {name!r}; registered: {', '.join(REGISTRY)}") from None


def build_model(name: str, params: Mapping[str, Any]) -> BaseModel:
    """The unfitted model ``name`` with the hyper-parameters of the ``model`` config group."""
    return get_spec(name).build(params)
