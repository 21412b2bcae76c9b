"""Small validators shared by every public entry point.

Each raises a :class:`~tddob.errors.ConfigError` (or :class:`ShapeError`) whose one-line
message names the parameter, what was expected and what arrived.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tddob.errors import ConfigError, ShapeError

__all__ = [
    "positive_scalar",
    "nonnegative_scalar",
    "positive_int",
    "finite_array",
    "joint_vector",
    "spd_matrix",
    "psd_inertia",
    "choice",
]


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def positive_scalar(name: str, value: Any) -> float:
    """A finite real number > 0."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a positive number, got {_short(value)}") from None
    if not math.isfinite(x) or x <= 0.0:
        raise ConfigError(f"{name}: expected a finite number > 0, got {x!r}")
    return x


def nonnegative_scalar(name: str, value: Any) -> float:
    """A finite real number >= 0."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a number >= 0, got {_short(value)}") from None
    if not math.isfinite(x) or x < 0.0:
        raise ConfigError(f"{name}: expected a finite number >= 0, got {x!r}")
    return x


def positive_int(name: str, value: Any) -> int:
    """An integer >= 1 (bools refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(f"{name}: expected an integer >= 1, got {_short(value)}")
    if value < 1:
        raise ConfigError(f"{name}: expected an integer >= 1, got {int(value)}")
    return int(value)


def finite_array(name: str, value: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """A float64 array with only finite entries (and the given shape, if any)."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected an array of numbers, got {_short(value)}") from None
    if shape is not None and arr.shape != shape:
        raise ShapeError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name}: expected finite values, got {_short(arr.tolist())}")
    return arr


def joint_vector(name: str, value: Any, nv: int, *, minimum: float | None = None,
                 strict: bool = False) -> np.ndarray:
    """Broadcast a scalar or a length-``nv`` sequence to a float64 (nv,) vector.

    Args:
        minimum: lower bound (inclusive, or exclusive when ``strict``); None for none.
    """
    arr = finite_array(name, value)
    if arr.ndim == 0:
        arr = np.full(nv, float(arr))
    elif arr.shape != (nv,):
        raise ShapeError(f"{name}: expected a scalar or shape ({nv},), got shape {arr.shape}")
    if minimum is not None:
        bad = arr <= minimum if strict else arr < minimum
        if np.any(bad):
            op = ">" if strict else ">="
            raise ConfigError(f"{name}: expected every entry {op} {minimum}, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def spd_matrix(name: str, value: Any, n: int, *, rtol: float = 1e-9) -> np.ndarray:
    """An (n, n) finite, symmetric, positive-definite matrix (returned exactly symmetrised)."""
    arr = finite_array(name, value)
    if arr.shape != (n, n):
        raise ShapeError(f"{name}: expected shape ({n}, {n}), got {arr.shape}")
    scale = max(float(np.max(np.abs(arr))), 1e-300)
    asym = float(np.max(np.abs(arr - arr.T)))
    if asym > rtol * scale:
        raise ConfigError(f"{name}: expected a symmetric matrix, got max |M - M^T| = {asym:.3g}")
    sym = 0.5 * (arr + arr.T)
    try:
        np.linalg.cholesky(sym)
    except np.linalg.LinAlgError:
        eig = float(np.min(np.linalg.eigvalsh(sym)))
        raise ConfigError(
            f"{name}: expected a positive-definite matrix, got smallest eigenvalue {eig:.3g}"
        ) from None
    sym.setflags(write=False)
    return sym


def psd_inertia(name: str, value: Any) -> np.ndarray:
    """A finite (3, 3) positive semi-definite rotational inertia [kg m^2]."""
    I = finite_array(name, value, (3, 3))
    if np.min(np.linalg.eigvalsh(0.5 * (I + I.T))) < -1e-12:
        raise ConfigError(f"{name}: expected a positive semi-definite (3, 3), got {I.tolist()}")
    return I


def choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """One of a fixed set of strings."""
    if value not in choices:
        raise ConfigError(f"{name}: expected one of {', '.join(choices)}; got {_short(value)}")
    return str(value)
