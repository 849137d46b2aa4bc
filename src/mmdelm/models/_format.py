"""The model file format: one schema per format version, and the check of a file against it.

A model file (:func:`mmdelm.models._base.save_model`) is an npz archive: ``__meta__``, a 0-d
string array holding a JSON description, and the model's arrays. In format ``mmdelm.models/1``
the description is ``{"format", "class", "params", "state"}`` and, optionally, ``"metadata"``
(a JSON object). ``params`` are exactly the class's constructor parameters. ``state`` follows
the class's schema in :data:`SCHEMAS` (that of the nearest class in its MRO that has one, or, for
a class that inherits ``BaseModel``'s own ``_get_state``, :func:`attributes_schema`: a user's
model saved as its fitted attributes): scalars in the JSON, arrays in the archive under the
part's prefix; parts nest (a stack's layers, a classifier's readout, a deep model's pieces and
readout, a user's model's fitted models). Every array belongs to exactly one part and has the dtype and shape its schema
derives from the JSON (so the shapes chain: a layer's input is the previous layer's output);
every float is finite.

:func:`check_file` refuses a file that breaks any of this with :class:`ModelFileError` before
a model is built from it, so a crafted file can never reach a model's ``_set_state`` with
missing keys or mismatched arrays.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["ModelFileError", "check_file", "SCHEMAS"]

#: Class name -> its constructor parameter names (the model registry of :mod:`._base`).
ParamNames = Callable[[str], Sequence[str] | None]
#: Known class name -> ``(name, defines _get_state)`` of each class of its MRO up to BaseModel.
Lineage = Callable[[str], Sequence[tuple[str, bool]]]


class ModelFileError(ValueError):
    """A model file that cannot be loaded: one line that begins with the file."""


class _Bad(Exception):
    """One problem of a file's contents (``where``: its place in the description)."""


# --------------------------------------------------------------------------------------------
# JSON values


@dataclass(frozen=True)
class Value:
    """A check of one JSON value; ``expected`` says what passes, for the message."""

    expected: str
    test: Callable[[Any], bool]

    def check(self, where: str, value: Any) -> Any:
        if not self.test(value):
            raise _Bad(f"{where}: expected {self.expected}, got {value!r}")
        return value


def _is_int(value: Any, low: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= low


def _is_scalar(value: Any) -> bool:
    return value is None or isinstance(value, (bool, int, float, str))


COUNT = Value("an int >= 1", lambda v: _is_int(v, 1))
SEED = Value("an int >= 0", lambda v: _is_int(v, 0))
TEXT = Value("a string", lambda v: isinstance(v, str))
OPTIONAL_TEXT = Value("a string or null", lambda v: v is None or isinstance(v, str))
COUNTS = Value("a non-empty list of ints >= 1", lambda v: isinstance(v, list) and bool(v)
               and all(_is_int(x, 1) for x in v))
NAMES = Value("a non-empty list of strings", lambda v: isinstance(v, list) and bool(v)
              and all(isinstance(x, str) for x in v))
OBJECT = Value("a JSON object", lambda v: isinstance(v, dict))
LIST = Value("a list", lambda v: isinstance(v, list))
PARAM = Value("a number, string, bool, null or a list of them",
              lambda v: _is_scalar(v) or (isinstance(v, list) and all(_is_scalar(x) for x in v)))
#: The ``dtype`` parameter, when a class has one: it is the dtype of the part's float arrays.
FLOAT_DTYPE = Value("'float32' or 'float64'", lambda v: v in ("float32", "float64"))


def _keys(where: str, entry: Any, required: Sequence[str], optional: Sequence[str] = ()) -> dict[str, Any]:
    """``entry`` as a dict with every ``required`` key, perhaps ``optional`` ones, no other."""
    OBJECT.check(where, entry)
    missing = [k for k in required if k not in entry]
    extra = sorted(set(entry) - set(required) - set(optional))
    if missing or extra:
        problems = ([f"missing {', '.join(map(repr, missing))}"] if missing else []) + (
            [f"unknown {', '.join(map(repr, extra))}"] if extra else [])
        raise _Bad(f"{where}: {'; '.join(problems)}")
    return entry


# --------------------------------------------------------------------------------------------
# arrays


class _Archive:
    """The arrays of one file, the schemas of its format version, and which arrays a part claimed."""

    def __init__(self, arrays: Mapping[str, np.ndarray], schemas: Mapping[str, "Part"], param_names: ParamNames,
                 lineage: Lineage):
        self.arrays = arrays
        self.schemas = schemas
        self.param_names = param_names
        self.lineage = lineage
        self.claimed: set[str] = set()

    def schema(self, cls: str) -> "Part | None":
        """The schema of the state of the known class ``cls`` (None: it has none)."""
        for name, defines_state in self.lineage(cls):
            if name in self.schemas:
                return self.schemas[name]
            if defines_state:
                return attributes_schema if name == "BaseModel" else None
        return None

    def _claim(self, where: str, name: str) -> np.ndarray:
        """The array ``name``, marked as read; _Bad when the file lacks it."""
        if name not in self.arrays:
            raise _Bad(f"{where}: array {name!r} is missing")
        self.claimed.add(name)
        return self.arrays[name]

    def array(self, where: str, name: str, dtype: str, shape: tuple[int, ...]) -> np.ndarray:
        """The array ``name``, claimed; _Bad unless it has ``dtype`` ("labels": sorted unique
        ints, bools or strings, the classes a readout predicts) and ``shape``."""
        arr = self._claim(where, name)
        if dtype == "labels":
            ok = arr.dtype.kind in "biuU" and arr.ndim == 1 and bool(np.all(arr[1:] > arr[:-1]))
            wanted = "sorted distinct labels (ints, bools or strings)"
        else:
            ok = arr.dtype == np.dtype(dtype)
            wanted = dtype
        if not ok or arr.shape != shape:
            raise _Bad(f"{where}: array {name!r} is {arr.dtype} {arr.shape}, expected {wanted} {shape}")
        _finite(where, name, arr)
        return arr

    def any_array(self, where: str, name: str) -> np.ndarray:
        """The array ``name``, claimed; _Bad unless it holds numbers or strings."""
        arr = self._claim(where, name)
        if arr.dtype.kind not in "biufU":
            raise _Bad(f"{where}: array {name!r} is {arr.dtype}, expected numbers or strings")
        _finite(where, name, arr)
        return arr


def _finite(where: str, name: str, arr: np.ndarray) -> None:
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        raise _Bad(f"{where}: array {name!r} holds {np.count_nonzero(~np.isfinite(arr))} NaN or infinite values")


def _params(archive: _Archive, where: str, cls: str, params: Any) -> dict[str, Any]:
    """``params`` of class ``cls``: exactly its constructor parameters, as plain JSON values."""
    names = archive.param_names(cls)
    if names is None:
        raise _Bad(f"{where}: unknown model class {cls!r}")
    _keys(where, params, names)
    for key, value in params.items():
        PARAM.check(f"{where}.{key}", value)
    if "dtype" in params:
        FLOAT_DTYPE.check(f"{where}.dtype", params["dtype"])
    return params


# --------------------------------------------------------------------------------------------
# parts

#: ``(archive, where, params, state, prefix) -> (input features, output features)``.
Part = Callable[[_Archive, str, dict[str, Any], Any, str], tuple[int, int]]


@dataclass(frozen=True)
class Leaf:
    """A part with no part inside: its ``state`` keys and their values, and its ``arrays``,
    each ``name: (dtype, *dimensions)``. A dimension is a state key, a parameter (an int >= 1),
    or a free name taking the size of its first use; dtype ``"model"`` is the part's ``dtype``
    parameter. ``width``: the dimensions of its input and output features."""

    state: Mapping[str, Value]
    arrays: Mapping[str, tuple[str, ...]]
    width: tuple[str, str]

    def __call__(self, archive: _Archive, where: str, params: dict[str, Any], state: Any, prefix: str) -> tuple[int, int]:
        _keys(where, state, list(self.state))
        for key, value in self.state.items():
            value.check(f"{where}.{key}", state[key])
        dims: dict[str, int] = {}

        def size(name: str, length: int | None) -> int:
            if name not in dims:
                if name in state:
                    dims[name] = state[name]
                elif name in params:
                    dims[name] = COUNT.check(f"{where}.params.{name}", params[name])
                else:  # a free dimension
                    dims[name] = length
            return dims[name]

        for name, (dtype, *axes) in self.arrays.items():
            key = prefix + name
            given = archive.arrays.get(key)
            lengths = given.shape if given is not None and given.ndim == len(axes) else (None,) * len(axes)
            shape = tuple(size(axis, n) for axis, n in zip(axes, lengths))
            archive.array(where, key, params["dtype"] if dtype == "model" else dtype, shape)
        return size(self.width[0], None), size(self.width[1], None)


STANDARDIZER = Leaf(
    state={"n_features_in": COUNT},
    arrays={"mean": ("float64", "n_features_in"), "scale": ("float64", "n_features_in"),
            "constant": ("bool", "n_features_in")},
    width=("n_features_in", "n_features_in"),
)
AUTOENCODER = Leaf(
    state={"seed": SEED, "solver": TEXT, "n_features_in": COUNT, "solve_path": TEXT, "solve_fallback": OPTIONAL_TEXT},
    arrays={"W": ("model", "n_features_in", "n_hidden"), "b": ("model", "n_hidden")},
    width=("n_features_in", "n_hidden"),
)
READOUT = Leaf(
    state={"n_features_in": COUNT},
    arrays={"coef": ("model", "n_features_in", "n_classes"), "classes": ("labels", "n_classes")},
    width=("n_features_in", "n_classes"),
)


def _same(where: str, what: str, found: int, expected: int) -> None:
    if found != expected:
        raise _Bad(f"{where}: {what} is {found}, expected {expected}")


def _stack(archive: _Archive, where: str, params: dict[str, Any], state: Any, prefix: str) -> tuple[int, int]:
    """ELMAEStack: its layers (ELMAutoEncoder, one per ``layer_sizes``), each on the previous one's output."""
    _keys(where, state, ["seed", "n_features_in", "n_features_out", "layers"])
    SEED.check(f"{where}.seed", state["seed"])
    width = COUNT.check(f"{where}.n_features_in", state["n_features_in"])
    COUNT.check(f"{where}.n_features_out", state["n_features_out"])
    layers = LIST.check(f"{where}.layers", state["layers"])
    sizes = COUNTS.check(f"{where}.params.layer_sizes", params["layer_sizes"])
    _same(where, "the number of layers", len(layers), len(sizes))
    for i, entry in enumerate(layers):
        at = f"{where}.layers[{i}]"
        _keys(at, entry, ["params", "state"])
        layer_params = _params(archive, f"{at}.params", "ELMAutoEncoder", entry["params"])
        _same(at, "n_hidden", layer_params["n_hidden"], sizes[i])
        n_in, width = AUTOENCODER(archive, f"{at}.state", layer_params, entry["state"], f"{prefix}layer{i}.")
        _same(at, "its input width", n_in, state["n_features_in"] if i == 0 else sizes[i - 1])
    _same(where, "n_features_out", state["n_features_out"], width)
    return state["n_features_in"], width


def _classifier(archive: _Archive, where: str, params: dict[str, Any], state: Any, prefix: str) -> tuple[int, int]:
    """ELMClassifier: optional standardizer, random input layer, readout (with its own params)."""
    _keys(where, state, ["seed", "n_features_in", "readout", "readout_params"], ["standardizer"])
    SEED.check(f"{where}.seed", state["seed"])
    n_in = COUNT.check(f"{where}.n_features_in", state["n_features_in"])
    n_hidden = COUNT.check(f"{where}.params.n_hidden", params["n_hidden"])
    archive.array(where, f"{prefix}input_weights", params["dtype"], (n_in, n_hidden))
    archive.array(where, f"{prefix}bias", params["dtype"], (n_hidden,))
    if "standardizer" in state:
        width = STANDARDIZER(archive, f"{where}.standardizer", {}, state["standardizer"], f"{prefix}standardizer.")
        _same(f"{where}.standardizer", "its input width", width[0], n_in)
    readout_params = _params(archive, f"{where}.readout_params", "RidgeReadout", state["readout_params"])
    n_code, n_out = READOUT(archive, f"{where}.readout", readout_params, state["readout"], f"{prefix}readout.")
    _same(f"{where}.readout", "its input width", n_code, n_hidden)
    return n_in, n_out


def _part(archive: _Archive, where: str, entry: Any, prefix: str, classes: Sequence[str] | None) -> tuple[int, int]:
    """A nested ``{"class", "params", "state"}`` part of one of ``classes`` (None: of any model
    class)."""
    _keys(where, entry, ["class", "params", "state"])
    cls = TEXT.check(f"{where}.class", entry["class"])
    if classes is not None and cls not in classes:
        raise _Bad(f"{where}.class: expected {' or '.join(map(repr, classes))}, got {cls!r}")
    params = _params(archive, f"{where}.params", cls, entry["params"])
    return _schema(archive, where, cls)(archive, f"{where}.state", params, entry["state"], prefix)


def _schema(archive: _Archive, where: str, cls: str) -> Part:
    schema = archive.schema(cls)
    if schema is None:
        raise _Bad(f"{where}.class: no schema for {cls!r} (it writes a state of its own: give it one in "
                   "mmdelm.models._format.SCHEMAS, or let it inherit BaseModel's)")
    return schema


#: What may name a saved fitted attribute: public, ending in "_" (set on the model when loaded).
ATTRIBUTE = Value("a public attribute name ending in '_'",
                  lambda v: isinstance(v, str) and v.isidentifier() and not v.startswith("_") and v.endswith("_"))
ATTRIBUTES = Value("a list of public attribute names ending in '_'",
                   lambda v: isinstance(v, list) and all(ATTRIBUTE.test(x) for x in v))


def attributes_schema(archive: _Archive, where: str, params: dict[str, Any], state: Any, prefix: str) -> tuple[int, int]:
    """A class that inherits ``BaseModel``'s ``_get_state`` (a user's model): its fitted
    attributes, ``attributes`` (name -> JSON value), ``arrays`` (names, each an array under the
    prefix) and ``models`` (name -> a nested part, its arrays under ``<prefix><name>.``), every name
    once. Its widths are not known (0, 0): no schema chains it to another part."""
    _keys(where, state, ["attributes", "arrays", "models"])
    attributes = OBJECT.check(f"{where}.attributes", state["attributes"])
    arrays = ATTRIBUTES.check(f"{where}.arrays", state["arrays"])
    models = OBJECT.check(f"{where}.models", state["models"])
    names = [*attributes, *arrays, *models]
    for name in names:
        ATTRIBUTE.check(f"{where}: attribute {name!r}", name)
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise _Bad(f"{where}: attributes {twice} are saved more than once")
    for name, value in attributes.items():
        PARAM.check(f"{where}.attributes.{name}", value)
    for name in arrays:
        archive.any_array(where, prefix + name)
    for name, entry in models.items():
        _part(archive, f"{where}.models.{name}", entry, f"{prefix}{name}.", None)
    return 0, 0


def _deep(archive: _Archive, where: str, params: dict[str, Any], state: Any, prefix: str) -> tuple[int, int]:
    """DeepELM, ShallowFusionELM, MMDELM: pieces (inputs side by side -> optional standardizer ->
    optional stack), each reading model inputs or earlier pieces, then the readout on the last."""
    _keys(where, state, ["seed", "n_features_in", "n_features_code", "pieces", "readout"])
    SEED.check(f"{where}.seed", state["seed"])
    inputs = COUNTS.check(f"{where}.n_features_in", state["n_features_in"])
    COUNT.check(f"{where}.n_features_code", state["n_features_code"])
    pieces = LIST.check(f"{where}.pieces", state["pieces"])
    if not pieces:
        raise _Bad(f"{where}.pieces: expected at least one piece")
    widths = {f"input{j}": n for j, n in enumerate(inputs)}  # (deep.input_name)
    for i, entry in enumerate(pieces):
        at = f"{where}.pieces[{i}]"
        standardizer, stack = f"piece{i}.standardizer", f"piece{i}.stack"
        _keys(at, entry, ["name", "inputs", standardizer, stack])
        name = TEXT.check(f"{at}.name", entry["name"])
        sources = NAMES.check(f"{at}.inputs", entry["inputs"])
        unknown = [s for s in sources if s not in widths]
        if unknown or name in widths:
            raise _Bad(f"{at}: reads {unknown} that no earlier step makes" if unknown
                       else f"{at}: name {name!r} is already taken")
        width = sum(widths[s] for s in sources)
        for key, classes in ((standardizer, ("Standardizer",)), (stack, ("ELMAEStack",))):
            if entry[key] is not None:
                n_in, width_out = _part(archive, f"{at}.{key}", entry[key], f"{prefix}{key}.", classes)
                _same(f"{at}.{key}", "its input width", n_in, width)
                width = width_out
        widths[name] = width
    _same(where, "n_features_code", state["n_features_code"], width)
    n_code, n_out = _part(archive, f"{where}.readout", state["readout"], f"{prefix}readout.", ("RidgeReadout",))
    _same(f"{where}.readout", "its input width", n_code, width)
    return sum(inputs), n_out


FORMAT_1 = "mmdelm.models/1"
#: Format version -> model class name -> the schema of its ``state``.
SCHEMAS: dict[str, dict[str, Part]] = {
    FORMAT_1: {
        "Standardizer": STANDARDIZER, "ELMAutoEncoder": AUTOENCODER, "RidgeReadout": READOUT,
        "ELMAEStack": _stack, "ELMClassifier": _classifier,
        "DeepELM": _deep, "ShallowFusionELM": _deep, "MMDELM": _deep,
    },
}


def check_file(path: Any, doc: Any, arrays: Mapping[str, np.ndarray], param_names: ParamNames,
               lineage: Lineage) -> None:
    """ModelFileError naming ``path`` unless ``doc`` (the parsed ``__meta__``) and ``arrays``
    (every other member) are a model file of a version in :data:`SCHEMAS`."""
    found = doc.get("format") if isinstance(doc, dict) else None
    if found not in SCHEMAS:
        raise ModelFileError(f"{path}: unsupported format {found!r} (expected {' or '.join(map(repr, SCHEMAS))})")
    archive = _Archive(arrays, SCHEMAS[found], param_names, lineage)
    try:
        _keys("description", doc, ["format", "class", "params", "state"], ["metadata"])
        cls = TEXT.check("class", doc["class"])
        if "metadata" in doc:
            OBJECT.check("metadata", doc["metadata"])
        params = _params(archive, "params", cls, doc["params"])
        _schema(archive, "description", cls)(archive, "state", params, doc["state"], "")
        junk = sorted(set(arrays) - archive.claimed)
        if junk:
            raise _Bad(f"members {junk} belong to no part of the {cls}")
    except _Bad as exc:
        raise ModelFileError(f"{path}: malformed {found} model file: {exc}") from None
