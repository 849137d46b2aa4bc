"""Single-hidden-layer ELM classifier and the regularised least-squares readout (eqs. 1-8, 12, 15)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..checks import check_choice, check_lam
from ..profiling import tic, toc
from . import scratch
from ._base import BaseModel, check_array, check_labels, clone, layer_rng, prefixed, resolve_seed, sub_state
from .linalg.activation import bias_sigmoid_, sigmoid_
from .linalg.common import SolveInfo, float_dtype
from .linalg.orthonormal import orthonormal_flops, random_orthonormal, standard_normal
from .linalg.ridge import RidgeSystem, ridge_system, solve_ridge
from .preprocessing import Standardizer

__all__ = ["RidgeReadout", "ELMClassifier", "random_hidden_weights", "hidden_layer", "fit_input"]

_TARGETS = ("zero_one", "plus_minus_one")
_OUTPUT_ACTIVATIONS = ("identity", "sigmoid")


class RidgeReadout(BaseModel):
    """The supervised ELM output layer on given features ``H`` (no random layer): eqs. (12), (15).

    ``beta = argmin ||beta||^2 + lam ||H beta - T||^2`` (eq. 7/8, Cholesky; eq. 6 pinv when
    ``lam`` is None or inf), ``T`` the one-hot coding of the labels. This is the final classifier
    of :class:`DeepELM`, :class:`ShallowFusionELM` and :class:`MMDELM` ("H_{k1+k2} is the hidden
    layer of the original ELM").

    Parameters
    ----------
    lam : float, inf or None
        Regularisation (paper's lambda; larger = weaker regularisation).
    targets : "zero_one" or "plus_minus_one"
        One-hot coding of the classes: {0, 1} (default) or {-1, +1}.
    output_activation : "identity" or "sigmoid"
        Whether eq. (12)'s g() is applied to the scores ``H beta``. Only ``decision_function`` /
        ``predict_proba`` change: the argmax (``predict``) is the same.
    form : "auto", "primal" or "dual"
        Eq. (7) (``N >= L``) or eq. (8) (``N < L``) or forced.
    rcond_min : float or None
        Below this reciprocal condition estimate the Cholesky solve is replaced by the float64
        fallback (None: the dtype's eps).
    dtype : "float32" or "float64"
    """

    _fitted_attr = "coef_"

    def __init__(
        self,
        lam: float | None = 1.0,
        targets: str = "zero_one",
        output_activation: str = "identity",
        form: str = "auto",
        rcond_min: float | None = None,
        dtype: Any = "float32",
    ):
        self.lam = lam
        self.targets = targets
        self.output_activation = output_activation
        self.form = form
        self.rcond_min = rcond_min
        self.dtype = dtype

    # -- fitting ----------------------------------------------------------------------------

    def _validate(self) -> tuple[np.dtype, float | None]:
        dtype = float_dtype(self.dtype)
        lam = check_lam(self.lam)
        check_choice(self.targets, _TARGETS, "targets")
        check_choice(self.output_activation, _OUTPUT_ACTIVATIONS, "output_activation")
        check_choice(self.form, ("auto", "primal", "dual"), "form")
        return dtype, lam

    def encode_targets(self, y: np.ndarray) -> np.ndarray:
        """One-hot target matrix ``T`` (``N x n_classes``) of labels ``y`` in ``classes_`` order."""
        dtype = float_dtype(self.dtype)
        idx = np.searchsorted(self.classes_, y)
        if np.any(idx >= len(self.classes_)) or np.any(self.classes_[np.minimum(idx, len(self.classes_) - 1)] != y):
            raise ValueError("y contains labels that are not in classes_")
        lo = -1.0 if self.targets == "plus_minus_one" else 0.0
        T = np.full((y.shape[0], len(self.classes_)), lo, dtype=dtype)
        T[np.arange(y.shape[0]), idx] = 1.0
        return T

    def fit(self, H: Any, y: Any) -> "RidgeReadout":
        dtype, _lam = self._validate()
        return self._fit_valid(check_array(H, dtype, name="H"), y)

    def _fit_valid(self, H: np.ndarray, y: Any, system: RidgeSystem | None = None) -> "RidgeReadout":
        """``fit`` on an ``H`` known to be a finite 2-D array of the model dtype (computed from
        validated data, e.g. :class:`ELMClassifier`'s hidden layer): no second scan of it.
        ``system``: the :func:`ridge_system` of ``H`` and these targets, shared along a lambda path."""
        _dtype, lam = self._validate()
        y = check_labels(y, H.shape[0])
        classes = np.unique(y)
        if classes.shape[0] < 2:
            raise ValueError(f"need at least 2 classes in y, got {classes.shape[0]}")
        self.classes_ = classes
        T = system.T if system is not None else self.encode_targets(y)
        beta, info = solve_ridge(H, T, lam, form=self.form, rcond_min=self.rcond_min, check_finite=False,
                                 system=None if lam is None else system)
        self.coef_ = beta
        self.solve_info_: SolveInfo = info
        self.n_features_in_ = H.shape[1]
        return self

    def fit_path(self, H: Any, y: Any, lams: Sequence[float | None]) -> list["RidgeReadout"]:
        """Copies of this readout fitted on ``(H, y)`` for each lambda of ``lams``, the Gram and
        right-hand side (and the float64 fallback's eigendecomposition) computed once: each one
        the same bit for bit as ``set_params(lam=lam).fit(H, y)``."""
        dtype, _lam = self._validate()
        H = check_array(H, dtype, name="H")
        y = check_labels(y, H.shape[0])
        coder = clone(self)  # this readout stays unfitted
        coder.classes_ = np.unique(y)
        system = ridge_system(H, coder.encode_targets(y), form=self.form, check_finite=False)
        return [clone(self).set_params(lam=lam)._fit_valid(H, y, system) for lam in lams]

    # -- prediction -------------------------------------------------------------------------

    def decision_function(self, H: Any) -> np.ndarray:
        """Scores ``H beta`` (``N x n_classes``), through the sigmoid if ``output_activation``
        says so."""
        self._check_fitted()
        H = check_array(H, float_dtype(self.dtype), name="H", n_features=self.n_features_in_)
        S = H @ self.coef_
        if self.output_activation == "sigmoid":
            sigmoid_(S)
        return S

    def predict_proba(self, H: Any) -> np.ndarray:
        """Least-squares class-membership estimates: the scores mapped to [0, 1] (``(s+1)/2`` for
        {-1,+1} targets), clipped, rows renormalised to sum 1 (uniform where all are 0). Not
        calibrated probabilities."""
        S = self.decision_function(H).astype(np.float64)
        if self.targets == "plus_minus_one" and self.output_activation == "identity":
            S = (S + 1.0) / 2.0
        np.clip(S, 0.0, 1.0, out=S)
        tot = S.sum(axis=1, keepdims=True)
        zero = tot[:, 0] <= 0
        S[zero] = 1.0
        tot[zero] = S.shape[1]
        return S / tot

    def predict(self, H: Any) -> np.ndarray:
        return self.classes_[np.argmax(self.decision_function(H), axis=1)]

    def score(self, H: Any, y: Any) -> float:
        """Accuracy."""
        pred = self.predict(H)
        return float(np.mean(pred == check_labels(y, pred.shape[0])))

    # -- persistence ------------------------------------------------------------------------

    def _get_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        return {"n_features_in": int(self.n_features_in_)}, {"coef": self.coef_, "classes": self.classes_}

    def _set_state(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        self.coef_ = np.asfortranarray(arrays["coef"])
        self.classes_ = arrays["classes"]
        self.n_features_in_ = int(meta["n_features_in"])


def random_hidden_weights(
    rng: np.random.Generator,
    n_in: int,
    n_hidden: int,
    *,
    weights: str,
    bias: str,
    scale: float,
    dtype: np.dtype,
) -> tuple[np.ndarray, np.ndarray]:
    """Random input weights ``A`` (``n_in x n_hidden``; the hidden layer is ``g(X A + b)``) and
    bias ``b`` (``n_hidden``), drawn in this order from ``rng``.

    weights: "orthogonal" (Haar: orthonormal columns if ``n_hidden <= n_in``, orthonormal rows
    otherwise, Kasun et al. 2013), "normal" (iid N(0, 1)) or "uniform" (iid U(-1, 1)); then times
    ``scale``. bias: "unit" (N(0, I) normalised to unit Euclidean norm, Kasun et al.), "normal"
    (iid N(0, 1)), "uniform" (U(-1, 1)) or "zero".
    """
    t0 = tic()
    if weights == "orthogonal":
        if n_hidden <= n_in:
            A = random_orthonormal(rng, n_in, n_hidden, dtype)  # F-order, orthonormal columns
        else:
            A = random_orthonormal(rng, n_hidden, n_in, dtype).T  # C-order, orthonormal rows
    elif weights == "normal":
        A = standard_normal(rng, n_in * n_hidden, dtype).reshape(n_in, n_hidden)
    elif weights == "uniform":
        A = rng.uniform(-1.0, 1.0, (n_in, n_hidden)).astype(dtype)
    else:
        raise ValueError(f"weights must be 'orthogonal', 'normal' or 'uniform', got {weights!r}")
    if scale != 1.0:
        A *= dtype.type(scale)
    b = _random_bias(rng, n_hidden, bias, dtype)
    toc("weights", t0, orthonormal_flops(n_in, n_hidden) if weights == "orthogonal" else 0.0)
    return A, b


def _random_bias(rng: np.random.Generator, n_hidden: int, bias: str, dtype: np.dtype) -> np.ndarray:
    if bias == "unit":
        b = rng.standard_normal(n_hidden)
        b /= np.linalg.norm(b)
    elif bias == "normal":
        b = rng.standard_normal(n_hidden)
    elif bias == "uniform":
        b = rng.uniform(-1.0, 1.0, n_hidden)
    elif bias == "zero":
        b = np.zeros(n_hidden)
    else:
        raise ValueError(f"bias must be 'unit', 'normal', 'uniform' or 'zero', got {bias!r}")
    return b.astype(dtype)


def fit_input(X: Any, dtype: np.dtype, standardize: bool) -> tuple[Standardizer | None, np.ndarray]:
    """``(Standardizer fitted on X, standardised X)`` or ``(None, X as a checked dtype array)``.

    The standardiser sees ``X`` exactly as given (statistics in float64 unless ``X`` is float32),
    so a pipeline calling ``Standardizer(dtype=...).fit_transform(X)`` itself gets the same
    array bit for bit.
    """
    if standardize:
        std = Standardizer(dtype=dtype.name)
        return std, std.fit_transform(X)
    return None, check_array(X, dtype)


def hidden_layer(X: np.ndarray, A: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``g(X A + b)`` with the sigmoid: one GEMM into ``out`` (a C-contiguous ``N x L`` array no
    longer needed) or else a :func:`~mmdelm.models.scratch.take` buffer, then bias and activation
    in place (:func:`~mmdelm.models.linalg.activation.bias_sigmoid_`)."""
    t0 = tic()
    if out is None or not (out.flags.c_contiguous and out.shape == (X.shape[0], A.shape[1]) and out.dtype == X.dtype):
        out = scratch.take((X.shape[0], A.shape[1]), np.result_type(X, A))
    H = np.matmul(X, A, out=out)
    bias_sigmoid_(H, b)
    toc("projection", t0, 2.0 * X.shape[0] * X.shape[1] * A.shape[1])
    return H


class ReadoutPredictor:
    """Prediction of a model whose last step is ``self.readout_`` (a fitted :class:`RidgeReadout`)
    applied to ``self.transform(X)``."""

    def decision_function(self, X: Any) -> np.ndarray:
        """Readout scores (``N x n_classes``) of ``X``."""
        self._check_fitted()
        return self.readout_.decision_function(self.transform(X))

    def predict_proba(self, X: Any) -> np.ndarray:
        self._check_fitted()
        return self.readout_.predict_proba(self.transform(X))

    def predict(self, X: Any) -> np.ndarray:
        self._check_fitted()
        return self.readout_.predict(self.transform(X))

    def score(self, X: Any, y: Any) -> float:
        """Accuracy."""
        pred = self.predict(X)
        return float(np.mean(pred == check_labels(y, pred.shape[0])))


class ELMClassifier(ReadoutPredictor, BaseModel):
    """Classic single-hidden-layer ELM classifier (Huang et al.; paper sect. 3, Fig. 2).

    ``H = g(X A + b)`` with random ``A``, ``b`` (never trained), then the regularised
    least-squares readout (:class:`RidgeReadout`) on ``H``.

    Parameters
    ----------
    n_hidden : int
        Number of hidden neurons ``L``.
    lam : float, inf or None
        Regularisation of the readout (eq. 7/8; None/inf: Moore-Penrose, eq. 6).
    random_state : int or None
        Seed; the weights come from the generator of ``(random_state, crc32(name), 0)``.
    weights : "normal", "uniform" or "orthogonal"
        Distribution of ``A`` (see :func:`random_hidden_weights`); default iid N(0, 1).
    weight_scale : float or None
        Multiplier of ``A``; None means ``1/sqrt(n_features)`` (unit-variance pre-activations
        for standardised inputs).
    bias : "normal", "uniform", "unit" or "zero"
    standardize : bool
        Per-feature standardisation fitted in ``fit`` (:class:`Standardizer`).
    targets, output_activation, form, rcond_min, dtype
        As in :class:`RidgeReadout`.
    name : str
        Seeding name (see :func:`mmdelm.models.layer_rng`).
    """

    def __init__(
        self,
        n_hidden: int = 1000,
        lam: float | None = 1.0,
        random_state: int | None = None,
        weights: str = "normal",
        weight_scale: float | None = None,
        bias: str = "normal",
        standardize: bool = True,
        targets: str = "zero_one",
        output_activation: str = "identity",
        form: str = "auto",
        rcond_min: float | None = None,
        dtype: Any = "float32",
        name: str = "elm",
    ):
        self.n_hidden = n_hidden
        self.lam = lam
        self.random_state = random_state
        self.weights = weights
        self.weight_scale = weight_scale
        self.bias = bias
        self.standardize = standardize
        self.targets = targets
        self.output_activation = output_activation
        self.form = form
        self.rcond_min = rcond_min
        self.dtype = dtype
        self.name = name

    def _readout(self) -> RidgeReadout:
        return RidgeReadout(
            lam=self.lam,
            targets=self.targets,
            output_activation=self.output_activation,
            form=self.form,
            rcond_min=self.rcond_min,
            dtype=self.dtype,
        )

    def fit(self, X: Any, y: Any) -> "ELMClassifier":
        dtype = float_dtype(self.dtype)
        if not isinstance(self.n_hidden, (int, np.integer)) or isinstance(self.n_hidden, bool) or self.n_hidden < 1:
            raise ValueError(f"n_hidden must be a positive int, got {self.n_hidden!r}")
        readout = self._readout()
        readout._validate()
        seed = resolve_seed(self.random_state)
        shape = np.shape(X)
        if len(shape) != 2 or shape[1] == 0:
            check_array(X, dtype)  # raises the standard message
        d = shape[1]
        scale = 1.0 / np.sqrt(d) if self.weight_scale is None else float(self.weight_scale)
        # the random weights (single-threaded RNG, GIL released) are drawn while the input is
        # validated and standardised: both are single-threaded, the machine has >= 2 cores
        with ThreadPoolExecutor(max_workers=1) as pool:
            future = pool.submit(
                random_hidden_weights, layer_rng(seed, self.name, 0), d, int(self.n_hidden),
                weights=self.weights, bias=self.bias, scale=scale, dtype=dtype,
            )
            try:
                std, Xs = fit_input(X, dtype, self.standardize)
                y = check_labels(y, Xs.shape[0])
            finally:
                A, b = future.result()
        H = hidden_layer(Xs, A, b)
        del Xs
        readout._fit_valid(H, y)  # H = g(X A + b) of the validated X: finite
        del H
        self.seed_ = seed
        self.standardizer_ = std
        self.input_weights_ = A
        self.bias_ = b
        self.readout_ = readout
        self.classes_ = readout.classes_
        self.n_features_in_ = d
        return self

    def transform(self, X: Any) -> np.ndarray:
        """The hidden-layer output ``H`` of ``X``."""
        self._check_fitted()
        Xa = check_array(X, float_dtype(self.dtype), n_features=self.n_features_in_)
        if self.standardizer_ is not None:
            Xa = self.standardizer_.transform(Xa)
        return hidden_layer(Xa, self.input_weights_, self.bias_)

    def _get_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta_r, arr_r = self.readout_._get_state()
        arrays = {"input_weights": self.input_weights_, "bias": self.bias_, **prefixed("readout", arr_r)}
        meta: dict[str, Any] = {"seed": self.seed_, "n_features_in": self.n_features_in_, "readout": meta_r,
                                "readout_params": self.readout_.get_params()}
        if self.standardizer_ is not None:
            meta_s, arr_s = self.standardizer_._get_state()
            meta["standardizer"] = meta_s
            arrays.update(prefixed("standardizer", arr_s))
        return meta, arrays

    def _set_state(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        self.seed_ = int(meta["seed"])
        self.n_features_in_ = int(meta["n_features_in"])
        self.input_weights_ = arrays["input_weights"]
        self.bias_ = arrays["bias"]
        self.readout_ = self._readout()
        self.readout_._set_state(meta["readout"], sub_state("readout", arrays))
        self.classes_ = self.readout_.classes_
        if "standardizer" in meta:
            self.standardizer_ = Standardizer(dtype=float_dtype(self.dtype).name)
            self.standardizer_._set_state(meta["standardizer"], sub_state("standardizer", arrays))
        else:
            self.standardizer_ = None
