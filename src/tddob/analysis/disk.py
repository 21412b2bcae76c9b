"""Disk margins of the sampled loops: loop at a time, and all loops varied at once.

The loop is broken where :mod:`tddob.analysis.frequency` breaks it, at the plant's torque
input (tau_in -> tau_cmd, the controller remembering what it commanded), so that with
the negative-feedback loop gain L = -(tau_cmd / tau_in) the closed loop is I + L. A
*disk* perturbation multiplies each actuator's torque by a complex factor f drawn from
the disk whose real axis crossings are the gain range [gamma_min, gamma_max]
(skew sigma = 0: balanced; Seiler, Packard, Gahinet 2020); the disk margin alpha is the
largest such disk the loop tolerates,

    alpha = 1 / max_w mu( S(e^{jwT}) + (sigma - 1)/2 I ),     S = (I + L)^-1,

with mu the structured singular value over the diagonal (one independent factor per
joint). From alpha follow the disk-based gain margin (dB) and phase margin (deg): every
simultaneous, independent gain change within [gamma_min, gamma_max] and phase change
within +-DPM on every actuator leaves the loop stable.

* **loop at a time** (:func:`disk_margins` ``"loops"``): one joint's actuator perturbed,
  the others closed (the disk counterpart of ``stability_margins``), from
  python-control's ``control.disk_margins`` on each SISO loop L_j.
* **multi-loop** (``"multiloop"``): all actuators at once. python-control computes mu
  with slycot's AB13MD, which this project does not install (``control.disk_margins`` on
  a MIMO loop raises ``ControlMIMONotImplemented`` without it), so mu is bounded here
  from the sensitivity itself: upper bound min(sigma_max(M), sigma_max(D M D^-1)) with D
  the Perron scaling of |M| refined by a local minimisation over D at the worst
  frequencies (the standard D-scaling bound, what AB13MD computes), and lower bound
  rho(M) (always <= mu). ``alpha`` is 1 / upper (a guaranteed margin); ``alpha_upper``
  = 1 / lower shows how tight it is.

The margins mean a distance to instability only when the nominal loop is stable
(``closed_loop_stable``). python-control is imported lazily.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.analysis.frequency import _as_io, _joint_loop, _loop_at
from tddob.analysis.loops import LinearPlant

__all__ = ["disk_margins", "disk_gain_phase", "mu_bounds", "format_disk"]


def disk_gain_phase(alpha: float, skew: float = 0.0) -> tuple[float, float, float, float]:
    """(gamma_min, gamma_max, disk gain margin [dB], disk phase margin [deg]) of a disk
    margin ``alpha`` at ``skew`` (python-control's formulas; inf where the disk reaches
    infinity)."""
    a, s = float(alpha), float(skew)
    with np.errstate(divide="ignore", invalid="ignore"):
        gmin = (1 - 0.5 * a * (1 - s)) / (1 + 0.5 * a * (1 + s))
        den = 1 - 0.5 * a * (1 + s)
        gmax = math.inf if den <= 0 else (1 + 0.5 * a * (1 - s)) / den
    dgm = 20 * math.log10(min(1 / gmin, gmax)) if gmin > 0 else math.inf
    if math.isinf(gmax):
        dpm = 90.0
    else:
        c = (1 + gmin * gmax) / (gmin + gmax)
        dpm = math.inf if abs(c) >= 1 else math.degrees(math.acos(c))
    return float(gmin), float(gmax), float(dgm), float(dpm)


def _sigma_max(M: np.ndarray) -> float:
    return float(np.linalg.norm(M, 2))


def mu_bounds(M: np.ndarray, *, refine: bool = False) -> tuple[float, float]:
    """(lower, upper) bounds of mu(M) for n scalar complex blocks (diagonal uncertainty).

    lower = rho(M); upper = min over D of sigma_max(D M D^-1), started from the Perron
    scaling of |M| and, with ``refine``, minimised over log D (scipy's BFGS).
    """
    M = np.atleast_2d(np.asarray(M, dtype=complex))
    n = M.shape[0]
    lower = float(np.max(np.abs(np.linalg.eigvals(M))))
    up = _sigma_max(M)
    if n == 1:
        return abs(complex(M[0, 0])), abs(complex(M[0, 0]))
    A = np.abs(M) + 1e-300
    lam, X = np.linalg.eig(A)
    k = int(np.argmax(lam.real))
    x = np.abs(X[:, k].real) + 1e-300
    lamT, Y = np.linalg.eig(A.T)
    y = np.abs(Y[:, int(np.argmax(lamT.real))].real) + 1e-300
    logd = 0.5 * (np.log(y) - np.log(x))
    logd -= logd[0]

    def scaled(ld: np.ndarray) -> float:
        d = np.exp(np.concatenate([[0.0], ld]))
        return _sigma_max((d[:, None] * M) / d[None, :])

    up = min(up, scaled(logd[1:]))
    if refine:
        from scipy.optimize import minimize

        r = minimize(scaled, logd[1:], method="Nelder-Mead",
                     options={"xatol": 1e-6, "fatol": 1e-10 * max(up, 1e-300),
                              "maxiter": 400 * n})
        up = min(up, float(r.fun))
    return lower, max(up, lower)


def _grid(T: float, n: int) -> np.ndarray:
    nyq = math.pi / T
    w = np.geomspace(1e-5 * nyq, nyq, n)
    w[-1] = nyq * (1 - 1e-9)
    return w


def _refine_peak(f: Any, w: np.ndarray, k: int) -> tuple[float, float]:
    """(w, value) of a local maximum of the scalar f(w) near grid index k."""
    from scipy.optimize import minimize_scalar

    lo, hi = w[max(k - 1, 0)], w[min(k + 1, len(w) - 1)]
    if hi <= lo:
        return float(w[k]), float(f(w[k]))
    r = minimize_scalar(lambda x: -f(x), bounds=(lo, hi), method="bounded",
                        options={"xatol": 1e-10 * hi})
    best = max((float(w[k]), float(f(w[k]))), (float(r.x), float(-r.fun)), key=lambda p: p[1])
    return best


def _sensitivity(io: Any, w: np.ndarray) -> np.ndarray:
    """S(e^{jwT}) = (I + L)^-1 with L = -(C_open (zI - A_open)^-1 B_open + D_open): (F, n, n)."""
    A, B, C, D = io.A_open, io.B_open, io.C_open, io.D_open
    z = np.exp(1j * np.atleast_1d(w) * io.T)
    X = np.linalg.solve(z[:, None, None] * np.eye(A.shape[0]) - A,
                        np.broadcast_to(B, (len(z),) + B.shape))
    L = -(np.einsum("ij,fjk->fik", C, X) + D)
    n = B.shape[1]
    return np.asarray(np.linalg.inv(np.eye(n) + L))


def disk_margins(spec: Any, plant: LinearPlant, *, skew: float = 0.0, n: int = 800,
                 joint_names: list[str] | None = None) -> dict[str, Any]:
    """Disk margins of the loop broken at the plant's torque inputs (see the module).

    Args:
        spec: a LoopSpec, a controller, or a :class:`~tddob.analysis.frequency.LoopIO`.
        plant: the linearised plant.
        skew: sigma (0 balanced, 1: the S-based disk, -1: the T-based one).
        n: frequencies of the grid (log-spaced up to Nyquist), refined at the peaks.

    Returns:
        ``{"closed_loop_stable", "skew", "loops": [per joint: joint, name, alpha,
        gain_margin_db, phase_margin_deg, gamma (min, max), peak_hz], "multiloop": {alpha
        (guaranteed: 1 / mu upper bound), alpha_upper (1 / mu lower bound),
        gain_margin_db, phase_margin_deg, gamma, peak_hz, method}}``.
    """
    import control

    io = _as_io(spec, plant)
    skew = float(val.finite_array("skew", skew, ()))
    n = val.positive_int("n", n)
    T = io.T
    w = _grid(T, max(n, 16))
    stable = bool(np.max(np.abs(np.linalg.eigvals(io.A))) < 1.0)
    names = joint_names or [f"joint {j}" for j in range(io.nv)]
    shift = 0.5 * (skew - 1.0)
    loops = []
    for j in range(io.nv):
        Aj, Bj, Cj, Dj = _joint_loop(io, j)
        Lj = control.StateSpace(Aj, Bj, -Cj, -Dj, dt=T)
        DM, _, _ = control.disk_margins(Lj, w, skew=skew, returnall=True)

        def st(x: float, Aj: Any = Aj, Bj: Any = Bj, Cj: Any = Cj, Dj: Any = Dj) -> float:
            return float(abs(1.0 / (1.0 + _loop_at(Aj, Bj, Cj, Dj, T, x)[0]) + shift))

        k = int(np.argmin(DM))
        wk, peak = _refine_peak(st, w, k)
        alpha = min(float(DM[k]), 1.0 / peak) if peak > 0 else float(DM[k])
        gmin, gmax, dgm, dpm = disk_gain_phase(alpha, skew)
        loops.append({"joint": j, "name": names[j] if j < len(names) else f"joint {j}",
                      "alpha": alpha, "gain_margin_db": dgm, "phase_margin_deg": dpm,
                      "gamma": [gmin, gmax], "peak_hz": wk / (2 * math.pi)})
    S = _sensitivity(io, w) + shift * np.eye(io.nv)
    bounds = np.array([mu_bounds(Sk) for Sk in S])
    order = np.argsort(-bounds[:, 1])[:5]  # refine the D scaling at the worst frequencies
    up = bounds[:, 1].copy()
    for k in order:
        up[k] = mu_bounds(S[k], refine=True)[1]
    k = int(np.argmax(up))
    mu_up = float(up[k])
    mu_lo = float(np.max(bounds[:, 0]))

    def mu_at(x: float, refine: bool = False) -> float:
        return mu_bounds(_sensitivity(io, np.array([x]))[0] + shift * np.eye(io.nv),
                         refine=refine)[1]

    wk, _ = _refine_peak(mu_at, w, k)  # the peak located on the Perron-scaled bound,
    mu_up = max(mu_up, mu_at(wk, refine=True))  # the D scaling minimised there
    Sk = _sensitivity(io, np.array([wk]))[0] + shift * np.eye(io.nv)
    mu_lo = max(mu_lo, mu_bounds(Sk)[0])  # the lower bound at the refined peak too
    alpha = 1.0 / mu_up if mu_up > 0 else math.inf
    gmin, gmax, dgm, dpm = disk_gain_phase(alpha, skew)
    multi = {"alpha": alpha, "alpha_upper": 1.0 / mu_lo if mu_lo > 0 else math.inf,
             "gain_margin_db": dgm, "phase_margin_deg": dpm, "gamma": [gmin, gmax],
             "peak_hz": wk / (2 * math.pi),
             "method": ("mu upper bound by D scaling (Perron start, Nelder-Mead refined at "
                        "the worst frequencies): slycot's AB13MD is not installed")}
    return {"closed_loop_stable": stable, "skew": skew, "loops": loops, "multiloop": multi}


def format_disk(d: dict[str, Any]) -> str:
    """'disk: all at once alpha 0.12 (+-1.1 dB, 6.9 deg); per joint 0.3 | 0.5 ...'."""
    m = d["multiloop"]
    per = " | ".join(f"{x['alpha']:.3g}" for x in d["loops"])
    return (f"disk margins{'' if d['closed_loop_stable'] else ' (closed loop UNSTABLE)'}: "
            f"all joints at once alpha {m['alpha']:.3g} (gain {m['gain_margin_db']:.3g} dB, "
            f"phase {m['phase_margin_deg']:.3g} deg); one joint at a time alpha {per}")
