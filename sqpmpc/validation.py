"""Checks at the package's boundaries; each failure names what was expected and how to fix it."""

from __future__ import annotations

import numbers

import numpy as np

from .errors import DimensionError, InvalidParameterError, NonFiniteError


def as_array(value, name: str, shape: tuple[int | None, ...], *, finite: bool = True) -> np.ndarray:
    """``value`` as a float64 array of ``shape`` (``None`` matches any length)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"{name} must be numeric with shape {_fmt(shape)}, got {value!r}") from exc
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        raise DimensionError(f"{name} must have shape {_fmt(shape)}, got {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"{name} must be finite, got NaN or inf in {arr!r}")
    return arr


def positive_int(value, name: str, minimum: int = 1) -> int:
    """An integer at least ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise InvalidParameterError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def positive_float(value, name: str, *, allow_zero: bool = False) -> float:
    """A finite float > 0 (or >= 0)."""
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and np.isfinite(value)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InvalidParameterError(f"{name} must be a finite number {bound}, got {value!r}")
    return float(value)


def weight_matrix(value, name: str, n: int, *, definite: bool = False) -> np.ndarray:
    """A symmetric positive (semi)definite ``n x n`` weight, given full or as its diagonal."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.ndim == 1:
        arr = as_array(arr, name, (n,))
        arr = np.diag(arr)
    arr = as_array(arr, name, (n, n))
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(arr).max())):
        raise InvalidParameterError(f"{name} must be symmetric, got {arr!r}")
    low = float(np.linalg.eigvalsh(arr).min())
    scale = max(1.0, float(np.abs(arr).max()))
    if (definite and low <= 0) or low < -1e-12 * scale:
        kind = "positive definite" if definite else "positive semidefinite"
        raise InvalidParameterError(
            f"{name} must be {kind}; its smallest eigenvalue is {low:.3g}"
        )
    return arr


def _fmt(shape) -> str:
    return "(" + ", ".join("n" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
