"""Cross-validation of several registered models at once, computing every shared piece once.

Each model's plan (:meth:`mmdelm.models.deep._DeepBase.plan`) is cut into one-layer units
(:meth:`mmdelm.models.ELMAEStack.layer_stacks`). A unit is identified by its inputs and its
parameters (name, seed, layer index, sizes, lambda, options), so two models that contain the
same unit compute the same code, and it is computed once: MM-DELM's RGB branch is the RGB-only
network's first ``k1`` layers, its depth branch the depth-only network's. Every model still gets
exactly the predictions it gets when fitted alone (tests/test_staged.py checks it bit for bit),
because the one-layer units compose into the stacks bit for bit.

Memory: a code (train and test rows) is kept only while a unit or readout still needs it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from collections import Counter
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mmdelm.features.dataset import PatchSet
from mmdelm.models._base import _jsonable_params
from mmdelm.models import BaseModel, RidgeReadout
from mmdelm.models.deep import Piece, input_name, join
from mmdelm.models.registry import ModelSpec, build_model, get_spec


def fold_model_path(folder: str | os.PathLike[str], split: str, fold: int) -> Path:
    """Where the cv stage saves the model fitted on fold ``fold`` of ``split``."""
    return Path(folder) / f"{split}-{fold}.npz"


def modality(patches: PatchSet, name: str) -> np.ndarray:
    """Feature matrix (N, d) of modality ``rgb`` (1728 YUV) or ``depth`` (576)."""
    array = getattr(patches, f"x_{name}", None)
    if array is None:
        raise ValueError(f"unknown modality {name!r}; the patch set has rgb and depth")
    return array


def model_inputs(spec: ModelSpec, patches: PatchSet, rows: np.ndarray) -> np.ndarray | list[np.ndarray]:
    """What the model of ``spec`` takes in ``fit`` / ``predict`` for the rectangles ``rows``."""
    arrays = [modality(patches, m)[rows] for m in spec.inputs]
    return arrays[0] if len(arrays) == 1 else arrays


@dataclass(frozen=True)
class Unit:
    """One layer (or a layer-less join / standardisation) of a model's plan.

    ``key`` identifies what it computes (equal keys: equal codes); ``inputs`` are modality names
    or keys of earlier units; ``piece`` is the unfitted one-layer step.
    """

    key: str
    inputs: tuple[str, ...]
    piece: Piece


def _unit_key(inputs: tuple[str, ...], piece: Piece) -> str:
    blob = json.dumps({
        "inputs": inputs,
        "standardizer": None if piece.standardizer is None else _jsonable_params(piece.standardizer.get_params()),
        "stack": None if piece.stack is None else _jsonable_params(piece.stack.get_params()),
    }, sort_keys=True, default=str)
    return "unit:" + hashlib.sha256(blob.encode()).hexdigest()[:20]


def plan_units(pieces: Sequence[Piece], modalities: Sequence[str]) -> list[Unit]:
    """A plan cut into one-layer units, its inputs resolved to ``modalities`` (the model's
    inputs in order). The last unit's code is the model's code."""
    produced = {input_name(j): m for j, m in enumerate(modalities)}
    units: list[Unit] = []
    for piece in pieces:
        inputs = tuple(produced[name] for name in piece.inputs)
        stacks = piece.stack.layer_stacks() if piece.stack is not None else [None]
        for i, stack in enumerate(stacks):
            one = Piece(piece.name, inputs, piece.standardizer if i == 0 else None, stack)
            key = _unit_key(inputs, one)
            units.append(Unit(key, inputs, one))
            inputs = (key,)
        produced[piece.name] = inputs[0]
    return units


@dataclass(frozen=True)
class FoldCode:
    """A code of a fold's train rows (n_train, d) and test rows (n_test, d), and the seconds
    spent fitting the pieces that made it (train code included) and transforming the test rows."""

    train: np.ndarray
    test: np.ndarray
    fit_seconds: float = 0.0
    predict_seconds: float = 0.0


def _fitted_model(model: BaseModel, units: Sequence[Unit], fitted: Mapping[str, Unit]) -> list[Piece]:
    """``model``'s plan with the fitted units put back into its pieces (no copies)."""
    plan = model.plan()
    by_piece: dict[str, list[Unit]] = {}
    for unit in units:
        by_piece.setdefault(unit.piece.name, []).append(fitted[unit.key])
    for piece in plan:
        done = by_piece[piece.name]
        piece.standardizer = done[0].piece.standardizer
        if piece.stack is not None:
            piece.stack.adopt_layers([u.piece.stack for u in done])
    return plan


def _lam_free_key(unit: Unit) -> str:
    """``unit``'s key with its lambda left out (the units of one lambda grid share it)."""
    stack = unit.piece.stack
    free = Piece(unit.piece.name, unit.inputs, unit.piece.standardizer,
                 None if stack is None else stack.__class__(**dict(stack.get_params(), lam=None)))
    return _unit_key(unit.inputs, free)


def model_codes(
    names: Sequence[str], params: Mapping[str, Any], patches: PatchSet, train: np.ndarray, test: np.ndarray,
    keep: Collection[str] = (), starts: dict[str, Any] | None = None,
) -> Iterator[tuple[str, FoldCode, list[Piece] | None]]:
    """Each registered model's last code (its readout's input) on the rows ``train`` / ``test``,
    in the order of ``names``, fitting every unit the models share once (hyper-parameters: the
    ``model`` config group), and for the models in ``keep`` their fitted plan (else None).

    ``starts``: a dict kept by the caller across calls that differ only in lambda (a lambda
    grid on one fold): the lambda-free work of every unit that reads a modality directly
    (:meth:`Piece.start`: random weights, hidden output, Gram) is computed by the first call and
    reused by the others; the codes are the same bit for bit.

    A model's seconds count all of its units, shared ones included: they are what the model
    costs alone (with ``starts``, the lambda-free work counts in the call that computed it).
    Codes nothing needs any more are released as it goes.
    """
    specs = [get_spec(name) for name in names]
    models = {spec.name: build_model(spec.name, params) for spec in specs}
    units = {spec.name: plan_units(models[spec.name].plan(), spec.inputs) for spec in specs}
    # How many readers each code still has: distinct units reading it, and models ending in it.
    readers: Counter[str] = Counter()
    for unit in {u.key: u for us in units.values() for u in us}.values():
        readers.update(unit.inputs)
    readers.update(us[-1].key for us in units.values())
    codes: dict[str, FoldCode] = {}
    modalities = {m for spec in specs for m in spec.inputs}
    rows_key = hashlib.sha256(np.ascontiguousarray(train).tobytes()).hexdigest()[:16]  # starts are per fold
    for spec in specs:
        for m in spec.inputs:
            if m not in codes:
                X = modality(patches, m)
                codes[m] = FoldCode(X[train], X[test])

    def release(key: str) -> None:
        readers[key] -= 1
        if readers[key] == 0:
            del codes[key]

    fitted: dict[str, Unit] = {}
    seconds: dict[str, tuple[float, float]] = {}  # unit key -> (fit, predict) seconds
    for spec in specs:
        for unit in units[spec.name]:
            if unit.key in fitted:  # computed already (its code may be released since)
                continue
            X_train = join([codes[k].train for k in unit.inputs])
            X_test = join([codes[k].test for k in unit.inputs])
            t0 = time.perf_counter()
            if starts is not None and unit.piece.stack is not None and all(k in modalities for k in unit.inputs):
                free = _lam_free_key(unit) + rows_key
                if free not in starts:
                    starts[free] = unit.piece.start(X_train)
                H_train = unit.piece.fit_start(starts[free])
            else:
                H_train = unit.piece.fit_transform(X_train)
            t1 = time.perf_counter()
            H_test = unit.piece.transform(X_test)
            seconds[unit.key] = (t1 - t0, time.perf_counter() - t1)
            fitted[unit.key] = unit
            codes[unit.key] = FoldCode(H_train, H_test)
            del X_train, X_test, H_train, H_test
            for k in unit.inputs:
                release(k)
        final = units[spec.name][-1].key
        own = [seconds[u.key] for u in units[spec.name]]
        pieces = _fitted_model(models[spec.name], units[spec.name], fitted) if spec.name in keep else None
        yield spec.name, FoldCode(codes[final].train, codes[final].test,
                                  sum(s[0] for s in own), sum(s[1] for s in own)), pieces
        release(final)


@dataclass(frozen=True)
class FoldPrediction:
    """One model on one fold: test labels (n_test,), readout scores (n_test, n_classes), and the
    seconds to fit its pieces and readout and to predict the test rows (as :func:`model_codes`
    counts them)."""

    predicted: np.ndarray
    scores: np.ndarray
    fit_seconds: float
    predict_seconds: float
    model: BaseModel | None = None


def readout_prediction(code: FoldCode, y_train: np.ndarray, readout: RidgeReadout) -> FoldPrediction:
    """Fit ``readout`` on the train code and predict the test rows; the code's times added
    (``.model``: the fitted readout)."""
    t0 = time.perf_counter()
    readout.fit(code.train, y_train)
    t1 = time.perf_counter()
    predicted = readout.predict(code.test)
    t2 = time.perf_counter()
    return FoldPrediction(predicted, readout.decision_function(code.test),
                          code.fit_seconds + (t1 - t0), code.predict_seconds + (t2 - t1), readout)


def cross_validate_fold(
    names: Sequence[str],
    params: Mapping[str, Any],
    patches: PatchSet,
    train: np.ndarray,
    test: np.ndarray,
    keep: Collection[str] = (),
    starts: dict[str, Any] | None = None,
) -> dict[str, FoldPrediction]:
    """Fit the registered models ``names`` on the rows ``train`` and predict the rows ``test``,
    computing each shared unit once; the models in ``keep`` come back fitted (``.model``).
    ``starts``: see :func:`model_codes`."""
    y_train = patches.label[train]
    out = {}
    for name, code, pieces in model_codes(names, params, patches, train, test, keep, starts):
        model = build_model(name, params)
        pred = readout_prediction(code, y_train, model.make_readout())
        if pieces is not None:
            readout = pred.model
            model.adopt(pieces, readout, [modality(patches, m).shape[1] for m in get_spec(name).inputs])
            pred = dataclasses.replace(pred, model=model)
        out[name] = pred
    return out
