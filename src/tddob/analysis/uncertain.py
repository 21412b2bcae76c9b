"""The statistics of many uncertain plants: intervals, the linear prediction, sensitivities.

What :mod:`tddob.robust` reports beside its simulations, computed from arrays only (no
run): the confidence interval of a probability estimated from k of n draws (Wilson's
score interval, or the exact Clopper-Pearson one), the analysis' prediction of the
probability that a loop is unstable (the exact discrete closed loop of
:mod:`tddob.analysis.loops` for each drawn plant, linearised at its start and its goal:
unstable if rho >= 1 at either), and which uncertain parameters drive the failures (a
Spearman rank correlation of each with the predicted growth rate, and the one-parameter
threshold that best separates the failures from the rest).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.errors import ConfigError

__all__ = ["interval", "predict_rho", "sensitivity", "best_threshold", "INTERVALS"]

#: the interval methods of :func:`interval`
INTERVALS = ("wilson", "clopper-pearson")


def interval(k: int, n: int, *, level: float = 0.95,
             method: str = "wilson") -> tuple[float, float]:
    """Two-sided ``level`` confidence interval of a probability seen k times in n draws.

    ``"wilson"``: Wilson's score interval; ``"clopper-pearson"``: the exact binomial
    interval (beta quantiles). n = 0 gives (0, 1).
    """
    from scipy import stats

    method = val.choice("method", method, INTERVALS)
    if not 0 < level < 1:
        raise ConfigError(f"level: expected a confidence level in (0, 1), got {level!r}")
    if n < 0 or not 0 <= k <= n:
        raise ConfigError(f"k, n: expected 0 <= k <= n, got k = {k}, n = {n}")
    if n == 0:
        return 0.0, 1.0
    a = 1.0 - level
    if method == "clopper-pearson":
        lo = 0.0 if k == 0 else float(stats.beta.ppf(a / 2, k, n - k + 1))
        hi = 1.0 if k == n else float(stats.beta.ppf(1 - a / 2, k + 1, n - k))
        return lo, hi
    z = float(stats.norm.ppf(1 - a / 2))
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    lo = 0.0 if k == 0 else max(0.0, c - h)  # exact at the ends (c = h there)
    hi = 1.0 if k == n else min(1.0, c + h)
    return lo, hi


def predict_rho(spec: Any, plants: list[Any]) -> tuple[float, float]:
    """(largest rho, its growth ln(rho)/T [1/s]) of ``spec`` over linear ``plants``."""
    from tddob.analysis.loops import linearize

    rho = -math.inf
    for p in plants:
        rho = max(rho, linearize(spec, p).rho)
    return rho, (math.log(rho) / spec.T if rho > 0 else -math.inf)


def sensitivity(X: np.ndarray, names: list[str], score: np.ndarray) -> list[dict[str, Any]]:
    """Spearman's rank correlation of each column of X (n, d) with ``score`` (n,), by
    decreasing |correlation|; constant columns are left out."""
    from scipy.stats import spearmanr

    out: list[dict[str, Any]] = []
    score = np.asarray(score, dtype=float)
    ok = np.isfinite(score)
    for j, name in enumerate(names):
        x = X[ok, j]
        if x.size < 3 or np.ptp(x) == 0 or np.ptp(score[ok]) == 0:
            continue
        r = float(spearmanr(x, score[ok]).statistic)
        out.append({"parameter": name, "spearman": r})
    out.sort(key=lambda d: -abs(float(d["spearman"])) if math.isfinite(d["spearman"]) else 0.0)
    return out


def best_threshold(x: np.ndarray, fail: np.ndarray) -> dict[str, Any]:
    """The threshold on x that best separates ``fail`` (bool) from the rest: ``{"value",
    "fails_above" (bool), "accuracy"}`` (a one-split decision stump)."""
    x = np.asarray(x, dtype=float)
    fail = np.asarray(fail, dtype=bool)
    order = np.argsort(x)
    xs, fs = x[order], fail[order]
    n = xs.size
    if n == 0:
        return {"value": math.nan, "fails_above": True, "accuracy": math.nan}
    # failures at or below index i, for a split after i
    cf = np.concatenate([[0], np.cumsum(fs)])
    total = int(fs.sum())
    i = np.arange(n + 1)
    above = (i - cf) + (total - cf)           # ok below, fail above
    below = cf + ((n - i) - (total - cf))      # fail below, ok above
    ka, kb = int(np.argmax(above)), int(np.argmax(below))
    fails_above = above[ka] >= below[kb]
    k = ka if fails_above else kb

    def cut(k: int) -> float:
        if k == 0:
            return float(xs[0])
        if k == n:
            return float(xs[-1])
        return float(0.5 * (xs[k - 1] + xs[k]))

    return {"value": cut(k), "fails_above": bool(fails_above),
            "accuracy": float((above if fails_above else below)[k] / n)}
