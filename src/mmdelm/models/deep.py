"""Deep ELM models: single-modality DeepELM, ShallowFusionELM (Fig. 3) and MMDELM (Fig. 4, Algorithm 1).

All three end with :class:`RidgeReadout` on the last code: the paper's final "original ELM"
uses ``H_{k1+k2}`` itself as its hidden layer (eqs. 12, 15), so no further random layer is drawn.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ._base import (
    BaseModel,
    _jsonable_params,
    as_modalities,
    check_array,
    check_labels,
    prefixed,
    resolve_seed,
    sub_state,
)
from .autoencoder import ELMAEStack, _check_int
from .elm import ReadoutPredictor, RidgeReadout, _check_lam, fit_input
from .linalg import float_dtype
from .preprocessing import Standardizer

__all__ = ["DeepELM", "ShallowFusionELM", "MMDELM"]

#: ELM-AE options shared by the deep models and passed unchanged to their stacks
_AE_KEYS = ("solver", "weights", "bias", "weight_scale", "update_bias", "form", "polar", "rcond_min", "dtype")


def _labels(y: Any, n: int) -> np.ndarray:
    y = check_labels(y, n)
    if np.unique(y).shape[0] < 2:
        raise ValueError("need at least 2 classes in y")
    return y


def _sizes(n_hidden: Any, count: int, what: str) -> list[int]:
    if isinstance(n_hidden, Sequence) and not isinstance(n_hidden, str):
        if len(n_hidden) != count:
            raise ValueError(f"{what} has {len(n_hidden)} sizes for {count} layers")
        return [_check_int(s, f"every size in {what}", 1) for s in n_hidden]
    return [_check_int(n_hidden, what, 1)] * count


class _DeepBase(ReadoutPredictor, BaseModel):
    """Shared readout/prediction/persistence of the deep models."""

    _fitted_attr = "readout_"

    # subclasses define: _encode(list_of_arrays) -> code, _n_modalities, _fit_encoder

    def _ae_lam(self) -> Any:
        return self.lam if self.lam_ae is None else self.lam_ae

    def _ae_options(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in _AE_KEYS}

    def make_readout(self) -> RidgeReadout:
        """The (unfitted) readout exactly as ``fit`` builds it."""
        return RidgeReadout(
            lam=self.lam,
            targets=self.targets,
            output_activation=self.output_activation,
            form=self.form,
            rcond_min=self.rcond_min,
            dtype=self.dtype,
        )

    def _seed(self, seed: int | None) -> int:
        if seed is not None:
            return resolve_seed(seed)
        if self.random_state is None:
            raise ValueError("random_state is None: pass seed= (or set random_state) to build composable parts")
        return resolve_seed(self.random_state)

    def _validate_common(self) -> None:
        float_dtype(self.dtype)
        _check_lam(self.lam)
        if self.lam_ae is not None:
            _check_lam(self.lam_ae, "lam_ae")
        self.make_readout()._validate()

    def _standardize_fit(self, X: Any) -> tuple[Standardizer | None, np.ndarray]:
        return fit_input(X, float_dtype(self.dtype), self.standardize)

    def _finish_fit(self, H: np.ndarray, y: np.ndarray, seed: int) -> None:
        readout = self.make_readout().fit(H, y)
        self.readout_ = readout
        self.classes_ = readout.classes_
        self.seed_ = seed
        self.n_features_code_ = H.shape[1]

    # -- persistence helpers ----------------------------------------------------------------

    @staticmethod
    def _put(meta: dict[str, Any], arrays: dict[str, np.ndarray], key: str, part: BaseModel | None) -> None:
        if part is None:
            meta[key] = None
            return
        m, a = part._get_state()
        meta[key] = {"class": type(part).__name__, "params": _jsonable_params(part.get_params()), "state": m}
        arrays.update(prefixed(key, a))

    @staticmethod
    def _get(meta: dict[str, Any], arrays: dict[str, np.ndarray], key: str) -> Any:
        entry = meta[key]
        if entry is None:
            return None
        cls = {"Standardizer": Standardizer, "ELMAEStack": ELMAEStack, "RidgeReadout": RidgeReadout}[entry["class"]]
        params = {k: (tuple(v) if isinstance(v, list) else v) for k, v in entry["params"].items()}
        part = cls(**params)
        part._set_state(entry["state"], sub_state(key, arrays))
        return part


class DeepELM(_DeepBase):
    """Stack of ELM-AE layers on one input, then the ridge readout (RGB-only / depth-only rows of
    Table 1).

    ``fit(X, y)``: :class:`Standardizer` (if ``standardize``) ->
    ``ELMAEStack(layer_sizes, lam_ae, name=name)`` -> :class:`RidgeReadout` (``lam``).

    Parameters
    ----------
    layer_sizes : sequence of int
        Hidden sizes of the ELM-AE layers.
    lam : float, inf or None
        Regularisation of the readout, and of the AE layers unless ``lam_ae`` is given.
    lam_ae : float, inf or None
        Regularisation of the ELM-AE ridge layers; None means "the same as ``lam``" (Algorithm 1
        has one lambda per layer); inf means Moore-Penrose.
    random_state : int or None
    name : str
        Stack name used for seeding (``DeepELM(name="rgb")`` equals MMDELM's RGB branch on its
        first ``k1`` layers).
    standardize : bool
    solver, weights, bias, weight_scale, update_bias, form, polar, rcond_min, dtype
        ELM-AE options (see :class:`ELMAutoEncoder`); ``form``, ``rcond_min`` and ``dtype`` are
        also the readout's.
    targets, output_activation
        Readout options (see :class:`RidgeReadout`).
    """

    def __init__(
        self,
        layer_sizes: Sequence[int] = (1000, 1000),
        lam: float | None = 1.0,
        lam_ae: float | None = None,
        random_state: int | None = None,
        name: str = "input",
        standardize: bool = True,
        solver: str = "auto",
        weights: str = "orthogonal",
        bias: str = "unit",
        weight_scale: float = 1.0,
        update_bias: bool = True,
        targets: str = "zero_one",
        output_activation: str = "identity",
        form: str = "auto",
        polar: str = "auto",
        rcond_min: float | None = None,
        dtype: Any = "float32",
    ):
        self.layer_sizes = layer_sizes
        self.lam = lam
        self.lam_ae = lam_ae
        self.random_state = random_state
        self.name = name
        self.standardize = standardize
        self.solver = solver
        self.weights = weights
        self.bias = bias
        self.weight_scale = weight_scale
        self.update_bias = update_bias
        self.targets = targets
        self.output_activation = output_activation
        self.form = form
        self.polar = polar
        self.rcond_min = rcond_min
        self.dtype = dtype

    def make_stack(self, seed: int | None = None) -> ELMAEStack:
        """The (unfitted) ELM-AE stack exactly as ``fit`` builds it."""
        return ELMAEStack(
            layer_sizes=tuple(self.layer_sizes), lam=self._ae_lam(), random_state=self._seed(seed),
            name=self.name, **self._ae_options(),
        )

    def fit(self, X: Any, y: Any) -> "DeepELM":
        self._validate_common()
        seed = resolve_seed(self.random_state)
        stack = self.make_stack(seed)
        stack._layer_params()  # validate sizes before any work
        std, Z = self._standardize_fit(X)
        y = _labels(y, Z.shape[0])
        H = stack.fit_transform(Z)
        del Z
        self.standardizer_ = std
        self.stack_ = stack
        self.n_features_in_ = stack.n_features_in_
        self._finish_fit(H, y, seed)
        return self

    def transform(self, X: Any) -> np.ndarray:
        """The last ELM-AE code of ``X`` (the readout's input)."""
        self._check_fitted()
        if self.standardizer_ is not None:
            Z = self.standardizer_.transform(X)
        else:
            Z = check_array(X, float_dtype(self.dtype), n_features=self.n_features_in_)
        return self.stack_.transform(Z)

    def _get_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta: dict[str, Any] = {"seed": self.seed_, "n_features_in": self.n_features_in_,
                                "n_features_code": self.n_features_code_}
        arrays: dict[str, np.ndarray] = {}
        self._put(meta, arrays, "standardizer", self.standardizer_)
        self._put(meta, arrays, "stack", self.stack_)
        self._put(meta, arrays, "readout", self.readout_)
        return meta, arrays

    def _set_state(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        self.seed_ = int(meta["seed"])
        self.n_features_in_ = int(meta["n_features_in"])
        self.n_features_code_ = int(meta["n_features_code"])
        self.standardizer_ = self._get(meta, arrays, "standardizer")
        self.stack_ = self._get(meta, arrays, "stack")
        self.readout_ = self._get(meta, arrays, "readout")
        self.classes_ = self.readout_.classes_


class _MultiModalBase(_DeepBase):
    def _check_modalities(self, Xs: Any, n_expected: int | None) -> list[Any]:
        mods = as_modalities(Xs)
        if n_expected is not None and len(mods) != n_expected:
            raise ValueError(f"expected {n_expected} modalities, got {len(mods)}")
        n = None
        for j, X in enumerate(mods):
            shape = np.shape(X)
            if len(shape) != 2:
                raise ValueError(f"modality {j} must be a 2-D array, got shape {shape}")
            if n is None:
                n = shape[0]
            elif shape[0] != n:
                raise ValueError(f"modalities have different numbers of samples: {n} and {shape[0]} (modality {j})")
        return mods

    def _check_features(self, mods: list[Any]) -> None:
        for j, (X, d) in enumerate(zip(mods, self.n_features_in_)):
            if np.shape(X)[1] != d:
                raise ValueError(f"modality {j} has {np.shape(X)[1]} features, but the model was fitted with {d}")


class ShallowFusionELM(_MultiModalBase):
    """Shallow fusion (Fig. 3): the modalities are concatenated, standardised together, encoded by
    ``n_layers`` ELM-AE layers (stack name ``name``, default "concat"), then the ridge readout.

    ``fit([X_rgb, X_depth], y)``; parameters as :class:`DeepELM` with ``n_hidden`` (int, or one
    size per layer) and ``n_layers`` instead of ``layer_sizes``.
    """

    def __init__(
        self,
        n_hidden: int | Sequence[int] = 1000,
        lam: float | None = 1.0,
        n_layers: int = 4,
        lam_ae: float | None = None,
        random_state: int | None = None,
        name: str = "concat",
        standardize: bool = True,
        solver: str = "auto",
        weights: str = "orthogonal",
        bias: str = "unit",
        weight_scale: float = 1.0,
        update_bias: bool = True,
        targets: str = "zero_one",
        output_activation: str = "identity",
        form: str = "auto",
        polar: str = "auto",
        rcond_min: float | None = None,
        dtype: Any = "float32",
    ):
        self.n_hidden = n_hidden
        self.lam = lam
        self.n_layers = n_layers
        self.lam_ae = lam_ae
        self.random_state = random_state
        self.name = name
        self.standardize = standardize
        self.solver = solver
        self.weights = weights
        self.bias = bias
        self.weight_scale = weight_scale
        self.update_bias = update_bias
        self.targets = targets
        self.output_activation = output_activation
        self.form = form
        self.polar = polar
        self.rcond_min = rcond_min
        self.dtype = dtype

    def make_stack(self, seed: int | None = None) -> ELMAEStack:
        n_layers = _check_int(self.n_layers, "n_layers", 0)
        return ELMAEStack(
            layer_sizes=tuple(_sizes(self.n_hidden, n_layers, "n_hidden")), lam=self._ae_lam(),
            random_state=self._seed(seed), name=self.name, **self._ae_options(),
        )

    @staticmethod
    def concatenate(Xs: Sequence[Any], dtype: Any = None) -> np.ndarray:
        """The modalities side by side (as given, or cast to ``dtype``)."""
        return np.concatenate([np.asarray(X, dtype=dtype) for X in Xs], axis=1)

    def fit(self, Xs: Any, y: Any) -> "ShallowFusionELM":
        self._validate_common()
        seed = resolve_seed(self.random_state)
        stack = self.make_stack(seed)
        stack._layer_params()
        mods = self._check_modalities(Xs, None)
        X = self.concatenate(mods)
        std, Z = self._standardize_fit(X)
        del X
        y = _labels(y, Z.shape[0])
        H = stack.fit_transform(Z) if stack.layer_sizes else Z
        del Z
        self.standardizer_ = std
        self.stack_ = stack if stack.layer_sizes else None
        self.n_features_in_ = [int(np.shape(X)[1]) for X in mods]
        self._finish_fit(H, y, seed)
        return self

    def transform(self, Xs: Any) -> np.ndarray:
        self._check_fitted()
        mods = self._check_modalities(Xs, len(self.n_features_in_))
        self._check_features(mods)
        X = self.concatenate(mods)
        Z = self.standardizer_.transform(X) if self.standardizer_ is not None else check_array(X, float_dtype(self.dtype))
        return self.stack_.transform(Z) if self.stack_ is not None else Z

    def _get_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta: dict[str, Any] = {"seed": self.seed_, "n_features_in": list(self.n_features_in_),
                                "n_features_code": self.n_features_code_}
        arrays: dict[str, np.ndarray] = {}
        self._put(meta, arrays, "standardizer", self.standardizer_)
        self._put(meta, arrays, "stack", self.stack_)
        self._put(meta, arrays, "readout", self.readout_)
        return meta, arrays

    def _set_state(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        self.seed_ = int(meta["seed"])
        self.n_features_in_ = [int(d) for d in meta["n_features_in"]]
        self.n_features_code_ = int(meta["n_features_code"])
        self.standardizer_ = self._get(meta, arrays, "standardizer")
        self.stack_ = self._get(meta, arrays, "stack")
        self.readout_ = self._get(meta, arrays, "readout")
        self.classes_ = self.readout_.classes_


class MMDELM(_MultiModalBase):
    """Multi-modal deep ELM-AE (Fig. 4, Algorithm 1).

    ``fit([X_1, ..., X_m], y)``:

    1. each modality ``j`` standardised on its own (:class:`Standardizer`) and encoded by ``k1``
       ELM-AE layers, ``ELMAEStack(name=modality_names[j])``;
    2. the codes concatenated (eq. 10) and encoded by ``k2`` shared layers,
       ``ELMAEStack(name=shared_name, first_layer=0)`` (eq. 11);
    3. :class:`RidgeReadout` on the last code (eqs. 12, 15).

    The parts are available unfitted through :meth:`make_branch_stack`, :meth:`make_shared_stack`
    and :meth:`make_readout`; fitting them in that order on the same data reproduces ``fit`` /
    ``predict`` bit for bit (the staged pipeline relies on it).

    Parameters
    ----------
    n_hidden : int or sequence of int
        Size of every hidden layer (paper: 4000), or ``k1 + k2`` sizes (branch layers first).
    lam : float, inf or None
        Readout regularisation (and the AE layers' unless ``lam_ae`` is given).
    k1, k2 : int
        Depth of the per-modality branches and of the shared part.
    lam_ae : float, inf or None
        None: same as ``lam``.
    random_state : int or None
    modality_names : sequence of str
        Stack names of the branches, in modality order (default ("rgb", "depth")).
    shared_name : str
        Stack name of the fusion layers (default "shared").
    standardize : bool
    (the other options as in :class:`DeepELM`)
    """

    def __init__(
        self,
        n_hidden: int | Sequence[int] = 1000,
        lam: float | None = 1.0,
        k1: int = 2,
        k2: int = 2,
        lam_ae: float | None = None,
        random_state: int | None = None,
        modality_names: Sequence[str] = ("rgb", "depth"),
        shared_name: str = "shared",
        standardize: bool = True,
        solver: str = "auto",
        weights: str = "orthogonal",
        bias: str = "unit",
        weight_scale: float = 1.0,
        update_bias: bool = True,
        targets: str = "zero_one",
        output_activation: str = "identity",
        form: str = "auto",
        polar: str = "auto",
        rcond_min: float | None = None,
        dtype: Any = "float32",
    ):
        self.n_hidden = n_hidden
        self.lam = lam
        self.k1 = k1
        self.k2 = k2
        self.lam_ae = lam_ae
        self.random_state = random_state
        self.modality_names = modality_names
        self.shared_name = shared_name
        self.standardize = standardize
        self.solver = solver
        self.weights = weights
        self.bias = bias
        self.weight_scale = weight_scale
        self.update_bias = update_bias
        self.targets = targets
        self.output_activation = output_activation
        self.form = form
        self.polar = polar
        self.rcond_min = rcond_min
        self.dtype = dtype

    def _all_sizes(self) -> tuple[list[int], list[int]]:
        k1 = _check_int(self.k1, "k1", 0)
        k2 = _check_int(self.k2, "k2", 0)
        sizes = _sizes(self.n_hidden, k1 + k2, "n_hidden")
        return sizes[:k1], sizes[k1:]

    def _names(self) -> list[str]:
        names = self.modality_names
        if isinstance(names, str) or not isinstance(names, Sequence) or len(names) == 0:
            raise ValueError(f"modality_names must be a non-empty sequence of names, got {names!r}")
        names = list(names)
        if len(set(names)) != len(names) or self.shared_name in names:
            raise ValueError(f"modality_names {names} and shared_name {self.shared_name!r} must all differ")
        return names

    def make_standardizer(self) -> Standardizer | None:
        """The (unfitted) per-modality standardiser ``fit`` uses (None if ``standardize`` is off)."""
        return Standardizer(dtype=float_dtype(self.dtype).name) if self.standardize else None

    def make_branch_stack(self, j: int, seed: int | None = None) -> ELMAEStack:
        """The (unfitted) ``k1``-layer stack of modality ``j``, named ``modality_names[j]``."""
        branch, _shared = self._all_sizes()
        return ELMAEStack(
            layer_sizes=tuple(branch), lam=self._ae_lam(), random_state=self._seed(seed),
            name=self._names()[j], **self._ae_options(),
        )

    def make_shared_stack(self, seed: int | None = None) -> ELMAEStack:
        """The (unfitted) ``k2``-layer fusion stack, named ``shared_name``."""
        _branch, shared = self._all_sizes()
        return ELMAEStack(
            layer_sizes=tuple(shared), lam=self._ae_lam(), random_state=self._seed(seed),
            name=self.shared_name, **self._ae_options(),
        )

    def fit(self, Xs: Any, y: Any) -> "MMDELM":
        self._validate_common()
        branch_sizes, shared_sizes = self._all_sizes()
        names = self._names()
        mods = self._check_modalities(Xs, len(names))
        n = np.shape(mods[0])[0]
        y = _labels(y, n)
        seed = resolve_seed(self.random_state)
        dtype = float_dtype(self.dtype)
        stds, stacks, codes = [], [], []
        for j, X in enumerate(mods):
            stack = self.make_branch_stack(j, seed)
            stack._layer_params()
            std, Z = self._standardize_fit(X)
            C = stack.fit_transform(Z) if branch_sizes else Z
            del Z
            stds.append(std)
            stacks.append(stack if branch_sizes else None)
            codes.append(C)
            del C
        self.n_features_in_ = [int(np.shape(X)[1]) for X in mods]
        H = np.concatenate(codes, axis=1) if len(codes) > 1 else codes[0]
        del codes
        shared = self.make_shared_stack(seed)
        if shared_sizes:
            H = shared.fit_transform(H)
        self.standardizers_ = stds
        self.branch_stacks_ = stacks
        self.shared_stack_ = shared if shared_sizes else None
        self.n_features_fused_ = sum(s.n_features_out_ if s is not None else d
                                     for s, d in zip(stacks, self.n_features_in_))
        assert H.dtype == dtype
        self._finish_fit(H, y, seed)
        return self

    def transform_branches(self, Xs: Any) -> list[np.ndarray]:
        """The per-modality codes ``H_{k1, j}`` of ``Xs``."""
        self._check_fitted()
        mods = self._check_modalities(Xs, len(self.n_features_in_))
        self._check_features(mods)
        dtype = float_dtype(self.dtype)
        codes = []
        for X, std, stack in zip(mods, self.standardizers_, self.branch_stacks_):
            Z = std.transform(X) if std is not None else check_array(X, dtype)
            codes.append(stack.transform(Z) if stack is not None else Z)
        return codes

    def transform(self, Xs: Any) -> np.ndarray:
        """The joint code ``H_{k1+k2}`` of ``Xs`` (the readout's input)."""
        codes = self.transform_branches(Xs)
        H = np.concatenate(codes, axis=1) if len(codes) > 1 else codes[0]
        del codes
        return self.shared_stack_.transform(H) if self.shared_stack_ is not None else H

    def _get_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta: dict[str, Any] = {"seed": self.seed_, "n_features_in": list(self.n_features_in_),
                                "n_features_fused": self.n_features_fused_,
                                "n_features_code": self.n_features_code_,
                                "n_modalities": len(self.n_features_in_)}
        arrays: dict[str, np.ndarray] = {}
        for j, (std, stack) in enumerate(zip(self.standardizers_, self.branch_stacks_)):
            self._put(meta, arrays, f"standardizer{j}", std)
            self._put(meta, arrays, f"branch{j}", stack)
        self._put(meta, arrays, "shared", self.shared_stack_)
        self._put(meta, arrays, "readout", self.readout_)
        return meta, arrays

    def _set_state(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        self.seed_ = int(meta["seed"])
        self.n_features_in_ = [int(d) for d in meta["n_features_in"]]
        self.n_features_fused_ = int(meta["n_features_fused"])
        self.n_features_code_ = int(meta["n_features_code"])
        m = int(meta["n_modalities"])
        self.standardizers_ = [self._get(meta, arrays, f"standardizer{j}") for j in range(m)]
        self.branch_stacks_ = [self._get(meta, arrays, f"branch{j}") for j in range(m)]
        self.shared_stack_ = self._get(meta, arrays, "shared")
        self.readout_ = self._get(meta, arrays, "readout")
        self.classes_ = self.readout_.classes_
