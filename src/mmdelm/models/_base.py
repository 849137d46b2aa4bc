"""Small scikit-learn-like base: parameters, input validation, seeding, one-file persistence.

No scikit-learn dependency. The contract follows ``sklearn.base.BaseEstimator``:

* the parameters are exactly the keyword arguments of ``__init__``, stored unchanged as
  attributes of the same name; ``__init__`` does no work and no validation (an invalid value is
  reported by ``fit``);
* fitted state lives in attributes ending with ``_``;
* ``get_params()`` / ``set_params(**p)`` / ``clone(est)``.

Persistence (:meth:`BaseModel.save`, :func:`load_model`): a model file holds the class name, the
parameters and the fitted state. The library's classes write their state in a schema of their
own (:data:`mmdelm.models._format.SCHEMAS`). Any other subclass, such as a user's model in a
module of :mod:`mmdelm.models`, is saved as its fitted attributes, with nothing to implement:
every public attribute whose name ends in ``_`` must be a JSON value (a number, string, bool,
null, or a list of them), a numeric or string array, or a fitted model (saved the same way,
nested). Loading imports the modules of :mod:`mmdelm.models` to find a class it does not know.
"""

from __future__ import annotations

import importlib
import inspect
import json
import logging
import os
import pkgutil
import sys
import zipfile
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from ..checks import one_line
from ..io import atomic_path
from ._format import FORMAT_1, PARAM, ModelFileError, check_file
from .linalg.common import float_dtype

__all__ = [
    "BaseModel",
    "NotFittedError",
    "ModelFileError",
    "clone",
    "layer_rng",
    "resolve_seed",
    "stack_name_hash",
    "save_model",
    "load_model",
    "load_model_with_metadata",
    "FORMAT",
]

#: Identifier of the on-disk format written by :meth:`BaseModel.save` (its schema:
#: :data:`mmdelm.models._format.SCHEMAS`).
FORMAT = FORMAT_1

_REGISTRY: dict[str, type["BaseModel"]] = {}

log = logging.getLogger(__name__)


class NotFittedError(ValueError, AttributeError):
    """The model is used before ``fit``."""


# --------------------------------------------------------------------------------------------
# seeding


def stack_name_hash(name: str) -> int:
    """Stable 32-bit hash of a stack name (``zlib.crc32`` of its UTF-8 bytes)."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a stack name must be a non-empty string, got {name!r}")
    return zlib.crc32(name.encode("utf-8"))


def resolve_seed(random_state: Any) -> int:
    """A non-negative int seed: ``random_state`` itself, or fresh OS entropy when it is None."""
    if random_state is None:
        return int(np.random.SeedSequence().entropy) % (2**63)
    if isinstance(random_state, (bool, np.bool_)) or not isinstance(random_state, (int, np.integer)):
        raise ValueError(f"random_state must be a non-negative int or None, got {random_state!r}")
    if random_state < 0:
        raise ValueError(f"random_state must be a non-negative int or None, got {random_state!r}")
    return int(random_state)


def layer_rng(seed: int, name: str, index: int) -> np.random.Generator:
    """Generator of layer ``index`` of the stack ``name``: seeded by ``(seed, crc32(name), index)``.

    This makes seeding composable: layer ``i`` of a stack depends only on these three values, so
    a 4-layer stack shares its first 2 layers with a 2-layer stack of the same name and seed, and
    a stack with ``first_layer=2`` continues it.
    """
    return np.random.default_rng(np.random.SeedSequence([int(seed), stack_name_hash(name), int(index)]))


# --------------------------------------------------------------------------------------------
# parameters


class BaseModel:
    """Parameters = ``__init__`` signature; ``get_params``/``set_params``; ``save``/``load``."""

    #: names of fitted attributes that must exist after fit (for the not-fitted check)
    _fitted_attr: ClassVar[str] = "n_features_in_"

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        _REGISTRY[cls.__name__] = cls

    @classmethod
    def _get_param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        names = []
        for p in sig.parameters.values():
            if p.name == "self":
                continue
            if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                raise TypeError(f"{cls.__name__}.__init__ must not take *args/**kwargs")
            names.append(p.name)
        return names

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The constructor parameters (``deep`` is accepted for scikit-learn compatibility;
        no parameter of these models is itself an estimator)."""
        return {name: getattr(self, name) for name in self._get_param_names()}

    def set_params(self, **params: Any) -> "BaseModel":
        valid = set(self._get_param_names())
        for key, value in params.items():
            if key not in valid:
                raise ValueError(f"invalid parameter {key!r} for {type(self).__name__}; valid: {sorted(valid)}")
            setattr(self, key, value)
        return self

    def __repr__(self) -> str:
        sig = inspect.signature(type(self).__init__)
        parts = []
        for name in self._get_param_names():
            value = getattr(self, name, None)
            default = sig.parameters[name].default
            if default is inspect.Parameter.empty or not _same(value, default):
                parts.append(f"{name}={value!r}")
        return f"{type(self).__name__}({', '.join(parts)})"

    # -- fitted state -----------------------------------------------------------------------

    def _check_fitted(self) -> None:
        if not hasattr(self, self._fitted_attr):
            raise NotFittedError(f"this {type(self).__name__} is not fitted yet; call fit first")

    def _dtype(self) -> np.dtype:
        return float_dtype(getattr(self, "dtype", "float32"))

    # -- persistence ------------------------------------------------------------------------

    def _get_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """(JSON-able fitted scalars, arrays) of a fitted model: by default its fitted
        attributes (the module docstring); the library's classes write their own schema."""
        return _attributes_state(self)

    def _set_state(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        """Restore what :meth:`_get_state` wrote (checked against the schema before)."""
        for name, value in meta["attributes"].items():
            setattr(self, name, value)
        for name in meta["arrays"]:
            setattr(self, name, arrays[name])
        for name, entry in meta["models"].items():
            setattr(self, name, build_part(entry, sub_state(name, arrays)))

    def save(self, path: str | os.PathLike[str], metadata: Mapping[str, Any] | None = None) -> Path:
        """Write the fitted model to ONE ``.npz`` file atomically (arrays + JSON description in a
        string array; no pickle). ``load`` of it predicts bit-identically. ``metadata``: an
        optional JSON-able mapping stored with it (:func:`load_model_with_metadata` reads it)."""
        return save_model(self, path, metadata)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> "BaseModel":
        """Read a model written by :meth:`save`; it must be an instance of ``cls``."""
        model = load_model(path)
        if not isinstance(model, cls):
            raise TypeError(f"{path} holds a {type(model).__name__}, not a {cls.__name__}")
        return model


def _same(a: Any, b: Any) -> bool:
    try:
        return bool(a == b) if not isinstance(a, np.ndarray) else False
    except Exception:  # noqa: BLE001 - repr only
        return False


def clone(model: BaseModel) -> BaseModel:
    """A new unfitted model with the same parameters."""
    return type(model)(**model.get_params())


# --------------------------------------------------------------------------------------------
# persistence


def _jsonable_params(params: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in params.items():
        if isinstance(v, np.dtype) or (isinstance(v, type) and issubclass(v, np.generic)):
            v = np.dtype(v).name
        elif isinstance(v, np.generic):
            v = v.item()
        elif isinstance(v, tuple):
            v = list(v)
        out[k] = v
    return out


def _attributes_state(model: BaseModel) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The generic state of ``model``: ``{"attributes", "arrays", "models"}`` (the module
    docstring; its schema is :func:`mmdelm.models._format.attributes_schema`)."""
    attributes: dict[str, Any] = {}
    names: list[str] = []
    models: dict[str, Any] = {}
    arrays: dict[str, np.ndarray] = {}
    for name, value in sorted(vars(model).items()):
        if name.startswith("_") or not name.endswith("_"):
            continue
        where = f"{type(model).__name__}.{name}"
        if isinstance(value, BaseModel):
            value._check_fitted()
            models[name], sub = part_state(value)
            arrays.update(prefixed(name, sub))
        elif isinstance(value, np.ndarray):
            if value.dtype.kind not in "biufU":
                raise ValueError(f"{where} is a {value.dtype} array: a saved array must hold numbers or strings")
            names.append(name)
            arrays[name] = value
        else:
            value = _plain(value)
            if not PARAM.test(value):
                raise ValueError(f"{where} is a {type(value).__name__}: a fitted attribute must be a number, "
                                 "string, bool, null, a list of them, an array or a fitted model to be saved")
            attributes[name] = value
    return {"attributes": attributes, "arrays": names, "models": models}, arrays


def _plain(value: Any) -> Any:
    """``value`` with numpy scalars as Python ones and tuples as lists, at any depth."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def part_state(part: BaseModel) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The ``{"class", "params", "state"}`` entry of the fitted model ``part``, and its arrays:
    how a model inside another is saved."""
    meta, arrays = part._get_state()
    return {"class": type(part).__name__, "params": _jsonable_params(part.get_params()), "state": meta}, arrays


def build_part(entry: dict[str, Any], arrays: dict[str, np.ndarray]) -> BaseModel:
    """The model of a checked ``{"class", "params", "state"}`` entry and its arrays (what
    :func:`part_state` wrote). ValueError when its state leaves it unfitted (a class whose
    ``_set_state`` does not restore its ``_fitted_attr``), rather than a model that fails later."""
    cls = _REGISTRY[entry["class"]]
    part = cls(**_restore_params(cls, entry["params"]))
    part._set_state(entry["state"], arrays)
    try:
        part._check_fitted()
    except NotFittedError:
        raise ValueError(f"its {cls.__name__} is not fitted once its state is restored "
                         f"(no {part._fitted_attr!r} after _set_state)") from None
    return part


def _restore_params(cls: type[BaseModel], params: dict[str, Any]) -> dict[str, Any]:
    sig = inspect.signature(cls.__init__)
    out = {}
    for k, v in params.items():
        default = sig.parameters[k].default if k in sig.parameters else None
        if isinstance(v, list) and not isinstance(default, list):
            v = tuple(v)
        out[k] = v
    return out


def _checked_metadata(metadata: Mapping[str, Any]) -> dict[str, Any]:
    """``metadata`` as a plain dict, ValueError unless it is strict JSON (str keys, no NaN):
    readers in other languages must be able to parse what is shipped with a model."""
    if not isinstance(metadata, Mapping):
        raise ValueError(f"metadata must be a mapping, got {type(metadata).__name__}")
    try:
        return json.loads(json.dumps(dict(metadata), allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"metadata must be JSON-able (str keys, finite numbers): {exc}") from None


def save_model(
    model: BaseModel, path: str | os.PathLike[str], metadata: Mapping[str, Any] | None = None
) -> Path:
    """Write ``model`` to ``path`` (see :meth:`BaseModel.save`); ``metadata`` goes into the
    file's ``__meta__`` description under ``"metadata"``."""
    model._check_fitted()
    meta, arrays = model._get_state()
    doc = {
        "format": FORMAT,
        "class": type(model).__name__,
        "params": _jsonable_params(model.get_params()),
        "state": meta,
    }
    # Optional key, so the format stays FORMAT: files without it load as before, and readers
    # that do not know it ignore it.
    if metadata is not None:
        doc["metadata"] = _checked_metadata(metadata)
    text = json.dumps(doc, allow_nan=True, sort_keys=True)
    for key, arr in arrays.items():
        if key.startswith("__"):
            raise ValueError(f"array name {key!r} is reserved")
        if np.asarray(arr).dtype.hasobject:
            raise ValueError(f"array {key!r} has dtype object, which cannot be saved without pickle")
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, __meta__=np.array(text), **arrays)
    return path


def _read_model_file(path: str | os.PathLike[str]) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The ``__meta__`` description and the arrays of a model file, checked against the schema
    of its format version (:func:`mmdelm.models._format.check_file`).

    Every failure is one line that begins with the path: FileNotFoundError when there is no
    file, :class:`ModelFileError` (a ValueError) for anything else.
    """
    if not Path(path).is_file():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ModelFileError(f"{path}: not an mmdelm model file (not a readable .npz: {exc})") from None
    if not isinstance(z, np.lib.npyio.NpzFile):  # a plain .npy array
        raise ModelFileError(f"{path}: not an mmdelm model file (a .npy array, not an .npz archive)")
    with z:
        if "__meta__" not in z.files:
            raise ModelFileError(f"{path}: not an mmdelm model file (no __meta__)")
        arrays = {}
        for name in z.files:
            try:
                arrays[name] = z[name]
            except ValueError as exc:
                # allow_pickle=False refuses object arrays: unpickling a file could run code.
                problem = "an object array, which needs pickle" if "allow_pickle" in str(exc) else exc
                raise ModelFileError(f"{path}: member {name!r} is {problem}") from None
            except (zipfile.BadZipFile, EOFError, OSError) as exc:
                raise ModelFileError(f"{path}: corrupt mmdelm model file (member {name!r}: {exc})") from None
    meta = arrays.pop("__meta__")
    if meta.ndim != 0 or meta.dtype.kind != "U":
        raise ModelFileError(f"{path}: __meta__ is {meta.dtype} {meta.shape}, expected a 0-d string")
    try:
        doc = json.loads(str(meta[()]))
    except ValueError as exc:
        raise ModelFileError(f"{path}: corrupt mmdelm model file (__meta__ is not JSON: {exc})") from None
    check_file(path, doc, arrays, _param_names, _lineage)
    return doc, arrays


def _registered(cls: str) -> type[BaseModel] | None:
    """The model class named ``cls``; a name not registered yet imports every module of
    :mod:`mmdelm.models` once (a user's model is defined in one: nothing may have imported it)."""
    global _imported_all
    if cls not in _REGISTRY and not _imported_all:
        _imported_all = True
        package = sys.modules[__package__]
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            try:
                importlib.import_module(info.name)
            except Exception as exc:  # noqa: BLE001 - a broken user module must not break loading others
                log.warning("cannot import %s (%s: %s)", info.name, type(exc).__name__, exc)
    return _REGISTRY.get(cls)


_imported_all = False


def _param_names(cls: str) -> list[str] | None:
    """The constructor parameters of the model class ``cls`` (None if unknown)."""
    found = _registered(cls)
    return None if found is None else found._get_param_names()


def _lineage(cls: str) -> list[tuple[str, bool]]:
    """``(name, defines _get_state)`` of each class in the MRO of the known model class ``cls``,
    up to :class:`BaseModel`: what chooses the schema of its state."""
    mro = _REGISTRY[cls].__mro__
    return [(k.__name__, "_get_state" in vars(k)) for k in mro[: mro.index(BaseModel) + 1]]


def load_model_with_metadata(path: str | os.PathLike[str]) -> tuple[BaseModel, dict[str, Any]]:
    """The model written by :meth:`BaseModel.save` and the ``metadata`` saved with it (``{}``
    for a file saved without). FileNotFoundError, or :class:`ModelFileError` naming the file
    and what is wrong with it, whatever is wrong inside."""
    doc, arrays = _read_model_file(path)
    try:
        model = build_part(doc, arrays)
    except ValueError as exc:  # what the schema cannot see: e.g. pieces that are not the params' plan
        raise ModelFileError(f"{path}: {one_line(exc)}") from None
    return model, doc.get("metadata", {})


def load_model(path: str | os.PathLike[str]) -> BaseModel:
    """Load any model written by :meth:`BaseModel.save` (the class is read from the file)."""
    return load_model_with_metadata(path)[0]


def sub_state(prefix: str, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The arrays under ``prefix.`` with the prefix removed."""
    p = prefix + "."
    return {k[len(p):]: v for k, v in arrays.items() if k.startswith(p)}


def prefixed(prefix: str, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {f"{prefix}.{k}": v for k, v in arrays.items()}


# --------------------------------------------------------------------------------------------
# validation


def check_array(
    X: Any, dtype: np.dtype, *, name: str = "X", n_features: int | None = None
) -> np.ndarray:
    """2-D, non-empty, finite, numeric array as a C-contiguous ``dtype`` array (copied only when
    needed). Clear ``ValueError`` otherwise."""
    try:
        A = np.asarray(X)
    except Exception as exc:  # noqa: BLE001
        raise ValueError(f"{name} cannot be converted to an array: {exc}") from exc
    if A.dtype.kind not in "biuf":
        raise ValueError(f"{name} must be numeric, got dtype {A.dtype}")
    if A.ndim != 2:
        raise ValueError(f"{name} must be 2-D (n_samples, n_features), got shape {A.shape}")
    if A.shape[0] == 0 or A.shape[1] == 0:
        raise ValueError(f"{name} is empty: shape {A.shape}")
    if n_features is not None and A.shape[1] != n_features:
        raise ValueError(f"{name} has {A.shape[1]} features, but the model was fitted with {n_features}")
    A = np.ascontiguousarray(A, dtype=dtype)
    if not np.isfinite(A).all():
        raise ValueError(f"{name} contains NaN or infinity")
    return A


def check_labels(y: Any, n_samples: int) -> np.ndarray:
    y = np.asarray(y)
    if y.ndim == 2 and y.shape[1] == 1:
        y = y[:, 0]
    if y.ndim != 1:
        raise ValueError(f"y must be 1-D (n_samples,), got shape {y.shape}")
    if y.shape[0] != n_samples:
        raise ValueError(f"X and y have different lengths: {n_samples} and {y.shape[0]}")
    if y.dtype.hasobject:
        raise ValueError("y must be numeric or strings, not objects")
    if y.dtype.kind == "f" and not np.isfinite(y).all():
        raise ValueError("y contains NaN or infinity")
    return y


def as_modalities(Xs: Any, name: str = "X") -> list[Any]:
    """A sequence of per-modality arrays; a single 2-D array counts as one modality."""
    if isinstance(Xs, np.ndarray):
        if Xs.ndim == 2:
            return [Xs]
        raise ValueError(f"{name} must be a sequence of 2-D arrays (one per modality), got an array of shape {Xs.shape}")
    if not isinstance(Xs, Sequence) or isinstance(Xs, (str, bytes)) or len(Xs) == 0:
        raise ValueError(f"{name} must be a non-empty sequence of 2-D arrays, one per modality")
    return list(Xs)
