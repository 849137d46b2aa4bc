"""ELM auto-encoder layers and stacks (paper sect. 4, eqs. 9-14, Algorithm 1)."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..checks import check_choice, check_int, check_lam
from ._base import (
    BaseModel,
    _jsonable_params,
    check_array,
    layer_rng,
    prefixed,
    resolve_seed,
    stack_name_hash,
    sub_state,
)
from .elm import hidden_layer, random_hidden_weights
from .linalg.common import SolveInfo, float_dtype
from .linalg.polar import procrustes
from .linalg.ridge import RidgeSystem, ridge_system, solve_ridge

__all__ = ["ELMAutoEncoder", "ELMAEStack", "LayerStart", "reuse_random_weights"]

_SOLVERS = ("auto", "ridge", "procrustes")


# Random weights depend only on the seeding coordinates and the shapes, not on the data, so a
# cross-validation or a lambda grid may draw each layer's weights once (reuse_random_weights).
_WEIGHTS: "OrderedDict[tuple, tuple[np.ndarray, np.ndarray]] | None" = None
_WEIGHTS_MAX_BYTES = 0


@contextmanager
def reuse_random_weights(max_bytes: int = 3 << 29) -> Iterator[None]:
    """Inside the block, every ELM-AE layer's random ``(A, b)`` is drawn once per seeding
    coordinates, shape and options and then reused (the same arrays, read-only), for example
    across the folds of a cross-validation: the weights do not depend on the data. At most
    ``max_bytes`` (default 1.5 GiB) are kept, the least recently used dropped first. Results are
    the same bit for bit as without it."""
    global _WEIGHTS, _WEIGHTS_MAX_BYTES
    outer = (_WEIGHTS, _WEIGHTS_MAX_BYTES)
    _WEIGHTS, _WEIGHTS_MAX_BYTES = OrderedDict(), int(max_bytes)
    try:
        yield
    finally:
        _WEIGHTS, _WEIGHTS_MAX_BYTES = outer


def _layer_weights(seed: int, name: str, layer_index: int, d: int, L: int, weights: str, bias: str,
                   scale: float, dtype: np.dtype) -> tuple[np.ndarray, np.ndarray]:
    """``(A, b)`` of :func:`random_hidden_weights` from the layer's generator (kept inside
    :func:`reuse_random_weights`)."""
    key = (seed, name, layer_index, d, L, weights, bias, scale, dtype.str)
    if _WEIGHTS is not None and key in _WEIGHTS:
        _WEIGHTS.move_to_end(key)
        return _WEIGHTS[key]
    A, b = random_hidden_weights(layer_rng(seed, name, layer_index), d, L,
                                 weights=weights, bias=bias, scale=scale, dtype=dtype)
    if _WEIGHTS is not None and A.nbytes + b.nbytes <= _WEIGHTS_MAX_BYTES:
        A.flags.writeable = b.flags.writeable = False
        _WEIGHTS[key] = (A, b)
        while sum(a.nbytes + c.nbytes for a, c in _WEIGHTS.values()) > _WEIGHTS_MAX_BYTES:
            _WEIGHTS.popitem(last=False)
    return A, b


@dataclass(frozen=True)
class LayerStart:
    """What fitting an ELM-AE layer on ``X`` computes before it reads ``lam``: the checked
    input ``X`` (n, d), the hidden output ``H = g(X A + b)`` (n, L), the bias ``b`` (L,), the
    seed, the solver, and for a ridge layer the lambda-free :class:`RidgeSystem` of ``(H, X)``.
    ``params``: the layer's parameters but ``lam``; any layer with those parameters can be
    fitted from it (:meth:`ELMAutoEncoder.fit_start`), which leaves it unchanged."""

    params: tuple
    X: np.ndarray
    H: np.ndarray
    b: np.ndarray
    seed: int
    solver: str
    system: RidgeSystem | None


class ELMAutoEncoder(BaseModel):
    """One ELM-AE layer: random orthonormal projection, output weights from reconstructing the
    layer's own input, the transposed output weights as the encoder (Algorithm 1, inner loop).

    ``fit(X)``:

    1. draw ``A`` (``d x L``) and ``b`` (``L``) from the generator of
       ``(random_state, crc32(name), layer_index)`` (weights first, then bias);
    2. ``H = g(X A + b)`` (eq. 9 with the random weights);
    3. ``beta`` (``L x d``) with ``H beta ~ X``: eq. (7)/(8) (``solver="ridge"``), or the orthogonal
       Procrustes solution of eq. (13) (``solver="procrustes"``); ``"auto"`` takes Procrustes
       exactly when ``L == d``, as the paper does;
    4. ``W = beta^T`` (eq. 14), the layer's output is ``g(X W + b)`` (Algorithm 1 "Update"; with
       ``update_bias=False`` the bias is dropped there: ``g(X W)``).

    Parameters
    ----------
    n_hidden : int
        ``L``.
    lam : float, inf or None
        Regularisation of the ridge solve (unused by Procrustes layers); None/inf: pinv.
    random_state : int or None
    name, layer_index : str, int
        Seeding coordinates (see :func:`mmdelm.models.layer_rng`).
    solver : "auto", "ridge" or "procrustes"
    weights : "orthogonal" (default), "normal" or "uniform"
        Orthonormal columns of ``A`` when ``L <= d``, orthonormal rows when ``L > d``.
    bias : "unit" (default: Gaussian normalised to unit norm), "normal", "uniform" or "zero"
    weight_scale : float
        Multiplier of the random ``A`` (default 1: the orthonormal matrix itself).
    update_bias : bool
        Keep the random bias in the update step (default True, as Algorithm 1 writes it).
    form : "auto", "primal" or "dual"
    polar : "auto", "newton" or "svd"
        Polar-factor method of the Procrustes solve (see :func:`mmdelm.models.polar_factor`).
    rcond_min : float or None
    dtype : "float32" or "float64"
    """

    _fitted_attr = "W_"

    def __init__(
        self,
        n_hidden: int = 1000,
        lam: float | None = 1.0,
        random_state: int | None = None,
        name: str = "input",
        layer_index: int = 0,
        solver: str = "auto",
        weights: str = "orthogonal",
        bias: str = "unit",
        weight_scale: float = 1.0,
        update_bias: bool = True,
        form: str = "auto",
        polar: str = "auto",
        rcond_min: float | None = None,
        dtype: Any = "float32",
    ):
        self.n_hidden = n_hidden
        self.lam = lam
        self.random_state = random_state
        self.name = name
        self.layer_index = layer_index
        self.solver = solver
        self.weights = weights
        self.bias = bias
        self.weight_scale = weight_scale
        self.update_bias = update_bias
        self.form = form
        self.polar = polar
        self.rcond_min = rcond_min
        self.dtype = dtype

    def _validate(self) -> tuple[np.dtype, int, float | None]:
        dtype = float_dtype(self.dtype)
        L = check_int(self.n_hidden, "n_hidden", 1)
        lam = check_lam(self.lam)
        check_int(self.layer_index, "layer_index", 0)
        stack_name_hash(self.name)
        check_choice(self.solver, _SOLVERS, "solver")
        check_choice(self.form, ("auto", "primal", "dual"), "form")
        check_choice(self.polar, ("auto", "newton", "svd"), "polar")
        return dtype, L, lam

    def fit(self, X: Any, y: Any = None) -> "ELMAutoEncoder":
        self.fit_transform(X)
        return self

    def _lam_free_params(self) -> tuple:
        return tuple(sorted((k, v) for k, v in self.get_params().items() if k != "lam"))

    def start(self, X: Any) -> LayerStart:
        """The lambda-free part of fitting on ``X``: random weights, hidden output, and for a
        ridge layer its Gram and right-hand side. ``fit_start`` of it, once per lambda, costs
        one solve and the update instead of a whole fit."""
        return self._start(X, with_system=True)

    def _start(self, X: Any, with_system: bool) -> LayerStart:
        dtype, L, lam = self._validate()
        X = check_array(X, dtype)
        d = X.shape[1]
        solver = self.solver
        if solver == "auto":
            solver = "procrustes" if L == d else "ridge"
        if solver == "procrustes" and L != d:
            raise ValueError(f"solver='procrustes' needs n_hidden == n_features, got {L} and {d}")
        seed = resolve_seed(self.random_state)
        A, b = _layer_weights(seed, self.name, self.layer_index, d, L, self.weights, self.bias,
                              float(self.weight_scale), dtype)
        H = hidden_layer(X, A, b)
        del A
        system = None
        if with_system and solver == "ridge" and lam is not None:
            system = ridge_system(H, X, form=self.form, check_finite=False)
        return LayerStart(self._lam_free_params(), X, H, b, seed, solver, system)

    def fit_transform(self, X: Any, y: Any = None) -> np.ndarray:
        """Fit on ``X`` and return the layer's training output ``g(X W + b)`` (identical to
        ``transform(X)`` afterwards)."""
        return self._fit(self._start(X, with_system=False), private=True)

    def fit_start(self, start: LayerStart) -> np.ndarray:
        """Fit from ``start`` (:meth:`start` of a layer with the same parameters but perhaps
        another ``lam``, on the input ``start.X``) and return the training output; the same
        bit for bit as ``fit_transform(start.X)``."""
        if start.params != self._lam_free_params():
            raise ValueError("start was computed by a layer with other parameters (only lam may differ)")
        return self._fit(start, private=False)

    def _fit(self, start: LayerStart, private: bool) -> np.ndarray:
        """``private``: ``start`` is this fit's alone, so its buffers may be reused."""
        _dtype, _L, lam = self._validate()
        X, H = start.X, start.H
        if start.solver == "procrustes":
            beta, info = procrustes(H, X, method=self.polar, check_finite=False)
        else:
            # without a shared system the solver builds its own and uses it as scratch memory
            beta, info = solve_ridge(H, X, lam, form=self.form, rcond_min=self.rcond_min,
                                     check_finite=False, system=None if lam is None else start.system)
        W = beta.T  # eq. (14); C-contiguous d x L view of the F-ordered beta
        b_eff = start.b.copy() if self.update_bias else np.zeros_like(start.b)
        self.seed_ = start.seed
        self.solver_ = start.solver
        self.solve_info_: SolveInfo = info
        self.W_ = W
        self.b_ = b_eff
        self.n_features_in_ = X.shape[1]
        # the output is what transform(X) computes, written over H when no one else reads it
        return hidden_layer(X, W, b_eff, out=H if private else None)

    def transform(self, X: Any) -> np.ndarray:
        self._check_fitted()
        X = check_array(X, float_dtype(self.dtype), n_features=self.n_features_in_)
        return hidden_layer(X, self.W_, self.b_)

    @property
    def beta_(self) -> np.ndarray:
        """Output weights ``beta = W^T`` (``L x d``)."""
        self._check_fitted()
        return self.W_.T

    def _get_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        return (
            {"seed": self.seed_, "solver": self.solver_, "n_features_in": self.n_features_in_,
             "solve_path": self.solve_info_.path, "solve_fallback": self.solve_info_.fallback},
            {"W": self.W_, "b": self.b_},
        )

    def _set_state(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        self.seed_ = int(meta["seed"])
        self.solver_ = meta["solver"]
        self.n_features_in_ = int(meta["n_features_in"])
        self.solve_info_ = SolveInfo(path=meta["solve_path"], fallback=meta.get("solve_fallback"))
        self.W_ = arrays["W"]
        self.b_ = arrays["b"]


class ELMAEStack(BaseModel):
    """A stack of :class:`ELMAutoEncoder` layers; layer ``i`` is seeded by
    ``(random_state, crc32(name), first_layer + i)``.

    So ``ELMAEStack((L, L, L, L), name="rgb")`` shares its first two layers with
    ``ELMAEStack((L, L), name="rgb")``, and ``ELMAEStack((L, L), name="rgb", first_layer=2)``
    fitted on the latter's output continues it: the pieces compose into the whole bit for bit.

    ``lam`` is one value for every layer or a sequence with one per layer (Algorithm 1's
    lambda_h). The other parameters are those of :class:`ELMAutoEncoder`, shared by all layers.
    """

    _fitted_attr = "layers_"

    def __init__(
        self,
        layer_sizes: Sequence[int] = (1000, 1000),
        lam: float | None | Sequence[float | None] = 1.0,
        random_state: int | None = None,
        name: str = "input",
        first_layer: int = 0,
        solver: str = "auto",
        weights: str = "orthogonal",
        bias: str = "unit",
        weight_scale: float = 1.0,
        update_bias: bool = True,
        form: str = "auto",
        polar: str = "auto",
        rcond_min: float | None = None,
        dtype: Any = "float32",
    ):
        self.layer_sizes = layer_sizes
        self.lam = lam
        self.random_state = random_state
        self.name = name
        self.first_layer = first_layer
        self.solver = solver
        self.weights = weights
        self.bias = bias
        self.weight_scale = weight_scale
        self.update_bias = update_bias
        self.form = form
        self.polar = polar
        self.rcond_min = rcond_min
        self.dtype = dtype

    def _layer_params(self) -> list[dict[str, Any]]:
        sizes = self.layer_sizes
        if isinstance(sizes, (int, np.integer)) or not isinstance(sizes, Sequence):
            raise ValueError(f"layer_sizes must be a sequence of ints, got {sizes!r}")
        sizes = [check_int(s, "every layer size", 1) for s in sizes]
        first = check_int(self.first_layer, "first_layer", 0)
        lam = self.lam
        if isinstance(lam, Sequence) and not isinstance(lam, str):
            if len(lam) != len(sizes):
                raise ValueError(f"lam has {len(lam)} values for {len(sizes)} layers")
            lams = list(lam)
        else:
            lams = [lam] * len(sizes)
        common = {k: getattr(self, k) for k in (
            "name", "solver", "weights", "bias", "weight_scale", "update_bias", "form", "polar",
            "rcond_min", "dtype")}
        return [dict(n_hidden=s, lam=lams[i], layer_index=first + i, **common) for i, s in enumerate(sizes)]

    def layer_stacks(self) -> list["ELMAEStack"]:
        """The stack as unfitted one-layer stacks (layer ``i`` with ``first_layer + i``): fitted
        one after the other on each other's output they compute this stack bit for bit."""
        params = self.get_params()
        return [
            ELMAEStack(**dict(params, layer_sizes=(p["n_hidden"],), lam=p["lam"], first_layer=p["layer_index"]))
            for p in self._layer_params()
        ]

    def adopt_layers(self, parts: Sequence["ELMAEStack"]) -> "ELMAEStack":
        """This stack, fitted: its layers are those of ``parts``, the stacks of
        :meth:`layer_stacks` fitted one after the other (checked: the same parameters)."""
        expected = [p.get_params() for p in self.layer_stacks()]
        if [p.get_params() for p in parts] != expected:
            raise ValueError("parts are not this stack's layer_stacks()")
        for p in parts:
            p._check_fitted()
        self.seed_ = parts[0].seed_
        self.layers_ = [layer for p in parts for layer in p.layers_]
        self.n_features_in_ = parts[0].n_features_in_
        self.n_features_out_ = parts[-1].n_features_out_
        return self

    def fit(self, X: Any, y: Any = None) -> "ELMAEStack":
        self.fit_transform(X)
        return self

    def fit_transform(self, X: Any, y: Any = None) -> np.ndarray:
        """Fit layer after layer and return the last layer's training output (the code)."""
        return self._fit(check_array(X, float_dtype(self.dtype)), None)

    def start(self, X: Any) -> LayerStart:
        """:meth:`ELMAutoEncoder.start` of the first layer on ``X``."""
        first = self._layers()[0]
        return first.start(check_array(X, float_dtype(self.dtype)))

    def fit_start(self, start: LayerStart) -> np.ndarray:
        """Fit on ``start.X``, the first layer from ``start`` (:meth:`start` of a stack with the
        same parameters but perhaps another ``lam``); the same bit for bit as
        ``fit_transform(start.X)``."""
        return self._fit(start.X, start)

    def _layers(self) -> list[ELMAutoEncoder]:
        seed = resolve_seed(self.random_state)
        return [ELMAutoEncoder(random_state=seed, **p) for p in self._layer_params()]

    def _fit(self, X: np.ndarray, start: LayerStart | None) -> np.ndarray:
        layers = self._layers()
        H = X
        for i, layer in enumerate(layers):
            code = layer.fit_start(start) if i == 0 and start is not None else layer.fit_transform(H)
            H = code
            del code
        self.seed_ = layers[0].random_state
        self.layers_ = layers
        self.n_features_in_ = X.shape[1]
        self.n_features_out_ = H.shape[1]
        return H

    def transform(self, X: Any) -> np.ndarray:
        self._check_fitted()
        H = check_array(X, float_dtype(self.dtype), n_features=self.n_features_in_)
        for layer in self.layers_:
            H = layer.transform(H)
        return H

    def _get_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        metas, arrays = [], {}
        for i, layer in enumerate(self.layers_):
            m, a = layer._get_state()
            metas.append({"params": _jsonable_params(layer.get_params()), "state": m})
            arrays.update(prefixed(f"layer{i}", a))
        return {"seed": self.seed_, "n_features_in": self.n_features_in_,
                "n_features_out": self.n_features_out_, "layers": metas}, arrays

    def _set_state(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        self.seed_ = int(meta["seed"])
        self.n_features_in_ = int(meta["n_features_in"])
        self.n_features_out_ = int(meta["n_features_out"])
        layers = []
        for i, lm in enumerate(meta["layers"]):
            layer = ELMAutoEncoder(**lm["params"])
            layer._set_state(lm["state"], sub_state(f"layer{i}", arrays))
            layers.append(layer)
        self.layers_ = layers
