"""A deep model's plan: the steps it fits in order, and running them.

A plan is a list of :class:`Piece` steps (inputs side by side -> optional :class:`Standardizer`
-> optional :class:`ELMAEStack`). A deep model (:mod:`mmdelm.models.deep`) is defined by its
plan; :func:`run_plan` fits or applies it, and the joint fitting of several models
(:mod:`mmdelm.models.joint`) cuts plans into one-layer units to share what they have in common.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import scratch
from .autoencoder import ELMAEStack, LayerStart
from .preprocessing import Standardizer

__all__ = ["Piece", "input_name", "join", "run_plan"]


def input_name(j: int) -> str:
    """Name of a model's ``j``-th input in its plan (``Piece.inputs``)."""
    return f"input{j}"


@dataclass
class Piece:
    """One step of a deep model's plan.

    ``inputs`` names the model inputs (:func:`input_name`) or earlier pieces whose outputs are
    joined side by side (eq. 10, in that order); then ``standardizer`` (if any) and ``stack``
    (if any) are applied. Unfitted in a plan, fitted in ``model.pieces_``.
    """

    name: str
    inputs: tuple[str, ...]
    standardizer: Standardizer | None
    stack: ELMAEStack | None

    def fit_transform(self, X: np.ndarray) -> np.ndarray:
        """Fit on ``X`` (n, d) and return its code (n, d_out)."""
        if self.standardizer is None:
            return self.stack.fit_transform(X) if self.stack is not None else X
        Z = self.standardizer.fit_transform(X)
        if self.stack is None:
            return Z
        code = self.stack.fit_transform(Z)
        return code

    def start(self, X: np.ndarray) -> tuple[Standardizer | None, LayerStart]:
        """The lambda-free part of fitting a piece with a stack on ``X``: the fitted
        standardizer and the stack's first-layer :class:`LayerStart` (see :meth:`fit_start`)."""
        if self.standardizer is not None:
            X = self.standardizer.fit_transform(X)
        return self.standardizer, self.stack.start(X)

    def fit_start(self, start: tuple[Standardizer | None, LayerStart]) -> np.ndarray:
        """Fit from :meth:`start` of a piece equal to this one but perhaps for ``lam`` (the
        standardizer is adopted, not copied); the same code bit for bit as ``fit_transform``."""
        standardizer, layer_start = start
        if (standardizer is None) != (self.standardizer is None) or (
                standardizer is not None and standardizer.get_params() != self.standardizer.get_params()):
            raise ValueError("start was computed by a piece with another standardizer")
        self.standardizer = standardizer
        return self.stack.fit_start(layer_start)

    def transform(self, X: np.ndarray) -> np.ndarray:
        if self.standardizer is not None:
            X = self.standardizer.transform(X)
        return self.stack.transform(X) if self.stack is not None else X


def join(codes: Sequence[np.ndarray]) -> np.ndarray:
    """Codes side by side (eq. 10; a :func:`~mmdelm.models.scratch.take` buffer); a single code
    as it is."""
    if len(codes) == 1:
        return codes[0]
    n = codes[0].shape[0]
    dtype = np.result_type(*codes)
    out = scratch.take((n, sum(c.shape[1] for c in codes)), dtype)
    return np.concatenate(codes, axis=1, out=out)


def run_plan(pieces: Sequence[Piece], inputs: Sequence[np.ndarray], fit: bool) -> np.ndarray:
    """The last piece's code of ``inputs``, fitting each piece first if ``fit``.

    A code is released as soon as no later piece reads it (the n x n_h codes dominate memory);
    the memory of one the plan made goes back to :mod:`~mmdelm.models.scratch` for the next ones.
    """
    codes: dict[str, np.ndarray] = {input_name(j): X for j, X in enumerate(inputs)}
    last_use = {name: i for i, piece in enumerate(pieces) for name in piece.inputs}
    for i, piece in enumerate(pieces):
        X = join([codes[name] for name in piece.inputs])
        for name in piece.inputs:
            if last_use[name] == i:
                del codes[name]
        codes[piece.name] = piece.fit_transform(X) if fit else piece.transform(X)
        del X
    return codes[pieces[-1].name]
