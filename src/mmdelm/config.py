"""What every config key the stages read may hold, in one table, checked once when a stage starts.

A wrong value would otherwise be cut silently (``common.n_hidden=2.5`` -> 2) or fail deep inside
the first fold with a traceback (``models.mm_delm.lam=0``). :func:`check_config` checks the composed
config against :data:`RULES` before any stage does work and raises :class:`ConfigError`, one
line: ``config: common.n_hidden = 2.5: expected an integer >= 1``. The rules are the library's
own: the estimators' checks (:mod:`mmdelm.checks`), and the choice lists defined here and used
by the modules that act on them (``ON_PROBLEM``, ``DEPTH_SOURCES``, ``SPLIT_KINDS``,
``LAM_SCOPES``, ``INTEGER_KEYS``).

Every stage imports this module, so it imports nothing heavy (no model, evaluation or detection
code): those files would otherwise become code deps of every stage in dvc.yaml (rerunning
download after a model change) and enter the sweep's row fingerprint. Hence not in the table:
the models' own nodes beyond the parameters of :data:`MODEL_PARAMETERS` (``_target_``,
``inputs``, a user's parameters, and model names such as ``sweep.model``: the stages that build
models refuse a bad one in one line, :mod:`stages._models`), the ``detect`` group and
``data.synthetic`` (:class:`~mmdelm.detection.DetectionSettings` and
:class:`~mmdelm.synthetic.SyntheticConfig` refuse a bad value before their stages do work).
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import MissingMandatoryValue, OmegaConfBaseException

from mmdelm.checks import check_int, check_lam, one_line
from mmdelm.legend import legends

#: What to do with an image without the requested depth file, and with an invalid rectangle:
#: ``skip`` (warn, leave it out, count it in the summary) or ``error`` (raise).
ON_PROBLEM = ("skip", "error")
#: Where :func:`mmdelm.data.cornell.load_sample` takes depth from (``patches.depth_source``).
DEPTH_SOURCES = ("auto", "tiff", "pcd")
#: The cross-validation splits (``evaluate.splits``; the keys of the splits artifact).
SPLIT_KINDS = ("image", "object")
#: Which lambdas a sweep point sets: every layer's (Algorithm 1's lambda_h) or the readout's only.
LAM_SCOPES = ("all", "classifier")
#: The integer model parameters and their least values: the estimators' bounds (a layer needs a
#: node; a network may have no ELM-AE layer; seeds are non-negative).
INTEGER_KEYS = {"n_hidden": 1, "n_layers": 0, "k1": 0, "k2": 0, "random_state": 0}
#: The model precisions (those :func:`mmdelm.models.linalg.common.float_dtype` accepts by name).
FLOAT_DTYPES = ("float32", "float64")

#: Exit status of a stage refused for its config (as for a bad input of ``mmdelm predict``).
EXIT_CONFIG = 2


class ConfigError(ValueError):
    """A config value the pipeline cannot use; the message is one line beginning ``config: <key>``."""


@dataclass(frozen=True)
class Rule:
    """What a key may hold: ``expected`` says it in words, ``accepts`` decides."""

    expected: str
    accepts: Callable[[Any], bool]


def _passes(check: Callable[[Any], object]) -> Callable[[Any], bool]:
    """``check`` (a validator raising ValueError or TypeError) as a predicate."""
    def accepts(value: Any) -> bool:
        try:
            check(value)
        except (TypeError, ValueError):
            return False
        return True

    return accepts


def _real(value: Any) -> bool:
    """A finite int or float, not a bool (YAML's ``true`` is not a number here)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def integer(minimum: int) -> Rule:
    """An int (not a bool, not 2.5) >= ``minimum``: the models' own check."""
    return Rule(f"an integer >= {minimum}", _passes(lambda v: check_int(v, "", minimum)))


def one_of(choices: Sequence[str]) -> Rule:
    return Rule(f"one of {', '.join(choices)}", lambda v: isinstance(v, str) and v in choices)


def list_of(rule: Rule) -> Rule:
    """A non-empty list whose every item passes ``rule``."""
    return Rule(f"a non-empty list, each {rule.expected}",
                lambda v: isinstance(v, list) and bool(v) and all(rule.accepts(x) for x in v))


POSITIVE = Rule("a number > 0", lambda v: _real(v) and v > 0)
FRACTION = Rule("a number in (0, 1]", lambda v: _real(v) and 0 < v <= 1)
#: A model's lambda: the estimators' rule (null or inf: the pseudo-inverse of eq. 6); no strings.
LAMBDA = Rule("a number > 0, inf or null",
              lambda v: not isinstance(v, (bool, str)) and _passes(check_lam)(v))
#: A lambda of a sweep grid: a number to put in its table.
GRID_LAMBDA = Rule("a number > 0 or inf", lambda v: v is not None and LAMBDA.accepts(v))
N_HIDDEN = integer(INTEGER_KEYS["n_hidden"])

#: The rule of a model parameter of this name, wherever a ``models.<name>`` node has it (the
#: parameters of the library's models; a user's model checks its own others in ``fit``).
MODEL_PARAMETERS: dict[str, Rule] = {
    **{key: integer(minimum) for key, minimum in INTEGER_KEYS.items()},
    "n_hidden": Rule("an integer >= 1, or a list of them",
                     lambda v: N_HIDDEN.accepts(v) or (isinstance(v, list) and bool(v) and all(map(N_HIDDEN.accepts, v)))),
    "lam": LAMBDA,
    "lam_ae": LAMBDA,
    "dtype": one_of(FLOAT_DTYPES),
}

#: Every checked key (dotted, as on the command line) and its rule.
RULES: dict[str, Rule] = {
    "patches.size": integer(1),
    "patches.depth_source": one_of(DEPTH_SOURCES),
    "patches.on_missing_depth": one_of(ON_PROBLEM),
    "patches.on_invalid_rectangle": one_of(ON_PROBLEM),
    "patches.depth_outlier_sigma": POSITIVE,
    "patches.depth_std_floor": POSITIVE,
    "splits.n_folds": integer(2),
    "splits.seed": integer(0),
    "contact_sheet.n_synthetic": integer(0),
    "contact_sheet.real_ids": list_of(integer(0)),
    **{f"common.{key}": integer(INTEGER_KEYS[key]) for key in ("n_hidden", "n_layers", "random_state")},
    "common.lam": LAMBDA,
    "common.lam_ae": LAMBDA,
    "common.dtype": one_of(FLOAT_DTYPES),
    "evaluate.splits": list_of(one_of(SPLIT_KINDS)),
    "sweep.n_hidden": list_of(N_HIDDEN),
    "sweep.lam": list_of(GRID_LAMBDA),
    "sweep.lam_scope": one_of(LAM_SCOPES),
    "sweep.split": one_of(SPLIT_KINDS),
    "sweep.fixed_lam": GRID_LAMBDA,
    "sweep.fixed_n_hidden": N_HIDDEN,
    "regime.n_hidden": N_HIDDEN,
    "regime.lam": list_of(GRID_LAMBDA),
    "regime.fraction": FRACTION,
    "regime.seed": integer(0),
    "scorer.prune_n_hidden": N_HIDDEN,
    "scorer.prefilter_n_hidden": N_HIDDEN,
    "scorer.prune_weight": Rule("a number in [0, 1)", lambda v: _real(v) and 0 <= v < 1),
    "report.n_verdict_images": integer(1),
    "report.n_detection_images": integer(1),
    "report.predict_real_ids": list_of(integer(0)),
    "report.predict_top_k": integer(1),
}

_LOCAL_PATH = ("config: data.path is not set: data=local needs the path of an archive or a folder "
               "(data.path=..., or dvc exp run -S data.path=...)")


def _shown(value: Any) -> str:
    """A value as the command line writes it: strings bare, the rest as YAML/JSON scalars and lists."""
    return value if isinstance(value, str) else json.dumps(value)


def _lookup(config: Mapping[str, Any], key: str) -> Any:
    """The value at dotted ``key``; ConfigError when the config has no such key."""
    node: Any = config
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise ConfigError(f"config: {key} is missing")
        node = node[part]
    return node


def check_config(cfg: DictConfig) -> None:
    """Check the whole composed config; ConfigError (one line) at the first value refused.

    Every ``???`` must be set (``data.path`` for ``data=local``), every interpolation resolve,
    and every key of :data:`RULES` pass its rule.
    """
    try:
        config = OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
    except MissingMandatoryValue as exc:
        if exc.full_key == "data.path":
            raise ConfigError(_LOCAL_PATH) from None
        raise ConfigError(f"config: {exc.full_key} is not set") from None
    except OmegaConfBaseException as exc:
        raise ConfigError(f"config: {exc.full_key}: {one_line(exc.msg)}") from None
    checked = dict(RULES)
    models = _lookup(config, "models")  # type: ignore[arg-type]
    if not isinstance(models, Mapping) or not models:
        raise ConfigError("config: models: expected at least one model (conf/models/<name>.yaml)")
    for name, node in models.items():
        if isinstance(node, Mapping):
            checked.update({f"models.{name}.{key}": MODEL_PARAMETERS[key] for key in node if key in MODEL_PARAMETERS})
    for key, rule in checked.items():
        value = _lookup(config, key)  # type: ignore[arg-type]
        if not rule.accepts(value):
            raise ConfigError(f"config: {key} = {_shown(value)}: expected {rule.expected}")
    try:
        legends(_lookup(config, "legend"))  # type: ignore[arg-type]
    except ValueError as exc:
        raise ConfigError(f"config: {exc}") from None
    path = _lookup(config, "data.path")  # type: ignore[arg-type]
    if _lookup(config, "data.source") == "local" and not (isinstance(path, str) and path):  # type: ignore[arg-type]
        raise ConfigError(_LOCAL_PATH)


def exit_on_config_error(cfg: DictConfig) -> None:
    """:func:`check_config` for a stage's entry point: a refused config prints its one line on
    stderr and exits with :data:`EXIT_CONFIG`, before the stage does any work (no traceback)."""
    try:
        check_config(cfg)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        raise SystemExit(EXIT_CONFIG) from None
