"""What the ridge and polar kernels share: the dtype rule, how a solve is reported
(:class:`SolveInfo`) and how it fails (:class:`NumericalWarning`, :func:`require_finite`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["NumericalWarning", "SolveInfo", "float_dtype", "require_finite"]


class NumericalWarning(RuntimeWarning):
    """A factorisation failed or was too ill-conditioned and a slower robust path was used."""


@dataclass
class SolveInfo:
    """How a least-squares / polar problem was solved (for logs and tests)."""

    path: str  # "primal", "dual", "pinv", "newton", "svd", ...
    fallback: str | None = None  # set when a robust fallback replaced the fast path
    rcond: float | None = None  # ridge: 1 / (1 + lam ||H||_2^2), a bound on 1/cond of the system
    iterations: int = 0  # polar: Newton + Newton-Schulz steps
    extra: dict[str, Any] = field(default_factory=dict)


def float_dtype(dtype: Any) -> np.dtype:
    """Normalise ``dtype`` to float32 or float64; anything else is a ``ValueError``."""
    try:
        dt = np.dtype(dtype)
    except TypeError as exc:
        raise ValueError(f"dtype must be float32 or float64, got {dtype!r}") from exc
    if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"dtype must be float32 or float64, got {dtype!r}")
    return dt



def require_finite(X: np.ndarray, what: str) -> None:
    """:class:`numpy.linalg.LinAlgError` naming ``what`` unless ``X`` is finite (the last check
    after a robust fallback)."""
    if not np.isfinite(X).all():
        raise np.linalg.LinAlgError(f"{what} is not finite even after the robust fallback")

