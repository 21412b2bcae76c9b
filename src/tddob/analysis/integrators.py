"""The closed loop as the simulator integrates it: the plant stepped by its integrator.

:func:`tddob.analysis.loops.discretize` gives the plant's exact zero-order-hold map over T.
:func:`tddob.simulate` instead advances the plant by ``substeps`` steps of h = T / substeps
of semi-implicit Euler (v <- v + h a; y <- y + h v) or classic RK4, the torque held. For
the linear(ised) plant M y'' + B y' + Kg y = u those steps are themselves linear maps, so
the loop the simulator runs is, exactly,

    x_{k+1} = Ad_h x_k + Bd_h u_k,     Ad_h, Bd_h = (one step)^substeps

(Euler: one step is [[I - h^2 M^-1 Kg, h (I - h M^-1 B)], [-h M^-1 Kg, I - h M^-1 B]] with
input [h^2 M^-1; h M^-1]; RK4 on a linear system with a held input is the fourth-order
Taylor polynomial of the augmented matrix exponential). Closed with the same controller
blocks as the exact loop, it answers two questions the run itself cannot:

* :func:`choose_substeps`: the fewest sub-steps (1, 2, 4, ...) whose closed loop has every
  mode within ``rtol`` of the exact loop's (:func:`mode_error`: eigenvalues matched one to
  one, each distance relative to |1 - z|, i.e. the relative error of a slow mode's rate),
  so that the run shows the loop, not the integrator;
* :func:`integrator_loop`: is a run's instability the integrator's (the exact loop is
  stable, the integrated one is not)?
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.analysis.loops import (
    LinearPlant,
    LoopSpec,
    _controller_blocks,
    discretize,
    eigen_summary,
)
from tddob.analysis.spec import spec_from
from tddob.errors import ConfigError

__all__ = ["integrator_map", "integrator_loop", "StepChoice", "choose_substeps",
           "mode_error", "RTOL", "CANDIDATES"]

#: the largest relative error of a closed-loop mode the default step allows
RTOL = 0.01
#: the sub-step counts tried, in order (h = T / s)
CANDIDATES: tuple[int, ...] = (1, 2, 4, 8, 16, 32, 64, 128)


def integrator_map(plant: LinearPlant, T: float, integrator: str = "euler",
                   substeps: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(Ad_h (2n, 2n), Bd_h (2n, n)): the plant advanced over T by ``substeps`` steps of
    ``integrator`` ("euler": semi-implicit, "rk4"), the input held (see the module)."""
    T = val.positive_scalar("T", T)
    s = val.positive_int("substeps", substeps)
    integrator = val.choice("integrator", integrator, ("euler", "rk4"))
    n = plant.nv
    h = T / s
    Minv = np.linalg.inv(plant.M)
    MK, MB = Minv @ plant.Kg, Minv @ plant.B
    I = np.eye(n)
    if integrator == "euler":
        S = np.block([[I - h * h * MK, h * (I - h * MB)], [-h * MK, I - h * MB]])
        G = np.vstack([h * h * Minv, h * Minv])
        step = np.block([[S, G], [np.zeros((n, 2 * n)), I]])
    else:
        Z = np.zeros((3 * n, 3 * n))
        Z[:n, n:2 * n] = I
        Z[n:2 * n, :n] = -MK
        Z[n:2 * n, n:2 * n] = -MB
        Z[n:2 * n, 2 * n:] = Minv
        Zh = Z * h
        step = np.eye(3 * n)
        term = np.eye(3 * n)
        for k in range(1, 5):
            term = term @ Zh / k
            step = step + term
    with np.errstate(all="ignore"):
        E = np.linalg.matrix_power(step, s)
    if not np.all(np.isfinite(E)):
        raise ConfigError(f"plant: its {integrator} map over T = {T:g} s with {s} sub-steps "
                          "overflows (is the viscous friction or the stiffness absurdly large?)")
    return E[:2 * n, :2 * n], E[:2 * n, 2 * n:]


def _close(Ad: np.ndarray, Bd: np.ndarray, blocks: tuple[np.ndarray, ...]) -> np.ndarray:
    Lx, Lc, Nx, Nc = blocks
    top = np.hstack([Ad + Bd @ Lx, Bd @ Lc])
    return np.vstack([top, np.hstack([Nx, Nc])]) if Nc.size else top


def _spec(spec: Any) -> LoopSpec:
    return spec if isinstance(spec, LoopSpec) else spec_from(spec)


def integrator_loop(spec: Any, plant: LinearPlant, integrator: str = "euler",
                    substeps: int = 1) -> dict[str, Any]:
    """The closed loop with the plant stepped by the integrator, beside the exact one.

    Returns:
        ``{"integrator", "substeps", "h" [s], "exact": {rho, growth, stable},
        "integrated": {rho, growth, stable}, "integrator_only": exact stable and integrated
        unstable, "mode_error": the largest relative error of a mode}``.
    """
    spec = _spec(spec)
    blocks = _controller_blocks(spec, plant)[:4]
    exact = _close(*discretize(plant, spec.T), blocks)
    integ = _close(*integrator_map(plant, spec.T, integrator, substeps), blocks)
    (le, re_, ge, _), (li, ri, gi, _) = eigen_summary(exact, spec.T), eigen_summary(integ, spec.T)
    return {"integrator": integrator, "substeps": int(substeps), "h": spec.T / substeps,
            "exact": {"rho": re_, "growth": ge, "stable": bool(re_ < 1.0)},
            "integrated": {"rho": ri, "growth": gi, "stable": bool(ri < 1.0)},
            "integrator_only": bool(re_ < 1.0 <= ri),
            "mode_error": mode_error(le, li, spec.T)}


def mode_error(exact: np.ndarray, other: np.ndarray, T: float) -> float:
    """The largest error of a mode of one loop against the other's: the eigenvalues matched
    one to one (least total distance), each distance |z' - z| taken relative to |1 - z|:
    the relative error of the mode's sum 1 / (1 - z) over the run (for a slow mode, the
    relative error of its continuous rate s = ln(z) / T, frequency included; a fast mode
    far from 1 needs only a small distance). ``T`` is unused but names both loops' period."""
    from scipy.optimize import linear_sum_assignment

    del T
    z1, z2 = np.asarray(exact, dtype=complex), np.asarray(other, dtype=complex)
    cost = np.abs(z1[:, None] - z2[None, :])
    r, c = linear_sum_assignment(cost)
    scale = np.maximum(np.abs(1.0 - z1[r]), 1e-9)
    return float(np.max(cost[r, c] / scale)) if r.size else 0.0


@dataclass(frozen=True)
class StepChoice:
    """The plant step of a run: ``substeps`` per period (h = T / substeps).

    Attributes:
        substeps, h [s], integrator.
        rule: how it was chosen (``"modes"``: the closed loop's modes within ``rtol``;
            ``"plant"``: the plant's own fastest rate, no analysis of the controller;
            ``"given"``: set by the caller).
        mode_error: the largest relative mode error at that step (NaN when not analysed).
        converged: the error is within ``rtol`` (False: the largest candidate fell short).
        rtol: the tolerance.
        note: one line for the Result.
    """

    substeps: int
    h: float
    integrator: str
    rule: str
    mode_error: float = math.nan
    converged: bool = True
    rtol: float = RTOL
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        from dataclasses import asdict

        from tddob.io import json_ready

        return dict(json_ready(asdict(self)))


def choose_substeps(pairs: list[tuple[Any, LinearPlant]], T: float, integrator: str = "euler",
                    *, rtol: float = RTOL, max_substeps: int | None = None) -> StepChoice:
    """The fewest sub-steps (from :data:`CANDIDATES`) at which every (spec, plant) pair's
    integrated closed loop has all its modes within ``rtol`` of the exact loop's and the
    same stability (:func:`mode_error`). ``max_substeps`` caps the candidates (the run's
    step budget)."""
    T = val.positive_scalar("T", T)
    cands = [s for s in CANDIDATES if max_substeps is None or s <= max_substeps] or [1]
    prepared = []
    for spec, plant in pairs:
        spec = _spec(spec)
        blocks = _controller_blocks(spec, plant)[:4]
        exact = _close(*discretize(plant, T), blocks)
        prepared.append((plant, blocks, np.linalg.eigvals(exact)))
    err = math.nan
    for s in cands:
        err = 0.0
        for plant, blocks, lam in prepared:
            li = np.linalg.eigvals(_close(*integrator_map(plant, T, integrator, s), blocks))
            same = (np.max(np.abs(lam)) < 1.0) == (np.max(np.abs(li)) < 1.0)
            err = max(err, mode_error(lam, li, T) if same else math.inf)
        if err <= rtol:
            return StepChoice(s, T / s, integrator, "modes", err, True, rtol,
                              f"h = T/{s} = {T / s:.3g} s: every closed-loop mode within "
                              f"{100 * err:.2g} % of the exact ZOH loop's (tolerance "
                              f"{100 * rtol:g} %)")
    s = cands[-1]
    return StepChoice(s, T / s, integrator, "modes", err, False, rtol,
                      f"h = T/{s} = {T / s:.3g} s: the closest the candidates get, a "
                      f"closed-loop mode still {100 * err:.2g} % off the exact ZOH loop's "
                      f"(tolerance {100 * rtol:g} %): NOT CONVERGED")


def plant_substeps(plant: LinearPlant, T: float, integrator: str = "euler", *,
                   max_substeps: int | None = None) -> StepChoice:
    """Without a controller's analysis: the fewest sub-steps at which the plant's own map
    (torque held) is within :data:`RTOL` of its exact ZOH map in every mode."""
    T = val.positive_scalar("T", T)
    Ad, _ = discretize(plant, T)
    lam = np.linalg.eigvals(Ad)
    err = math.nan
    cands = [s for s in CANDIDATES if max_substeps is None or s <= max_substeps] or [1]
    for s in cands:
        err = mode_error(lam, np.linalg.eigvals(integrator_map(plant, T, integrator, s)[0]), T)
        if err <= RTOL:
            return StepChoice(s, T / s, integrator, "plant", err, True, RTOL,
                              f"h = T/{s} = {T / s:.3g} s: the plant's own modes within "
                              f"{100 * err:.2g} % (no analysis of the controller)")
    s = cands[-1]
    return StepChoice(s, T / s, integrator, "plant", err, False, RTOL,
                      f"h = T/{s} = {T / s:.3g} s: the plant's modes still {100 * err:.2g} % "
                      "off: NOT CONVERGED")
