"""Shared pieces of the controllers: spec validation and the affine-law core.

Every control law in this package is *affine in a stacked signal vector*: with
``z = [q_d, v_d, ..., tau_prev]`` (the signals of one sampling instant concatenated along
the last axis) the law is ``w = G z`` for a constant gain matrix ``G`` built once from
M̂, Kp, Kd, T, K. Each controller file documents its block layout and has a readable
reference function of the same law (the tests check one against the other).

Arrays: last axis = joints; ``(nv,)`` for one arm, ``(B, nv)`` for a batch. ``G`` is
``(n_out, k)`` shared by the batch or ``(B, n_out, k)`` per arm (M̂ given per arm). The
hot path (:func:`apply_gain`) writes into preallocated buffers: no allocation, no
validation.

This module imports nothing of ``tddob.model.robot`` (see ``base``: the information barrier).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.errors import ConfigError, ShapeError, SimulationError

__all__ = [
    "apply_gain",
    "gain_applier",
    "transpose_gain",
    "check_Mhat",
    "check_gains",
    "init_common",
    "check_tau_limit",
    "check_cutoff",
    "check_robot",
    "Mhat_times_diag",
    "array_to_list",
    "batch_of",
]


# ---------------------------------------------------------------------------- core
def transpose_gain(G: np.ndarray) -> np.ndarray:
    """The contiguous transpose (..., k, n_out) of G (..., n_out, k), for :func:`apply_gain`."""
    return np.ascontiguousarray(np.swapaxes(G, -1, -2))


def apply_gain(z: np.ndarray, Gt: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out = G z`` along the last axis (pure; no allocation when ``out`` is C-contiguous).

    Args:
        z: (k,) or (B, k) stacked signals.
        Gt: (k, n_out) shared gain, transposed (:func:`transpose_gain`), or (B, k, n_out)
            one per arm.
        out: (n_out,) or (B, n_out), written in place and returned.
    """
    gain_applier(Gt)(z, Gt, out=out)
    return out


def _apply_per_arm(z: np.ndarray, Gt: np.ndarray, out: np.ndarray) -> np.ndarray:
    return np.matmul(z[..., None, :], Gt, out=out[..., None, :])[..., 0, :]


def gain_applier(Gt: np.ndarray) -> Any:
    """The function ``f(z, Gt, out=out)`` that :func:`apply_gain` would use for this Gt
    (``np.dot`` for a shared gain): the hot loops call it directly, skipping the branch."""
    return np.dot if Gt.ndim == 2 else _apply_per_arm


def Mhat_times_diag(Mhat: np.ndarray, d: np.ndarray) -> np.ndarray:
    """M̂ diag(d): columns of M̂ (..., nv, nv) scaled by d (nv,)."""
    return Mhat * d[None, :]


def assemble(slots: tuple[str, ...], outputs: list[dict[str, Any]], Mhat: np.ndarray) -> np.ndarray:
    """Build G (..., n_out, k) from blocks: ``outputs[i][slot]`` is the (..., nv, nv) gain
    (or a (nv,) vector meaning its diagonal) from signal ``slot`` to output block i."""
    nv = Mhat.shape[-1]
    lead = Mhat.shape[:-2]
    zero = np.zeros(lead + (nv, nv))
    rows = []
    for out in outputs:
        unknown = set(out) - set(slots)
        if unknown:  # a programming error in a controller file, not a user error
            raise AssertionError(f"gain blocks for unknown slots {sorted(unknown)}")
        blocks = []
        for slot in slots:
            g = out.get(slot)
            if g is None:
                blocks.append(zero)
            else:
                g = np.asarray(g, dtype=np.float64)
                blocks.append(np.broadcast_to(np.diag(g) if g.ndim == 1 else g, lead + (nv, nv)))
        rows.append(np.concatenate(blocks, axis=-1))
    return np.concatenate(rows, axis=-2)


def batch_of(Mhat: np.ndarray) -> int | None:
    """B when M̂ is given per arm (B, nv, nv), else None."""
    return int(Mhat.shape[0]) if Mhat.ndim == 3 else None


def check_state_shape(name: str, x: np.ndarray, nv: int, B: int | None) -> tuple[int, ...]:
    """Shape of the run's arrays from reset's q0/v0: (nv,) or (B, nv), B matching M̂'s."""
    if x.ndim not in (1, 2) or x.shape[-1] != nv:
        raise ShapeError(f"{name}: expected shape ({nv},) or (B, {nv}), got {x.shape}")
    if B is not None and (x.ndim != 2 or x.shape[0] != B):
        raise ShapeError(f"{name}: M̂ is given per arm for B={B}; expected shape ({B}, {nv}), "
                         f"got {x.shape}")
    return tuple(x.shape)


def not_ready(phase: int, name: str) -> SimulationError:
    """The error for a step() out of protocol order (see ``base``)."""
    if phase == 0:
        return SimulationError(f"{name}: call reset(q0, v0) before step()")
    return SimulationError(f"{name}: commit(tau_applied) was not called after the previous step()")


# ----------------------------------------------------------------------- validation
def check_Mhat(Mhat: Any, nv: int) -> np.ndarray:
    """M̂: an SPD (nv, nv), or a stack (B, nv, nv) of SPD matrices (one per arm); read-only."""
    arr = val.finite_array("Mhat", Mhat)
    if arr.ndim == 2:
        return val.spd_matrix("Mhat", arr, nv)
    if arr.ndim == 3 and arr.shape[1:] == (nv, nv) and arr.shape[0] >= 1:
        out = np.stack([val.spd_matrix(f"Mhat[{b}]", arr[b], nv) for b in range(arr.shape[0])])
        out.setflags(write=False)
        return out
    raise ShapeError(f"Mhat: expected shape ({nv}, {nv}) or (B, {nv}, {nv}), got {arr.shape}")


def init_common(spec: Any, *, with_Mhat: bool = True) -> int:
    """Validate and set, in place on a frozen spec, the fields every controller has.

    nv (int >= 1), Mhat (:func:`check_Mhat`, skipped when ``with_Mhat`` is False), T > 0,
    Kp, Kd (:func:`check_gains`) and tau_limit (:func:`check_tau_limit`). Returns nv.
    """
    nv = val.joint_count("nv", spec.nv)
    Kp, Kd = check_gains(spec.Kp, spec.Kd, nv)
    s = object.__setattr__
    s(spec, "nv", nv)
    if with_Mhat:
        s(spec, "Mhat", check_Mhat(spec.Mhat, nv))
    s(spec, "T", val.sampling_time("T", spec.T))
    s(spec, "Kp", Kp)
    s(spec, "Kd", Kd)
    s(spec, "tau_limit", check_tau_limit(spec.tau_limit, nv))
    return nv


def check_gains(Kp: Any, Kd: Any, nv: int) -> tuple[np.ndarray, np.ndarray]:
    """Kp > 0 and Kd >= 0, scalars or per joint, as read-only (nv,) vectors [1/s^2], [1/s].

    Both at most MAX_GAIN (1e12: beyond it the control law's products overflow).
    """
    out = (val.joint_vector("Kp", Kp, nv, minimum=0.0, strict=True),
           val.joint_vector("Kd", Kd, nv, minimum=0.0))
    for name, g in zip(("Kp", "Kd"), out, strict=True):
        if np.any(g > MAX_GAIN):
            raise ConfigError(f"{name}: expected every entry <= {MAX_GAIN:g}, got {g.tolist()}")
    return out


#: the largest Kp [1/s^2] or Kd [1/s] accepted
MAX_GAIN = 1e12


def check_tau_limit(tau_limit: Any, nv: int) -> np.ndarray | None:
    """None (no controller-side limit) or per-joint |tau| bounds > 0 [N m]; inf allowed."""
    if tau_limit is None:
        return None
    try:
        arr = np.array(tau_limit, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"tau_limit: expected None, a number or {nv} numbers, "
                          f"got {tau_limit!r}") from None
    if arr.ndim == 0:
        arr = np.full(nv, float(arr))
    if arr.shape != (nv,):
        raise ShapeError(f"tau_limit: expected a scalar or shape ({nv},), got shape {arr.shape}")
    if np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise ConfigError(f"tau_limit: expected every entry > 0 (inf allowed), got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def check_robot(robot: Any, nv: int) -> None:
    """An oracle's Robot (duck-typed: this package never imports tddob.model.robot) with
    ``nv`` joints."""
    if not all(hasattr(robot, a) for a in ("model", "nv", "mass_matrix", "nonlinear_effects")):
        raise ConfigError(f"robot: expected a tddob Robot, got {type(robot).__name__}")
    if robot.nv != nv:
        raise ConfigError(f"robot: expected nv={nv}, got {robot!r} with nv={robot.nv}")


def check_cutoff(name: str, value: Any, nv: int) -> np.ndarray:
    """A filter cutoff [rad/s], scalar or per joint, every entry > 0."""
    return val.joint_vector(name, value, nv, minimum=0.0, strict=True)


def array_to_list(x: np.ndarray | None) -> Any:
    """JSON-ready nested lists (inf becomes the string "inf")."""
    if x is None:
        return None
    f = np.asarray(x, dtype=float)
    if f.ndim and np.isfinite(f).all():  # the same floats, without a Python call per entry
        return f.tolist()
    return [array_to_list(r) for r in x] if x.ndim > 1 else [
        float(v) if np.isfinite(v) else ("inf" if v > 0 else "-inf") for v in x]


class Saturation:
    """The controller's own symmetric output limit, applied in place (two ufuncs)."""

    __slots__ = ("hi", "lo")

    def __init__(self, tau_limit: np.ndarray) -> None:
        self.hi = np.array(tau_limit, dtype=np.float64)
        self.lo = -self.hi

    def __call__(self, tau: np.ndarray) -> None:
        np.minimum(tau, self.hi, out=tau)
        np.maximum(tau, self.lo, out=tau)
