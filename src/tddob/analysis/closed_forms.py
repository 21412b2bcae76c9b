"""Closed-form stability conditions (derived in docs/analysis.md, checked by the tests).

Per joint the plant is m y'' + b y' = u (gravity compensated), alpha = b / m,
E = exp(-alpha T). All results here are exact for the discrete loops of
:mod:`tddob.analysis.loops` unless the name says ``limit`` (T -> 0) or ``first_order``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tddob import _validate as val

__all__ = [
    "plant_coefficients", "stddob_polynomial", "tddob_sensor_polynomial", "jury_cubic",
    "stddob_conditions", "stddob_limit_growth", "tddob_sensor_conditions",
    "tddob_sensor_fast_growth", "stddob_fast_growth_mimo", "tddob_sensor_fast_growth_mimo",
]


def plant_coefficients(m: float, b: float, T: float) -> tuple[float, float, float, float]:
    """(E, c1, c2, c3) of the ZOH plant m y'' + b y' = u over T.

    E = exp(-alpha T); c1 = (1 - E)/alpha (-> T); c2 = (1 - E)^2/alpha^2 (-> T^2);
    c3 = (alpha T - 1 + E)/alpha^2 (-> T^2/2), alpha = b/m (the b -> 0 limits are used
    below a relative threshold, by series, so they stay accurate).
    """
    m = val.positive_scalar("m", m)
    b = val.nonnegative_scalar("b", b)
    T = val.positive_scalar("T", T)
    a = b / m
    x = a * T
    E = math.exp(-x)
    if x < 1e-4:  # series: avoid cancellation
        c1 = T * (1 - x / 2 + x * x / 6)
        c3 = T * T * (0.5 - x / 6 + x * x / 24)
    else:
        c1 = -math.expm1(-x) / a
        c3 = (x + math.expm1(-x)) / (a * a)
    return E, c1, c1 * c1, c3


def stddob_polynomial(m: float, b: float, mhat: float, T: float, kp: float, kd: float,
                      k: float = 1.0, D: float = 0.0) -> np.ndarray:
    """Characteristic polynomial (z^3 + a2 z^2 + a1 z + a0, highest first) of the STD DOB.

    u_k = acc_k - D v_k, acc_k = acc_{k-1} + k m̂ (kd ė_k + kp e_k); with gamma = k m̂ / m:

        P(z) = (z-1)^2 (z-E) + gamma z [kp (c2 + c3 (z - E)) + kd c1 (z - 1)]
               + (D c1 / m) (z - 1)^2
    """
    E, c1, c2, c3 = plant_coefficients(m, b, T)
    g = k * mhat / m
    d = D * c1 / m
    base = np.polymul(np.polymul([1, -1], [1, -1]), [1, -E])
    inner = np.polyadd([kp * c3, kp * (c2 - c3 * E)], [kd * c1, -kd * c1])
    term = g * np.polymul([1, 0], inner)
    damp = d * np.polymul([1, -1], [1, -1])
    return np.polyadd(np.polyadd(base, term), damp)


def tddob_sensor_polynomial(m: float, b: float, mhat: float, T: float, kp: float,
                            kd: float) -> np.ndarray:
    """Characteristic polynomial of the TD DOB with the sampled (``sensor``) acceleration.

    u_k = u_{k-1} + m̂ (kd ė_k + kp e_k) - m̂ a_k, a_k = (u_{k-1} - b v_k)/m; gamma = m̂/m:

        P(z) = (z-1)(z-E)(z-1+gamma)
               + gamma z [kp (c2 + c3 (z - E)) + (kd - alpha) c1 (z - 1)]
    """
    E, c1, c2, c3 = plant_coefficients(m, b, T)
    g = mhat / m
    a = b / m
    base = np.polymul(np.polymul([1, -1], [1, -E]), [1, -1 + g])
    inner = np.polyadd([kp * c3, kp * (c2 - c3 * E)], [(kd - a) * c1, -(kd - a) * c1])
    return np.polyadd(base, g * np.polymul([1, 0], inner))


def jury_cubic(coeffs: Any) -> dict[str, bool]:
    """Jury's conditions for a monic cubic z^3 + a2 z^2 + a1 z + a0 (all true <=> stable).

    P(1) > 0, P(-1) < 0, |a0| < 1, |a0^2 - 1| > |a0 a2 - a1|.
    """
    c = np.asarray(coeffs, dtype=float)
    c = c / c[0]
    _, a2, a1, a0 = c
    P1 = 1 + a2 + a1 + a0
    Pm1 = -1 + a2 - a1 + a0
    return {"P(1)>0": bool(P1 > 0), "P(-1)<0": bool(Pm1 < 0), "|a0|<1": bool(abs(a0) < 1),
            "|a0^2-1|>|a0 a2-a1|": bool(abs(a0 * a0 - 1) > abs(a0 * a2 - a1))}


def stddob_conditions(m: float, b: float, mhat: float, T: float, kp: float, kd: float,
                      k: float = 1.0) -> dict[str, Any]:
    """The STD DOB's exact stability conditions (D = 0), simplified from Jury's.

    With gamma = k m̂/m, alpha = b/m, E = exp(-alpha T):

    * P(1) = gamma kp T c1 > 0 and |a0| = E < 1 always hold (b > 0);
    * Jury's 4th condition splits in two: ``m kp < b kd`` (independent of T and gamma:
      the fast sampling limit's Routh condition, exact at every T) and
      ``gamma < gamma_max = 2 (1 + E) alpha^2 / ((1 - E) (alpha kd - kp))``;
    * P(-1) < 0: gamma < gamma_pm1 = 4 (1 + E) / (kp (c3 (1 + E) - c2) + 2 kd c1) .

    Returns the three conditions, the two bounds on gamma, and ``stable``.
    """
    E, c1, c2, c3 = plant_coefficients(m, b, T)
    g = k * mhat / m
    a = b / m
    damp_ok = m * kp < b * kd
    # 2 (1 + E) alpha^2 / ((1 - E)(alpha kd - kp)) written with c2 = (1 - E)^2 / alpha^2
    gmax = 2 * (1 + E) * (1 - E) / (c2 * (a * kd - kp)) if damp_ok else 0.0
    den = kp * (c3 * (1 + E) - c2) + 2 * kd * c1
    gpm1 = 4 * (1 + E) / den if den > 0 else math.inf
    return {"gamma": g, "damping_dominates": bool(damp_ok), "gamma_max": gmax,
            "gamma_max_pm1": gpm1, "stable": bool(damp_ok and g < gmax and g < gpm1)}


def stddob_limit_growth(m: float, b: float, kp: float, kd: float, D: float = 0.0) -> float:
    """The STD DOB's dominant growth rate as T -> 0 [1/s] (any k > 0, any m̂ > 0).

    The fast pair s ~ ±j sqrt(k m̂ kd / (m T)) has real part kp/(2 kd) - (b + D)/(2 m);
    the slow root tends to -kp/kd. The result is the larger of the two.
    """
    return max(kp / (2 * kd) - (b + D) / (2 * m), -kp / kd)


def tddob_sensor_conditions(m: float, b: float, mhat: float, T: float, kp: float,
                            kd: float) -> dict[str, Any]:
    """The sensor TD DOB's conditions: the exact Jury set plus the closed forms for b = 0.

    For b = 0 (gamma = m̂/m): |a0| < 1 <=> 0 < gamma < 2 (the TDE condition, exact at
    every T); P(-1) < 0 <=> gamma < 4 / (2 + kd T) (what the delay adds: the upper TDE
    bound shrinks by about kd T).
    """
    P = tddob_sensor_polynomial(m, b, mhat, T, kp, kd)
    jury = jury_cubic(P)
    g = mhat / m
    return {"gamma": g, "tde": bool(0 < g < 2), "gamma_max_pm1_b0": 4 / (2 + kd * T),
            "jury": jury, "stable": all(jury.values())}


def tddob_sensor_fast_growth(m: float, b: float, mhat: float, T: float, kd: float) -> float:
    """First-order growth rate of the sensor TD DOB's fast mode [1/s].

    z_fast = (1 - gamma)(1 + (kd - b/m) T) + O(T^2), so growth ~ ln|1 - gamma|/T + kd - b/m.
    """
    g = mhat / m
    return math.log(abs(1 - g)) / T + kd - b / m


def _pencil(Mhat: np.ndarray, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from scipy.linalg import eigh

    lam, X = eigh(Mhat, M)  # Mhat x = lam M x, X^T M X = I
    return lam, X


def stddob_fast_growth_mimo(M: Any, Mhat: Any, B: Any, kp: float, kd: float,
                            D: Any = 0.0) -> np.ndarray:
    """T -> 0 growth rates of the STD DOB's fast modes, one per pencil eigenvector [1/s].

    For uniform scalar kp, kd, k: with M̂ x = lambda M x (x^T M x = 1) the fast pair of
    mode x has real part kp/(2 kd) - x^T (B + D) x / 2. A repeated lambda (M̂ = c M)
    takes the eigenvalues of (B + D) restricted to its eigenspace.
    """
    M = np.asarray(M, float)
    n = M.shape[0]
    Bt = np.asarray(B, float) + np.diag(np.broadcast_to(np.asarray(D, float), (n,)))
    lam, X = _pencil(np.asarray(Mhat, float), M)
    out: list[float] = []
    i = 0
    while i < n:
        j = i + 1
        while j < n and abs(lam[j] - lam[i]) <= 1e-8 * max(1.0, abs(lam[i])):
            j += 1
        Xs = X[:, i:j]
        mu = np.linalg.eigvalsh(Xs.T @ Bt @ Xs)
        out.extend(kp / (2 * kd) - mu / 2)
        i = j
    return np.sort(np.array(out))[::-1]


def tddob_sensor_fast_growth_mimo(M: Any, Mhat: Any, B: Any, T: float,
                                  kd: float) -> np.ndarray:
    """First-order growth rates of the sensor TD DOB's fast modes [1/s].

    With M̂ x = lambda M x (x^T M x = 1): ln|1 - lambda|/T + kd - x^T B x.
    """
    lam, X = _pencil(np.asarray(Mhat, float), np.asarray(M, float))
    B = np.asarray(B, float)
    with np.errstate(divide="ignore"):
        return np.array([math.log(abs(1 - la)) / T + kd - x @ B @ x if la != 1 else -math.inf
                         for la, x in zip(lam, X.T, strict=True)])
