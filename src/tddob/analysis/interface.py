"""The real interface in the linear analysis: a late command, a missed cycle, a rate limit.

The loops of :mod:`tddob.analysis.loops` assume the command of instant k acts over
[t_k, t_k+1). The interface of :class:`tddob.plant.Interface` breaks that in three ways:

* **jitter**: a command late by delta < T acts over part of the period; its worst case,
  delta -> T, is a one-period actuator delay (:func:`tddob.analysis.frequency.delay_growth`,
  ``samples=1``), which bounds the jittered loop's growth from the pessimistic side;
* **a missed cycle as a held torque**: at a missed instant the arm gets the previous
  applied torque p and the law's state records p (the loop's rule). With w = [x; c; p]
  (plant, law, last applied torque) the loop is switched: ``A_run`` at a normal instant
  (u = Lx x + Lc c; x+ = Ad x + Bd u; c+ = N0x x + N0c c + Ec u; p+ = u) and ``A_miss`` at a
  missed one (x+ = Ad x + Bd p; c+ = N0x x + N0c c + Ec p; p+ = p). A miss every m-th
  instant repeats ``A_miss A_run^(m-1)``: its growth per second is
  ln(rho(A_miss A_run^(m-1))) / (m T) (:func:`missed_cycle_growth`);
* **the torque-rate limit** is a saturation (of the torque's increment): it has no
  linearisation and is left out, as the effort limit is (the verdict says so).

A drive that adds gravity itself is the analysis' ``gravity="compensated"`` plant.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.analysis.loops import LinearPlant, LoopSpec, controller_parts, discretize
from tddob.analysis.spec import spec_from
from tddob.errors import ConfigError

__all__ = ["held_torque_loops", "missed_cycle_growth", "interface_growth"]


def _spec(spec: Any) -> LoopSpec:
    return spec if isinstance(spec, LoopSpec) else spec_from(spec)


def held_torque_loops(spec: Any, plant: LinearPlant) -> tuple[np.ndarray, np.ndarray]:
    """(A_run, A_miss) on w = [x; c; p] (see the module docstring)."""
    spec = _spec(spec)
    if spec.nv != plant.nv:
        raise ConfigError(f"spec: expected {plant.nv} joints like the plant, got {spec.nv}")
    n = plant.nv
    Ad, Bd = discretize(plant, spec.T)
    Lx, Lc, N0x, N0c, Ec, _ = controller_parts(spec, plant)
    nc = Lc.shape[1]
    Z = np.zeros
    run = np.block([[Ad + Bd @ Lx, Bd @ Lc, Z((2 * n, n))],
                    [N0x + Ec @ Lx, N0c + Ec @ Lc, Z((nc, n))],
                    [Lx, Lc, Z((n, n))]])
    miss = np.block([[Ad, Z((2 * n, nc)), Bd],
                     [N0x, N0c, Ec],
                     [Z((n, 2 * n)), Z((n, nc)), np.eye(n)]])
    return run, miss


def missed_cycle_growth(spec: Any, plant: LinearPlant, every: int) -> float:
    """Growth rate [1/s] of the loop that misses every ``every``-th command (>= 2; the
    torque is held over that period): ln(rho(A_miss A_run^(every-1))) / (every T)."""
    m = int(val.finite_array("every", every, ()))
    if m != every or m < 2:
        raise ConfigError(f"every: expected a whole number >= 2, got {every!r}")
    spec = _spec(spec)
    run, miss = held_torque_loops(spec, plant)
    cycle = miss @ np.linalg.matrix_power(run, m - 1)
    rho = float(np.max(np.abs(np.linalg.eigvals(cycle))))
    return math.log(max(rho, 1e-300)) / (m * spec.T)


def interface_growth(spec: Any, plant: LinearPlant, *,
                     every: tuple[int, ...] = (2, 5, 10, 100)) -> dict[str, Any]:
    """The growth rates [1/s] of the loop as it is (``nominal``), with a one-period delay
    (``one_period_delay``: jitter's worst case) and missing every m-th command
    (``missed_every``: m -> growth), JSON-ready."""
    from tddob.analysis.frequency import delay_growth
    from tddob.analysis.loops import closed_loop, eigen_summary

    spec = _spec(spec)
    nominal = eigen_summary(closed_loop(spec, plant)[0], spec.T)[2]
    return {"controller": spec.label, "T": spec.T, "nominal": nominal,
            "one_period_delay": delay_growth(spec, plant, 1),
            "missed_every": {int(m): missed_cycle_growth(spec, plant, m) for m in every}}
