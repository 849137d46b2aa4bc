"""Extreme learning machines of the paper: classic ELM, ELM auto-encoders, deep and multi-modal models.

Public, scikit-learn-style models (``fit`` / ``predict`` / ``predict_proba`` /
``decision_function`` / ``score`` / ``get_params`` / ``set_params`` / ``save`` / ``load``):

* :class:`ELMClassifier` - classic single-hidden-layer ELM (random hidden layer + ridge readout);
* :class:`DeepELM` - ELM-AE stack on one input + readout (Table 1, RGB / depth rows);
* :class:`ShallowFusionELM` - ELM-AE stack on the concatenated modalities + readout (Fig. 3);
* :class:`MMDELM` - per-modality ELM-AE branches, shared ELM-AE layers, readout (Fig. 4, Alg. 1).

A model of the pipeline is one class and one config file (:mod:`mmdelm.models.spec`); models
that implement the protocol of :mod:`mmdelm.models.joint` (the three deep ones) are fitted
together, sharing what their plans (:mod:`mmdelm.models.plan`) have in common.

Building blocks (composing them reproduces the models bit for bit):
:class:`Standardizer`, :class:`ELMAutoEncoder`, :class:`ELMAEStack`, :class:`RidgeReadout`,
:func:`layer_rng`; numerical kernels: :func:`solve_ridge` (and :func:`ridge_system`, its
lambda-free part), :func:`polar_factor`,
:func:`procrustes`, :func:`random_orthonormal`, :func:`gram`; the scratch memory that fits reuse:
:mod:`mmdelm.models.scratch`.
"""

from . import scratch
from ._base import (
    BaseModel,
    ModelFileError,
    NotFittedError,
    clone,
    layer_rng,
    load_model,
    load_model_with_metadata,
    resolve_seed,
    stack_name_hash,
)
from .autoencoder import ELMAEStack, ELMAutoEncoder, LayerStart, reuse_random_weights
from .deep import MMDELM, DeepELM, ShallowFusionELM
from .elm import ELMClassifier, RidgeReadout, random_hidden_weights
from .linalg.common import NumericalWarning, SolveInfo
from .linalg.orthonormal import random_orthonormal
from .linalg.polar import polar_factor, procrustes
from .linalg.ridge import RidgeSystem, gram, ridge_system, solve_ridge
from .preprocessing import Standardizer

load = load_model

__all__ = [
    "BaseModel",
    "ModelFileError",
    "NotFittedError",
    "NumericalWarning",
    "SolveInfo",
    "clone",
    "layer_rng",
    "resolve_seed",
    "stack_name_hash",
    "load",
    "load_model",
    "load_model_with_metadata",
    "Standardizer",
    "ELMAutoEncoder",
    "ELMAEStack",
    "LayerStart",
    "reuse_random_weights",
    "RidgeReadout",
    "ELMClassifier",
    "DeepELM",
    "ShallowFusionELM",
    "MMDELM",
    "random_hidden_weights",
    "gram",
    "solve_ridge",
    "ridge_system",
    "RidgeSystem",
    "polar_factor",
    "procrustes",
    "random_orthonormal",
    "scratch",
]
