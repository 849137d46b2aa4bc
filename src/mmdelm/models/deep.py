"""Deep ELM models: single-modality DeepELM, ShallowFusionELM (Fig. 3) and MMDELM (Fig. 4, Algorithm 1).

Each model is defined once, by its :meth:`~_DeepBase.plan`: an ordered list of
:class:`~mmdelm.models.plan.Piece` steps (inputs side by side -> optional :class:`Standardizer`
-> optional :class:`ELMAEStack`), followed by :class:`RidgeReadout` on the last step's code.
``fit`` / ``transform`` run the plan; :mod:`mmdelm.models.joint` runs the plans of several
models at once, sharing the pieces they have in common (the three classes implement its
protocol: ``plan``, ``make_readout``, ``adopt``). The paper's final "original ELM" uses
``H_{k1+k2}`` itself as its hidden layer (eqs. 12, 15), so no further random layer is drawn.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..checks import check_int, check_lam
from ._base import (
    BaseModel,
    as_modalities,
    build_part,
    check_array,
    check_labels,
    part_state,
    prefixed,
    resolve_seed,
    sub_state,
)
from .autoencoder import ELMAEStack
from .elm import ReadoutPredictor, RidgeReadout
from .linalg.common import float_dtype
from .plan import Piece, input_name, run_plan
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
        return [check_int(s, f"every size in {what}", 1) for s in n_hidden]
    return [check_int(n_hidden, what, 1)] * count


class _DeepBase(ReadoutPredictor, BaseModel):
    """Everything but the plan: validation, fit/transform by the plan, readout, persistence.

    Subclasses define :meth:`plan` and :meth:`_inputs` (``X`` -> list of 2-D arrays).
    """

    _fitted_attr = "readout_"

    def plan(self, seed: int | None = None) -> list[Piece]:
        """The model's unfitted steps, seeded with ``seed`` (default: ``random_state``)."""
        raise NotImplementedError

    def _inputs(self, X: Any) -> list[Any]:
        raise NotImplementedError

    def _ae_lam(self) -> Any:
        return self.lam if self.lam_ae is None else self.lam_ae

    def _stack(self, sizes: Sequence[int], seed: int, name: str) -> ELMAEStack | None:
        """The ELM-AE stack of ``sizes`` named ``name`` (None for no layers)."""
        if not sizes:
            return None
        stack = ELMAEStack(layer_sizes=tuple(sizes), lam=self._ae_lam(), random_state=seed, name=name,
                           **{k: getattr(self, k) for k in _AE_KEYS})
        stack._layer_params()  # validate before any work
        return stack

    def _standardizer(self) -> Standardizer | None:
        return Standardizer(dtype=float_dtype(self.dtype).name) if self.standardize else None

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
            raise ValueError("random_state is None: pass seed= (or set random_state) to build a plan")
        return resolve_seed(self.random_state)

    def _validate_common(self) -> None:
        float_dtype(self.dtype)
        check_lam(self.lam)
        if self.lam_ae is not None:
            check_lam(self.lam_ae, "lam_ae")
        self.make_readout()._validate()

    def _checked_inputs(self, X: Any, n_expected: int | None) -> list[Any]:
        mods = self._inputs(X)
        if n_expected is not None and len(mods) != n_expected:
            raise ValueError(f"expected {n_expected} modalities, got {len(mods)}")
        n = None
        for j, M in enumerate(mods):
            shape = np.shape(M)
            if len(shape) != 2:
                raise ValueError(f"modality {j} must be a 2-D array, got shape {shape}")
            if n is None:
                n = shape[0]
            elif shape[0] != n:
                raise ValueError(f"modalities have different numbers of samples: {n} and {shape[0]} (modality {j})")
        return mods

    def _as_dtype(self, mods: list[Any]) -> list[np.ndarray]:
        # With standardisation the standardiser reads the input as given (see fit_input);
        # without, every input is checked and cast to the model's dtype here.
        if self.standardize:
            return mods
        dtype = float_dtype(self.dtype)
        return [check_array(M, dtype) for M in mods]

    def fit(self, X: Any, y: Any) -> "_DeepBase":
        """Fit the plan's pieces in order on ``X``, then the readout on the last code."""
        self._validate_common()
        seed = resolve_seed(self.random_state)
        pieces = self.plan(seed)
        mods = self._checked_inputs(X, None)
        y = _labels(y, np.shape(mods[0])[0])
        H = run_plan(pieces, self._as_dtype(mods), fit=True)
        readout = self.make_readout().fit(H, y)
        del H
        return self.adopt(pieces, readout, [int(np.shape(M)[1]) for M in mods], seed)

    def adopt(self, pieces: list[Piece], readout: RidgeReadout, n_features_in: Sequence[int],
              seed: int | None = None) -> "_DeepBase":
        """This model, fitted: ``pieces`` are its plan's pieces fitted in order on inputs of
        ``n_features_in`` features each, ``readout`` the readout fitted on the last code (what
        ``fit`` does; :mod:`mmdelm.models.joint` fits the pieces itself)."""
        if [(p.name, p.inputs) for p in pieces] != [(p.name, p.inputs) for p in self.plan(seed)]:
            raise ValueError("pieces are not this model's plan")
        self.pieces_ = list(pieces)
        self.n_features_in_ = [int(d) for d in n_features_in]
        self.readout_ = readout
        self.classes_ = readout.classes_
        self.seed_ = self._seed(seed)
        self.n_features_code_ = int(readout.n_features_in_)
        return self

    def transform(self, X: Any) -> np.ndarray:
        """The last code of ``X`` (the readout's input), (n, n_features_code_)."""
        self._check_fitted()
        mods = self._checked_inputs(X, len(self.n_features_in_))
        for j, (M, d) in enumerate(zip(mods, self.n_features_in_)):
            if np.shape(M)[1] != d:
                raise ValueError(f"modality {j} has {np.shape(M)[1]} features, but the model was fitted with {d}")
        return run_plan(self.pieces_, self._as_dtype(mods), fit=False)

    def piece(self, name: str) -> Piece:
        """The fitted piece ``name``."""
        self._check_fitted()
        for p in self.pieces_:
            if p.name == name:
                return p
        raise KeyError(f"no piece {name!r}; pieces: {[p.name for p in self.pieces_]}")

    # -- persistence --------------------------------------------------------------------------

    @staticmethod
    def _put(meta: dict[str, Any], arrays: dict[str, np.ndarray], key: str, part: BaseModel | None) -> None:
        if part is None:
            meta[key] = None
            return
        meta[key], a = part_state(part)
        arrays.update(prefixed(key, a))

    @staticmethod
    def _get(meta: dict[str, Any], arrays: dict[str, np.ndarray], key: str) -> Any:
        entry = meta[key]  # (the schema admits only a Standardizer, ELMAEStack or RidgeReadout here)
        return None if entry is None else build_part(entry, sub_state(key, arrays))

    def _get_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta: dict[str, Any] = {"seed": self.seed_, "n_features_in": list(self.n_features_in_),
                                "n_features_code": self.n_features_code_, "pieces": []}
        arrays: dict[str, np.ndarray] = {}
        for i, p in enumerate(self.pieces_):
            entry: dict[str, Any] = {"name": p.name, "inputs": list(p.inputs)}
            self._put(entry, arrays, f"piece{i}.standardizer", p.standardizer)
            self._put(entry, arrays, f"piece{i}.stack", p.stack)
            meta["pieces"].append(entry)
        self._put(meta, arrays, "readout", self.readout_)
        return meta, arrays

    def _set_state(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        self.seed_ = int(meta["seed"])
        self.n_features_in_ = [int(d) for d in meta["n_features_in"]]
        self.n_features_code_ = int(meta["n_features_code"])
        self.pieces_ = [
            Piece(e["name"], tuple(e["inputs"]), self._get(e, arrays, f"piece{i}.standardizer"),
                  self._get(e, arrays, f"piece{i}.stack"))
            for i, e in enumerate(meta["pieces"])
        ]
        self.readout_ = self._get(meta, arrays, "readout")
        self.classes_ = self.readout_.classes_
        # The file's schema checks that the pieces chain; that they are this model's plan (as
        # adopt requires) is the model's own rule.
        if [(p.name, p.inputs) for p in self.pieces_] != [(p.name, p.inputs) for p in self.plan(self.seed_)]:
            raise ValueError("pieces are not this model's plan")


class DeepELM(_DeepBase):
    """Stack of ELM-AE layers on one input, then the ridge readout (RGB-only / depth-only rows of
    Table 1).

    ``fit(X, y)``: :class:`Standardizer` (if ``standardize``) ->
    ``ELMAEStack(n_layers layers of n_hidden, lam_ae, name=name)`` -> :class:`RidgeReadout` (``lam``).

    Parameters
    ----------
    n_hidden : int or sequence of int
        Size of every ELM-AE layer, or one size per layer.
    n_layers : int
        Number of ELM-AE layers (0: the readout on the standardised input).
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
        n_hidden: int | Sequence[int] = 1000,
        lam: float | None = 1.0,
        n_layers: int = 2,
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

    def plan(self, seed: int | None = None) -> list[Piece]:
        seed = self._seed(seed)
        sizes = _sizes(self.n_hidden, check_int(self.n_layers, "n_layers", 0), "n_hidden")
        return [Piece(self.name, (input_name(0),), self._standardizer(), self._stack(sizes, seed, self.name))]

    def _inputs(self, X: Any) -> list[Any]:
        return [X]


class ShallowFusionELM(_DeepBase):
    """Shallow fusion (Fig. 3): the modalities are concatenated, standardised together, encoded by
    ``n_layers`` ELM-AE layers (stack name ``name``, default "concat"), then the ridge readout.

    ``fit([X_rgb, X_depth], y)``; parameters as :class:`DeepELM`.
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

    def plan(self, seed: int | None = None) -> list[Piece]:
        seed = self._seed(seed)
        n_layers = check_int(self.n_layers, "n_layers", 0)
        sizes = _sizes(self.n_hidden, n_layers, "n_hidden")
        # The inputs are joined before standardising: one standardiser over all features.
        return [Piece(self.name, (input_name(0), input_name(1)), self._standardizer(),
                      self._stack(sizes, seed, self.name))]

    def _inputs(self, X: Any) -> list[Any]:
        mods = as_modalities(X)
        if len(mods) != 2:
            raise ValueError(f"shallow fusion takes 2 modalities, got {len(mods)}")
        return mods


class MMDELM(_DeepBase):
    """Multi-modal deep ELM-AE (Fig. 4, Algorithm 1).

    ``fit([X_1, ..., X_m], y)``:

    1. each modality ``j`` standardised on its own (:class:`Standardizer`) and encoded by ``k1``
       ELM-AE layers, ``ELMAEStack(name=modality_names[j])``;
    2. the codes concatenated (eq. 10) and encoded by ``k2`` shared layers,
       ``ELMAEStack(name=shared_name, first_layer=0)`` (eq. 11);
    3. :class:`RidgeReadout` on the last code (eqs. 12, 15).

    :meth:`plan` gives these steps unfitted (one :class:`Piece` per branch, then the shared one).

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

    def _names(self) -> list[str]:
        names = self.modality_names
        if isinstance(names, str) or not isinstance(names, Sequence) or len(names) == 0:
            raise ValueError(f"modality_names must be a non-empty sequence of names, got {names!r}")
        names = list(names)
        if len(set(names)) != len(names) or self.shared_name in names:
            raise ValueError(f"modality_names {names} and shared_name {self.shared_name!r} must all differ")
        return names

    def plan(self, seed: int | None = None) -> list[Piece]:
        seed = self._seed(seed)
        k1 = check_int(self.k1, "k1", 0)
        k2 = check_int(self.k2, "k2", 0)
        sizes = _sizes(self.n_hidden, k1 + k2, "n_hidden")
        names = self._names()
        branches = [Piece(name, (input_name(j),), self._standardizer(), self._stack(sizes[:k1], seed, name))
                    for j, name in enumerate(names)]
        shared = Piece(self.shared_name, tuple(names), None, self._stack(sizes[k1:], seed, self.shared_name))
        return branches + [shared]

    def _inputs(self, X: Any) -> list[Any]:
        mods = as_modalities(X)
        if len(mods) != len(self._names()):
            raise ValueError(f"expected {len(self._names())} modalities ({self._names()}), got {len(mods)}")
        return mods
