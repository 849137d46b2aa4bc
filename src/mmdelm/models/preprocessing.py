"""Per-feature standardisation fitted on training data only."""

from __future__ import annotations

from typing import Any

import numpy as np

from . import scratch
from ._base import BaseModel, check_array

__all__ = ["Standardizer"]


class Standardizer(BaseModel):
    """``z = (x - mean) / std`` per feature, statistics from ``fit`` data only (no test leak).

    Parameters
    ----------
    with_mean, with_std : bool
        Centre / scale (both on by default).
    dtype : "float32" or "float64"
        Dtype of the output of :meth:`transform`.

    Statistics are computed in float64. A feature whose training standard deviation is zero, or
    at most ``1e-12 |mean|`` (a constant column up to float rounding), gets ``scale_ = 1``: it is
    centred to exactly 0 and stays 0 for test data equal to the training constant.
    """

    def __init__(self, with_mean: bool = True, with_std: bool = True, dtype: Any = "float32"):
        self.with_mean = with_mean
        self.with_std = with_std
        self.dtype = dtype

    def fit(self, X: Any, y: Any = None) -> "Standardizer":
        self._fit_checked(self._checked_input(X))
        return self

    @staticmethod
    def _checked_input(X: Any) -> np.ndarray:
        """``X`` validated, as float32 if it is float32 and float64 otherwise (statistics)."""
        kind = np.dtype(np.float32) if getattr(X, "dtype", None) == np.float32 else np.dtype(np.float64)
        return check_array(X, kind)

    def _fit_checked(self, A: np.ndarray) -> None:
        dtype = self._dtype()
        mean = A.mean(axis=0, dtype=np.float64)
        if self.with_std:
            var = np.zeros_like(mean)
            # two-pass variance in float64, by row blocks to bound the temporary
            step = max(1, 2_000_000 // A.shape[1])
            for i in range(0, A.shape[0], step):
                D = A[i : i + step].astype(np.float64) - mean
                var += np.einsum("ij,ij->j", D, D)
            std = np.sqrt(var / A.shape[0])
            constant = std <= 1e-12 * np.abs(mean)
            scale = np.where(constant, 1.0, std)
        else:
            constant = np.zeros(A.shape[1], dtype=bool)
            scale = np.ones(A.shape[1])
        self.mean_ = mean if self.with_mean else np.zeros_like(mean)
        self.scale_ = scale
        self.constant_ = constant
        self.n_features_in_ = A.shape[1]
        # the working-dtype copies used by transform
        self._shift = self.mean_.astype(dtype)
        self._mult = (1.0 / self.scale_).astype(dtype)

    def _apply(self, Z: np.ndarray) -> np.ndarray:
        if self.with_mean:
            Z -= self._shift
        if self.with_std:
            Z *= self._mult
        return Z

    def transform(self, X: Any) -> np.ndarray:
        """Standardised copy of ``X`` in the model dtype (C-contiguous)."""
        self._check_fitted()
        Z = check_array(X, self._dtype(), n_features=self.n_features_in_)
        if Z is X or (isinstance(X, np.ndarray) and np.shares_memory(Z, X)):
            Z = Z.copy()
        return self._apply(Z)

    def fit_transform(self, X: Any, y: Any = None) -> np.ndarray:
        """``fit(X).transform(X)`` bit for bit, validating ``X`` once."""
        A = self._checked_input(X)
        self._fit_checked(A)
        if A.dtype == self._dtype() or getattr(X, "dtype", None) in (np.float16, np.float32, np.float64):
            Z = scratch.take(A.shape, self._dtype())
            np.copyto(Z, A, casting="unsafe")  # the cast transform() makes (as astype)
        else:  # (e.g. int64 -> float32 directly, exactly as transform() casts)
            Z = check_array(X, self._dtype()).copy()
        return self._apply(Z)

    def _get_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        return {"n_features_in": int(self.n_features_in_)}, {
            "mean": self.mean_,
            "scale": self.scale_,
            "constant": self.constant_,
        }

    def _set_state(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        dtype = self._dtype()
        self.mean_ = np.asarray(arrays["mean"], dtype=np.float64)
        self.scale_ = np.asarray(arrays["scale"], dtype=np.float64)
        self.constant_ = np.asarray(arrays["constant"], dtype=bool)
        self.n_features_in_ = int(meta["n_features_in"])
        self._shift = self.mean_.astype(dtype)
        self._mult = (1.0 / self.scale_).astype(dtype)
