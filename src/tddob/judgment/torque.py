"""The torque's evidence: does the actuator settle with the error?

A loop whose error settles while its torque swings between the effort limits every few
samples has not settled: the error is held by a chattering actuator. Over the verdict's
fit window (rows [start, N), cut into the same pieces as the error's envelope),
:func:`torque_evidence` measures, per joint, against the effort limit L_j (the plant's
torque limit; the URDF's effort limit when the plant has none; no limit-relative numbers
when neither is finite):

* ``at_limit``: the fraction of the window's samples at which a limit clipped the command
  (tau_applied != tau_cmd on some joint), and ``at_limit_last`` the same over the last
  piece (an arm still pinned at the end);
* ``chatter``: max over joints of RMS(tau_k - tau_{k-1}) / L_j, the torque's step per
  sample against its limit (the issue's STD DOB steps ~100 N m per sample against 1000:
  0.1); ``step_rms`` [N m] per joint;
* ``swing``: max over joints of (max - min of tau_j over the last piece) / (2 L_j): 1 is
  limit to limit;
* ``rate`` [1/s]: the least-squares slope of the log of the torque's variation per piece
  (max |tau - its piece mean|), as the error envelope's rate: a torque oscillation that
  grows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["torque_evidence", "CHATTER", "SWING", "line_slope", "piece_centres",
           "TorqueRows", "torque_rows", "torque_rows_batch", "torque_numbers"]

#: RMS torque step per sample, over the effort limit, from which the torque chatters
CHATTER = 0.02
#: limit-to-limit swing fraction over the last piece from which a chatter is a swing
SWING = 0.5


def torque_evidence(t: np.ndarray, tau: np.ndarray, tau_cmd: np.ndarray | None,
                    limit: Any, edges: np.ndarray, start: int,
                    centres: np.ndarray | None = None) -> dict[str, Any]:
    """The torque's numbers over rows [start, N) cut at ``edges`` (relative to start);
    ``centres``: the pieces' mean instants (:func:`piece_centres`), when already known.
    The reductions over the rows are :func:`torque_rows` (:func:`torque_rows_batch` for
    the arms of a batch at once), the numbers against the limit :func:`torque_numbers`."""
    # the window contiguous (a simulated Result's arrays are already: no copy then)
    tau = np.ascontiguousarray(np.asarray(tau, dtype=float)[start:])
    rows = torque_rows(tau, None if tau_cmd is None else
                       np.asarray(tau_cmd, dtype=float)[start:], edges)
    tt = np.asarray(t, dtype=float)[start:]
    if centres is None:
        centres = piece_centres(tt, edges)
    return torque_numbers(rows, limit, centres, len(edges) > 2 and bool(tt[-1] > tt[0]))


@dataclass
class TorqueRows:
    """The reductions of the torque's window (n, nv) that :func:`torque_numbers` reads:
    the clipped fractions (window and last piece), the RMS step per joint, the last
    piece's max - min per joint, the per-piece variation, and the window itself (its
    largest |tau| scales the rate when no limit is finite)."""

    at_limit: float
    at_limit_last: float
    step: np.ndarray
    span: np.ndarray
    var: np.ndarray
    tau: np.ndarray


def torque_rows(tau: np.ndarray, tau_cmd: np.ndarray | None, edges: np.ndarray) -> TorqueRows:
    """:class:`TorqueRows` of the window tau (n, nv) (tau_cmd its commanded torque)."""
    n, nv = tau.shape
    last = slice(int(edges[-2]), n)
    at_limit = at_limit_last = 0.0
    if tau_cmd is not None and n:
        differs = tau_cmd != tau
        if differs.any():  # (the per-row any() only where a limit clipped at all)
            clipped = differs.any(axis=1)
            at_limit = float(clipped.mean())
            at_limit_last = float(clipped[last].mean())
    with np.errstate(over="ignore", invalid="ignore"):  # a run at the divergence bounds
        step = np.sqrt(np.mean(np.diff(tau, axis=0) ** 2, axis=0)) if n > 1 else np.zeros(nv)
    piece = tau[last]
    span = piece.max(axis=0) - piece.min(axis=0) if piece.size else np.zeros(nv)
    return TorqueRows(at_limit, at_limit_last, step, span, _piece_variation(tau, edges), tau)


def torque_rows_batch(tau: np.ndarray, tau_cmd: np.ndarray, edges: np.ndarray
                      ) -> list[TorqueRows]:
    """:func:`torque_rows` of each arm of windows tau, tau_cmd (B, n, nv) at once (n > 1,
    no piece empty): the same reductions over the rows axis, so the same numbers."""
    B, n, nv = tau.shape
    starts = edges[:-1]
    counts = np.diff(edges)
    assert n > 1 and counts.min() > 0
    last = slice(int(edges[-2]), n)
    differs = tau_cmd != tau
    clipping = differs.any(axis=(1, 2))
    at = at_last = np.zeros(B)
    if clipping.any():
        clipped = differs.any(axis=2)
        at, at_last = clipped.mean(axis=1), clipped[:, last].mean(axis=1)
    with np.errstate(over="ignore", invalid="ignore"):  # (np.diff, ** 2 and mean, in place)
        d = np.subtract(tau[:, 1:], tau[:, :-1])
        np.square(d, out=d)
        step = np.sqrt(np.add.reduce(d, axis=1) / (n - 1))
    piece = tau[:, last]
    span = piece.max(axis=1) - piece.min(axis=1)
    means = np.add.reduceat(tau, starts, axis=1) / counts[:, None]
    above = np.maximum.reduceat(tau, starts, axis=1) - means
    below = means - np.minimum.reduceat(tau, starts, axis=1)
    var = np.maximum(above, below).max(axis=2)
    return [TorqueRows(float(at[b]) if clipping[b] else 0.0,
                       float(at_last[b]) if clipping[b] else 0.0,
                       step[b], span[b], var[b], tau[b]) for b in range(B)]


def torque_numbers(rows: TorqueRows, limit: Any, centres: np.ndarray, fits: bool
                   ) -> dict[str, Any]:
    """The torque's numbers (the module docstring) from its window's reductions, against
    the effort ``limit``; ``fits``: the window has two pieces or more and time between its
    ends (else no rate)."""
    step, span, var = rows.step, rows.span, rows.var
    nv = step.size
    lim = None if limit is None else np.broadcast_to(np.asarray(limit, dtype=float), (nv,))
    if lim is not None and not np.all(np.isfinite(lim) & (lim > 0)):
        lim = np.where(np.isfinite(lim) & (lim > 0), lim, np.nan)
    out: dict[str, Any] = {"limit": None if lim is None else
                           [None if not math.isfinite(x) else float(x) for x in lim]}
    out["at_limit"] = rows.at_limit
    out["at_limit_last"] = rows.at_limit_last
    out["step_rms"] = step.tolist()
    if lim is not None and np.any(np.isfinite(lim)):
        with np.errstate(invalid="ignore"):
            ch = step / lim
            sw = span / (2 * lim)
        j = int(np.argmax(ch) if not np.isnan(ch).any() else np.nanargmax(ch))
        out.update(chatter=float(ch[j]), chatter_joint=j, swing=_nanmax(sw))
    else:
        out.update(chatter=math.nan, chatter_joint=int(np.argmax(step)), swing=math.nan)
    scale = _nanmax(lim) if lim is not None and np.any(np.isfinite(lim)) else \
        max(float(np.abs(rows.tau).max()), 1.0)
    out["variation"] = (float(var[0]), float(var[-1]))
    out["rate"] = (line_slope(centres, np.log(np.maximum(var, 1e-12 * scale)))
                   if fits else math.nan)
    return out


def _nanmax(x: np.ndarray) -> float:
    """np.nanmax of a vector with a finite entry (its plain max when it has no NaN: the
    nan-functions copy it first)."""
    return float(x.max() if not np.isnan(x).any() else np.nanmax(x))


def line_slope(x: np.ndarray, y: np.ndarray) -> float:
    """The least-squares slope of y against x (m,) (``np.polyfit(x, y, 1)[0]`` to rounding:
    sum dx dy / sum dx^2 about the means, without polyfit's SVD; x must vary). A flat y
    has slope 0 exactly (polyfit gives a rounding residue of about 1e-15 there)."""
    add = np.add.reduce  # sum / size: x.mean() itself, without mean()'s Python wrapper
    dy = y - add(y) / y.size
    if not dy.any():
        return 0.0
    dx = x - add(x) / x.size
    return float(dx @ dy / (dx @ dx))


def piece_centres(t: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """The mean instant of each piece [edges[i], edges[i + 1]) of t (NaN for an empty one)."""
    counts = np.diff(edges)
    if counts.size and counts.min() > 0:
        return np.add.reduceat(t, edges[:-1]) / counts
    return np.array([t[a:b].mean() if b > a else math.nan
                     for a, b in zip(edges[:-1], edges[1:], strict=True)])


def _piece_variation(tau: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Per piece: max |tau - the piece's mean| over its rows and joints (0 for an empty one)."""
    counts = np.diff(edges)
    if counts.size and counts.min() > 0:
        # max |tau - m| over a piece is max(max tau - m, m - min tau) exactly (a rounded
        # difference is monotone in tau): three reductions, no deviation array
        starts = edges[:-1]
        means = np.add.reduceat(tau, starts, axis=0) / counts[:, None]
        above = np.maximum.reduceat(tau, starts, axis=0) - means
        below = means - np.minimum.reduceat(tau, starts, axis=0)
        return np.maximum(above, below).max(axis=1)
    return np.array([np.abs(tau[a:b] - tau[a:b].mean(axis=0)).max() if b > a else 0.0
                     for a, b in zip(edges[:-1], edges[1:], strict=True)])
