"""Small validators shared by every public entry point.

Each raises a :class:`~tddob.errors.ConfigError` (or :class:`ShapeError`) whose one-line
message names the parameter, what was expected and what arrived.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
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
    "joint_count",
    "bounded_int",
    "sampling_time",
    "step_count",
    "MAX_NV",
    "MIN_T",
    "MAX_STEPS",
    "MAX_LOG_BYTES",
]

#: the most joints anything accepts (``urdf_check.MAX_DOF`` is the same number)
MAX_NV = 200
#: the shortest sampling time [s] (1e-7: 10 MHz); below it a discrete loop's growth rate
#: ln|z| / T is round-off divided by T (T = 1e-300 reported 1.7e292 1/s)
MIN_T = 1e-7
#: the most sampling periods one run may have (1e8: 28 h simulated at 1 ms)
MAX_STEPS = 10**8
#: the most memory a run's log may take, checked before it is allocated
MAX_LOG_BYTES = 2 * 1024**3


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
    """A float64 array with only finite entries (and the given shape, if any).

    Complex input is refused (a cast would silently drop the imaginary part).
    """
    cplx = (_has_complex(value) if isinstance(value, (list, tuple)) else
            isinstance(value, (complex, np.complexfloating, np.ndarray))
            and np.iscomplexobj(value))
    if cplx:
        raise ConfigError(f"{name}: expected real numbers, got complex values {_short(value)}")
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected an array of numbers, got {_short(value)}") from None
    if shape is not None and arr.shape != shape:
        raise ShapeError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():  # the method: np.all's wrapper is most of its cost
        raise ConfigError(f"{name}: expected finite values, got {_short(arr.tolist())}")
    return arr


def _has_complex(seq: Any, depth: int = 0) -> bool:
    """Whether a nested list/tuple holds a complex number (bounded depth)."""
    if depth > 4:
        return False
    for x in seq:
        if isinstance(x, (complex, np.complexfloating)) and not isinstance(x, bool):
            return True
        if isinstance(x, (list, tuple)) and _has_complex(x, depth + 1):
            return True
        if isinstance(x, np.ndarray) and np.iscomplexobj(x):
            return True
    return False


def bounded_int(name: str, value: Any, maximum: int) -> int:
    """An integer in [1, maximum] (a loop count: 10**20 would run forever)."""
    n = positive_int(name, value)
    if n > maximum:
        raise ConfigError(f"{name}: expected an integer in [1, {maximum}], got {n}")
    return n


def joint_count(name: str, value: Any) -> int:
    """A number of joints: an integer in [1, MAX_NV] (checked before any (nv,) allocation)."""
    nv = positive_int(name, value)
    if nv > MAX_NV:
        raise ConfigError(f"{name}: expected at most {MAX_NV} joints, got {nv}")
    return nv


def sampling_time(name: str, value: Any) -> float:
    """A sampling time T [s]: finite, >= MIN_T."""
    T = positive_scalar(name, value)
    if T < MIN_T:
        raise ConfigError(f"{name}: expected a sampling time >= {MIN_T:g} s, got {T!r}")
    return T


def step_count(T: float, duration: float, *, nv: int, log_every: int = 1, batch: int = 1,
               substeps: int = 1) -> int:
    """N = floor(duration / T), refused before allocation when the run cannot fit.

    Checks (one-line ConfigError each): T >= MIN_T, N >= 1, N * substeps <= MAX_STEPS,
    and the log (about (N / log_every + 1) rows x (12 nv + 2) float64 per arm, ``batch``
    arms) within MAX_LOG_BYTES.
    """
    T = sampling_time("T", T)
    duration = positive_scalar("duration", duration)
    ratio = duration / T
    if not math.isfinite(ratio) or ratio * substeps > MAX_STEPS + 1:
        raise ConfigError(f"duration: {duration:g} s at T = {T:g} s is {ratio:.3g} periods "
                          f"(x {substeps} substeps), over the {MAX_STEPS:.0e}-step limit")
    n = int(math.floor(ratio + 1e-9))
    if n < 1:
        raise ConfigError(f"duration: expected >= T = {T:g} s, got {duration:g} s")
    rows = n // max(int(log_every), 1) + 1
    nbytes = rows * (12 * int(nv) + 2) * 8 * max(int(batch), 1)
    if nbytes > MAX_LOG_BYTES:
        raise ConfigError(
            f"duration: the log of {rows} rows x {batch} arm(s) would take {nbytes / 1e9:.3g} GB, "
            f"over the {MAX_LOG_BYTES / 1e9:.3g} GB limit; raise log_every or shorten duration")
    return n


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
        if bad.any():
            op = ">" if strict else ">="
            raise ConfigError(f"{name}: expected every entry {op} {minimum}, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def spd_matrix(name: str, value: Any, n: int, *, rtol: float = 1e-9) -> np.ndarray:
    """An (n, n) finite, symmetric, positive-definite matrix (returned exactly symmetrised)."""
    arr = finite_array(name, value)
    if arr.shape != (n, n):
        raise ShapeError(f"{name}: expected shape ({n}, {n}), got {arr.shape}")
    scale = max(float(np.abs(arr).max()), 1e-300)
    if scale > 1e100:  # its products (M^-1 M̂, pencils, gains) would overflow
        raise ConfigError(f"{name}: expected entries below 1e100 in magnitude, got {scale:.3g}")
    asym = float(np.abs(arr - arr.T).max())
    if asym > rtol * scale:
        raise ConfigError(f"{name}: expected a symmetric matrix, got max |M - M^T| = {asym:.3g}")
    sym = 0.5 * arr + 0.5 * arr.T  # (arr + arr.T) / 2 overflows for entries near 1e308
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


def names(name: str, value: Any, what: str = "strings") -> tuple[str, ...]:
    """A sequence of names as a tuple (None: empty); a bare string is refused (it would be
    read letter by letter), and so is anything that is not all strings."""
    if value is None:
        return ()
    if isinstance(value, str) or not isinstance(value, Sequence) or \
            not all(isinstance(v, str) for v in value):
        raise ConfigError(f"{name}: expected a list of {what}, got {value!r}"[:200])
    return tuple(value)


def choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """One of a fixed set of strings."""
    if value not in choices:
        raise ConfigError(f"{name}: expected one of {', '.join(choices)}; got {_short(value)}")
    return str(value)
