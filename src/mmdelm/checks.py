"""Value checks shared by the estimators (``fit`` validates with them) and the config check
(:mod:`mmdelm.config`), so that a rule is written once, and :func:`one_line`, the form of every
user error's message. No project imports: every stage loads
this through the config check, and its code deps stay the few files it imports."""

from __future__ import annotations

from typing import Any

import numpy as np


def check_int(value: Any, what: str, minimum: int) -> int:
    """``value`` as an int >= ``minimum``; ValueError for anything else (bools and 2.5 included)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{what} must be an int >= {minimum}, got {value!r}")
    return int(value)


def check_real(value: Any, what: str, low: float, high: float) -> float:
    """``value`` as a float in [``low``, ``high``]; ValueError for anything else (bools included)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not low <= value <= high:
        raise ValueError(f"{what} must be a number in [{low:g}, {high:g}], got {value!r}")
    return float(value)


def check_keys(config: Any, known: Any, what: str) -> None:
    """ValueError naming the keys of the mapping ``config`` that are not ``known`` (a typo in a
    config node must not be ignored)."""
    unknown = sorted(set(config) - set(known))
    if unknown:
        raise ValueError(f"{what}: unknown keys {unknown}; expected some of {sorted(known)}")


def check_lam(lam: Any, what: str = "lam") -> float | None:
    """A ridge lambda: a positive number, None for inf (the pseudo-inverse of eq. 6)."""
    if lam is None:
        return None
    try:
        v = float(lam)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what} must be a positive number, inf or None, got {lam!r}") from exc
    if np.isnan(v) or v <= 0:
        raise ValueError(f"{what} must be a positive number, inf or None, got {lam!r}")
    return None if np.isposinf(v) else v


def check_choice(value: Any, choices: tuple[str, ...], what: str) -> str:
    """``value`` if it is one of ``choices``; ValueError naming ``what`` otherwise."""
    if value not in choices:
        raise ValueError(f"{what} must be one of {choices}, got {value!r}")
    return value


def one_line(message: Any) -> str:
    """``message`` (an exception or text) on one line: every run of whitespace one space, so an
    error that a library wrapped still prints as the one line a user error must be."""
    return " ".join(str(message).split())
