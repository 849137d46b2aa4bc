"""Fitting several models on the same rows at once, computing every piece they share once.

The protocol a model implements to take part (the three deep models do):

- ``plan(seed=None) -> list[Piece]``: its unfitted steps (:mod:`mmdelm.models.plan`);
- ``make_readout() -> RidgeReadout``: its unfitted readout, exactly as ``fit`` builds it;
- ``adopt(pieces, readout, n_features_in) -> model``: itself, fitted, from its plan's pieces
  fitted in order and the readout fitted on the last code.

A model without these (:func:`is_joint` is False: an :class:`~mmdelm.models.ELMClassifier`, or
a user's model with only ``fit`` / ``predict`` / ``decision_function``) is fitted alone.

Each plan is cut into one-layer units (:meth:`mmdelm.models.ELMAEStack.layer_stacks`). A unit
is identified by its inputs and its parameters (name, seed, layer index, sizes, lambda,
options), so two models that contain the same unit compute the same code, and it is computed
once: MM-DELM's RGB branch is the RGB-only network's first ``k1`` layers, its depth branch the
depth-only network's. Every model still gets exactly the predictions it gets when fitted alone
(tests/models/test_joint.py checks it bit for bit), because the one-layer units compose into the
stacks bit for bit. Memory: a code (train and test rows) is kept only while a unit or readout
still needs it.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections import Counter
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._base import BaseModel, _jsonable_params
from .elm import RidgeReadout
from .plan import Piece, input_name, join
from .spec import model_input

__all__ = ["Member", "FoldCode", "FoldPrediction", "is_joint", "model_codes", "fit_predict", "readout_prediction"]

#: The methods of the protocol (the module docstring).
PROTOCOL = ("plan", "make_readout", "adopt")


def is_joint(model: BaseModel) -> bool:
    """Whether ``model`` implements the joint-fitting protocol."""
    return all(callable(getattr(model, name, None)) for name in PROTOCOL)


@dataclass(frozen=True)
class Member:
    """One model of a joint fit: its ``name``, the unfitted ``model`` and the keys of its
    ``inputs`` in the data mapping, in the order ``fit`` takes them."""

    name: str
    model: BaseModel
    inputs: tuple[str, ...]


def member_inputs(member: Member, data: Mapping[str, np.ndarray], rows: np.ndarray) -> np.ndarray | list[np.ndarray]:
    """What ``member.model`` takes in ``fit`` / ``predict`` for the rows ``rows``."""
    return model_input(member.inputs, data, rows)


@dataclass(frozen=True)
class Unit:
    """One layer (or a layer-less join / standardisation) of a model's plan.

    ``key`` identifies what it computes (equal keys: equal codes); ``inputs`` are data keys or
    keys of earlier units; ``piece`` is the unfitted one-layer step.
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


def plan_units(pieces: Sequence[Piece], inputs: Sequence[str]) -> list[Unit]:
    """A plan cut into one-layer units, its inputs resolved to the data keys ``inputs`` (the
    model's inputs in order). The last unit's code is the model's code."""
    produced = {input_name(j): m for j, m in enumerate(inputs)}
    units: list[Unit] = []
    for piece in pieces:
        sources = tuple(produced[name] for name in piece.inputs)
        stacks = piece.stack.layer_stacks() if piece.stack is not None else [None]
        for i, stack in enumerate(stacks):
            one = Piece(piece.name, sources, piece.standardizer if i == 0 else None, stack)
            key = _unit_key(sources, one)
            units.append(Unit(key, sources, one))
            sources = (key,)
        produced[piece.name] = sources[0]
    return units


@dataclass(frozen=True)
class FoldCode:
    """A code of the train rows (n_train, d) and test rows (n_test, d), and the seconds spent
    fitting the pieces that made it (train code included) and transforming the test rows."""

    train: np.ndarray
    test: np.ndarray
    fit_seconds: float = 0.0
    predict_seconds: float = 0.0


def _fitted_plan(model: BaseModel, units: Sequence[Unit], fitted: Mapping[str, Unit]) -> list[Piece]:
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
    members: Sequence[Member], data: Mapping[str, np.ndarray], train: np.ndarray, test: np.ndarray,
    keep: Collection[str] = (), starts: dict[str, Any] | None = None,
) -> Iterator[tuple[str, FoldCode, list[Piece] | None]]:
    """Each member's last code (its readout's input) on the rows ``train`` / ``test`` of
    ``data`` (key -> (N, d) array), in order, fitting every unit the members share once, and for
    the members named in ``keep`` their fitted plan (else None). Every member must be
    :func:`is_joint`.

    ``starts``: a dict kept by the caller across calls that differ only in lambda (a lambda grid
    on one fold): the lambda-free work of every unit that reads the data directly
    (:meth:`Piece.start`: random weights, hidden output, Gram) is computed by the first call and
    reused by the others; the codes are the same bit for bit.

    A member's seconds count all of its units, shared ones included: they are what the model
    costs alone (with ``starts``, the lambda-free work counts in the call that computed it).
    Codes nothing needs any more are released as it goes.
    """
    alone = [m.name for m in members if not is_joint(m.model)]
    if alone:
        raise ValueError(f"model(s) {', '.join(alone)} do not implement the joint protocol "
                         f"({', '.join(PROTOCOL)}); fit them alone")
    units = {m.name: plan_units(m.model.plan(), m.inputs) for m in members}
    # How many readers each code still has: distinct units reading it, and members ending in it.
    readers: Counter[str] = Counter()
    for unit in {u.key: u for us in units.values() for u in us}.values():
        readers.update(unit.inputs)
    readers.update(us[-1].key for us in units.values())
    codes: dict[str, FoldCode] = {}
    sources = {k for m in members for k in m.inputs}
    rows_key = hashlib.sha256(np.ascontiguousarray(train).tobytes()).hexdigest()[:16]  # starts are per fold
    for key in (k for m in members for k in m.inputs):
        if key not in codes:
            codes[key] = FoldCode(data[key][train], data[key][test])

    def release(key: str) -> None:
        readers[key] -= 1
        if readers[key] == 0:
            del codes[key]

    fitted: dict[str, Unit] = {}
    seconds: dict[str, tuple[float, float]] = {}  # unit key -> (fit, predict) seconds
    for member in members:
        for unit in units[member.name]:
            if unit.key in fitted:  # computed already (its code may be released since)
                continue
            X_train = join([codes[k].train for k in unit.inputs])
            X_test = join([codes[k].test for k in unit.inputs])
            t0 = time.perf_counter()
            if starts is not None and unit.piece.stack is not None and all(k in sources for k in unit.inputs):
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
        final = units[member.name][-1].key
        own = [seconds[u.key] for u in units[member.name]]
        pieces = _fitted_plan(member.model, units[member.name], fitted) if member.name in keep else None
        yield member.name, FoldCode(codes[final].train, codes[final].test,
                                    sum(s[0] for s in own), sum(s[1] for s in own)), pieces
        release(final)


@dataclass(frozen=True)
class FoldPrediction:
    """One model on one fold: test labels (n_test,), scores (n_test, n_classes), the seconds to
    fit it and to predict the test rows (as :func:`model_codes` counts them), and the fitted
    model when it was asked for (else the fitted readout of a joint model, or None)."""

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


def _fit_alone(member: Member, data: Mapping[str, np.ndarray], y: np.ndarray, train: np.ndarray,
               test: np.ndarray) -> FoldPrediction:
    t0 = time.perf_counter()
    model = member.model.fit(member_inputs(member, data, train), y[train])
    t1 = time.perf_counter()
    X_test = member_inputs(member, data, test)
    predicted = model.predict(X_test)
    t2 = time.perf_counter()
    return FoldPrediction(predicted, model.decision_function(X_test), t1 - t0, t2 - t1, model)


def fit_predict(
    members: Sequence[Member], data: Mapping[str, np.ndarray], y: np.ndarray, train: np.ndarray,
    test: np.ndarray, keep: Collection[str] = (), starts: dict[str, Any] | None = None,
) -> dict[str, FoldPrediction]:
    """Fit every member on the rows ``train`` of ``data`` and labels ``y`` (N,), and predict the
    rows ``test``: the joint members together (:func:`model_codes`), the others alone. The
    members named in ``keep`` come back fitted (``.model``). ``starts``: see :func:`model_codes`."""
    joint = [m for m in members if is_joint(m.model)]
    by_name = {m.name: m for m in members}
    out = {m.name: _fit_alone(m, data, y, train, test) for m in members if not is_joint(m.model)}
    for name, code, pieces in model_codes(joint, data, train, test, keep, starts):
        model = by_name[name].model
        pred = readout_prediction(code, y[train], model.make_readout())
        if pieces is not None:
            fitted = model.adopt(pieces, pred.model, [data[k].shape[1] for k in by_name[name].inputs])
            pred = FoldPrediction(pred.predicted, pred.scores, pred.fit_seconds, pred.predict_seconds, fitted)
        out[name] = pred
    return {m.name: out[m.name] for m in members}
