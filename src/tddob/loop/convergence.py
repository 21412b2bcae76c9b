"""The convergence check: the same run with the plant step halved.

:func:`check_convergence` runs a :class:`~tddob.scenario.Scenario` (or the scenario a
Result carries) at its plant step h and again at h / ``factor`` (the same T, controller,
seed and so the same sensor noise) and compares the two:

* the verdicts' kinds (the judgment must not depend on the step);
* the largest difference of the tracking error over the common rows, relative to the
  run's largest |e| (``error_diff``), and of the applied torque relative to its largest
  |tau| (``torque_diff``);
* the verdicts' envelope rates.

``converged`` is: the same kind, the same success, and ``error_diff <= rtol`` (default
1 %). A run whose verdict changes with the step is the integrator's, not the loop's.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.errors import ConfigError

__all__ = ["Convergence", "check_convergence", "RTOL"]

#: the largest relative difference of the error trajectory a converged run may show
RTOL = 0.01


@dataclass(frozen=True)
class Convergence:
    """The same run at two plant steps.

    Attributes:
        converged: same verdict kind, same success, ``error_diff <= rtol``.
        h: (coarse, fine) plant steps [s]. substeps: (coarse, fine).
        kinds: (coarse, fine) verdict kinds. rates: (coarse, fine) envelope rates [1/s].
        error_diff: max |e_h - e_h/2| / max |e_h| over the common rows.
        torque_diff: max |tau_h - tau_h/2| / max |tau_h| (applied torque).
        rtol: the tolerance. text: one line.
    """

    converged: bool
    h: tuple[float, float]
    substeps: tuple[int, int]
    kinds: tuple[str, str]
    rates: tuple[float, float]
    error_diff: float
    torque_diff: float
    rtol: float
    text: str

    def to_dict(self) -> dict[str, Any]:
        from tddob.io import json_ready

        return dict(json_ready(asdict(self)))


def _scenario(what: Any) -> tuple[Any, Any]:
    from tddob.result import Result
    from tddob.scenario import Scenario

    if isinstance(what, Scenario):
        return what, None
    if isinstance(what, Result):
        sc = what.metadata.get("scenario")
        if not isinstance(sc, dict):
            raise ConfigError("what: expected a Scenario, or a Result of Scenario.run() (it "
                              "carries its scenario), got a Result without metadata['scenario']")
        return Scenario.from_dict(sc), what
    raise ConfigError(f"what: expected a Scenario or a Result, got {type(what).__name__}")


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    n = min(a.shape[0], b.shape[0])
    if n == 0:
        return math.nan
    scale = float(np.max(np.abs(a[:n]))) if np.all(np.isfinite(a[:n])) else math.inf
    with np.errstate(invalid="ignore"):
        d = float(np.max(np.abs(a[:n] - b[:n])))
    return d / scale if scale > 0 else (0.0 if d == 0 else math.inf)


def check_convergence(what: Any, *, factor: int = 2, rtol: float = RTOL,
                      progress: bool = False, fine: Any = None) -> Convergence:
    """Run ``what`` (a Scenario, or a Result of ``Scenario.run()``: then that Result is the
    coarse run) at its plant step and at the step divided by ``factor``; compare.
    ``fine``: the fine run when the caller already has it (a Result of the same scenario at
    ``factor`` times the sub-steps; the paper's reproduction judges its claims on it too).

    Raises:
        ConfigError: ``what`` is neither; ``factor`` not an integer >= 2; ``rtol`` not > 0;
            ``fine`` not at ``factor`` times the coarse run's sub-steps.
    """
    factor = val.positive_int("factor", factor)
    if factor < 2:
        raise ConfigError(f"factor: expected an integer >= 2, got {factor}")
    rtol = val.positive_scalar("rtol", rtol)
    scenario, coarse = _scenario(what)
    if coarse is None:
        coarse = scenario.run(progress=progress)
    s = int(coarse.metadata["substeps"])
    if fine is None:
        fine = scenario.replace(substeps=s * factor).run(progress=progress)
    elif int(fine.metadata.get("substeps", -1)) != s * factor:
        raise ConfigError(f"fine: expected a run at {s * factor} sub-steps ({factor} x the "
                          f"coarse run's {s}), got {fine.metadata.get('substeps')}")
    vc, vf = coarse.verdict, fine.verdict
    e_diff = _rel(coarse.error, fine.error)
    t_diff = _rel(coarse.tau_applied, fine.tau_applied)
    ok = (vc.kind == vf.kind and coarse.success == fine.success
          and math.isfinite(e_diff) and e_diff <= rtol)
    h = (float(coarse.metadata["T"]) / s, float(coarse.metadata["T"]) / (s * factor))
    text = (f"{'converged' if ok else 'NOT CONVERGED'}: h = {h[0]:.3g} s vs {h[1]:.3g} s: "
            f"verdict {vc.kind} vs {vf.kind}, error differs by {100 * e_diff:.3g} % of its "
            f"peak, torque by {100 * t_diff:.3g} % (tolerance {100 * rtol:g} %)")
    return Convergence(ok, h, (s, s * factor), (vc.kind, vf.kind), (vc.rate, vf.rate),
                       e_diff, t_diff, rtol, text)
