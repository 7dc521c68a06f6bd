"""Input checks shared by the modules: turn bad user input into ParameterError.

Private module: the public API raises :class:`~symquad.errors.ParameterError` with the
parameter's name, the value given and what is allowed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import ParameterError

__all__ = ["as_vector", "as_matrix", "as_float", "as_positive", "as_choice"]


def as_vector(name: str, value: Any, size: int, unit: str = "") -> np.ndarray:
    """``value`` as a finite float array of shape ``(size,)``."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be {size} real numbers{_u(unit)}, got {value!r}") from None
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.ravel()
    if arr.shape != (size,):
        raise ParameterError(f"{name} must have {size} entries{_u(unit)}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite{_u(unit)}, got {arr.tolist()}")
    return arr


def as_matrix(name: str, value: Any, cols: int, unit: str = "") -> np.ndarray:
    """``value`` as a finite float array of shape ``(rows, cols)``; a 1-D value is one row."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be an array of real numbers{_u(unit)}, got {value!r}") from None
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != cols:
        raise ParameterError(f"{name} must have shape (N, {cols}){_u(unit)}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite{_u(unit)}")
    return arr


def as_float(name: str, value: Any, unit: str = "") -> float:
    """``value`` as a finite float."""
    if isinstance(value, bool):
        raise ParameterError(f"{name} must be a real number{_u(unit)}, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a real number{_u(unit)}, got {value!r}") from None
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be finite{_u(unit)}, got {v!r}")
    return v


def as_positive(name: str, value: Any, unit: str = "") -> float:
    """``value`` as a finite float > 0."""
    v = as_float(name, value, unit)
    if v <= 0.0:
        raise ParameterError(f"{name} must be > 0{_u(unit)}, got {v!r}")
    return v


def as_choice(name: str, value: Any, allowed: tuple[str, ...] | list[str]) -> str:
    """``value`` if it is one of ``allowed``."""
    if value not in allowed:
        raise ParameterError(f"{name} must be one of {', '.join(map(str, allowed))}; got {value!r}")
    return value


def _u(unit: str) -> str:
    return f" [{unit}]" if unit else ""
