"""Limit cycles predicted: describing functions of torque saturation and Coulomb friction.

The sampled loop of :mod:`tddob.analysis.loops` is linear; a real arm has two common
static nonlinearities a describing function (DF) replaces by an amplitude-dependent gain:

* **torque saturation** at the plant's input, tau_in = sat(tau_cmd): with tau_cmd,j a
  sinusoid of amplitude a_j, its first harmonic is N_s(a_j / limit_j) tau_cmd,j
  (python-control's ``saturation_nonlinearity``: 1 below the limit, falling as the
  amplitude grows);
* **Coulomb friction** -Fc sgn(q̇): with q̇_j of amplitude V_j its first harmonic is
  -(4 Fc / (pi V_j)) q̇_j, a viscous term that fades with the amplitude
  (python-control's ``relay_hysteresis_nonlinearity`` with no hysteresis).

Harmonic balance, multivariable: for an amplitude A (the largest joint's position
amplitude) the loop is closed with these equivalent gains (the actuator gains diag(N_s)
on the loop broken at the torque input, the plant's viscous matrix plus diag(4 Fc /
(pi V))), the amplitudes a_j, V_j taken from the loop's own dominant mode (its
eigenvector scaled so that max_j |y_j| = A; iterated to a fixed point). A limit cycle is
an amplitude at which that dominant mode sits on the unit circle (rho(A) = 1), at the
mode's frequency; it is *stable* (an attractor) when rho falls through 1 as A grows
(smaller oscillations grow into it, larger ones shrink), *unstable* (a threshold) when
rho rises through 1. For a SISO loop this is the classical condition L(e^{jwT}) =
-1 / N(A); the DF holds where the loop filters the harmonics (here the mode is well
below Nyquist).

What the DF does not see: the arm's own geometric nonlinearity (M(q), Coriolis and
centrifugal torques at large swings), which the linearisation about one configuration
drops. :func:`limit_cycles` says "none predicted" when no crossing exists.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.analysis.loops import LinearPlant

__all__ = ["limit_cycles", "equivalent_loop", "swing_plant", "format_cycles", "plot_cycles"]


class _BiasedSaturation:
    """The first-harmonic gain of sat(bias + a sin theta) (a torque limit the static
    torque, e.g. gravity's, already loads): (1 / (pi a)) int sat(.) sin theta dtheta by
    quadrature. python-control's ``saturation_nonlinearity`` has no bias; with bias 0
    this is its describing function (tested)."""

    _th = np.linspace(0.0, 2 * math.pi, 512, endpoint=False)

    def __init__(self, limit: float, bias: float) -> None:
        self.limit, self.bias = float(limit), float(bias)

    def describing_function(self, a: float) -> float:
        if a <= 0:
            return 1.0 if abs(self.bias) < self.limit else 0.0
        x = np.clip(self.bias + a * np.sin(self._th), -self.limit, self.limit)
        return float(2.0 * np.mean(x * np.sin(self._th)) / a)


def _dfs(tau_limit: np.ndarray | None, coulomb: np.ndarray | None,
         bias: np.ndarray | None = None) -> tuple[list[Any] | None, list[Any] | None]:
    import control

    if tau_limit is not None and bias is not None and np.any(bias):
        sat: list[Any] | None = [_BiasedSaturation(x, b) for x, b in zip(tau_limit, bias,
                                                                          strict=True)]
    else:
        sat = None if tau_limit is None else [control.saturation_nonlinearity(float(x))
                                              for x in tau_limit]
    cou = None if coulomb is None else [control.relay_hysteresis_nonlinearity(float(x), 0.0)
                                        for x in coulomb]
    return sat, cou


def equivalent_loop(spec: Any, plant: LinearPlant, N: np.ndarray, b_extra: np.ndarray,
                    io: Any = None) -> tuple[np.ndarray, Any]:
    """(closed-loop matrix, LoopIO) with actuator gains diag(N) and viscous + diag(b_extra).

    The gain sits where a torque limit does: between the command and the plant, and the
    law's memory takes the *applied* torque as the controllers do (its E input, e.g. the
    STD DOB's anti-windup ``applied``; a law whose memory takes its own raw command has
    E = 0 and sees no difference). The loop broken at the torque input
    (``LoopIO.A_open``) feeds E the command instead; the correction is E (N - I) tau_cmd.
    """
    from tddob.analysis.frequency import loop_io

    if io is None:  # (``io``: the loop of this plant and spec, built already)
        p = plant if not np.any(b_extra) else replace(plant, B=plant.B + np.diag(b_extra))
        io = loop_io(spec, p)
    n = io.nv
    Nd = np.diag(N)
    W = np.linalg.solve(np.eye(n) - io.D_open @ Nd, io.C_open)
    A = io.A_open + io.B_open @ Nd @ W
    E = np.asarray(io.law.E, dtype=float)
    rows = slice(2 * n, 2 * n + E.shape[0])
    A[rows] += E @ (Nd - np.eye(n)) @ W
    return A, io


def _mode(A: np.ndarray, io: Any, N: np.ndarray, near: complex | None = None
          ) -> tuple[complex, np.ndarray, np.ndarray, np.ndarray]:
    """(dominant eigenvalue, |y| shape normalised to max 1, (|tau_cmd|, |v|) per unit max
    |y|, the complex y shape with the largest joint's phase 0) of the closed loop A (the
    upper-half-plane member of a complex pair; with ``near``, the eigenvalue nearest it:
    the oscillation is followed as the gains change, not whichever mode is largest)."""
    lam, X = np.linalg.eig(A)
    mod = np.abs(lam)
    order = np.lexsort((-lam.imag, -np.round(mod, 12)))
    k = int(order[0]) if near is None else int(np.argmin(np.abs(lam - near)))
    x = X[:, k]
    n = io.nv
    y, v = x[:n], x[n:2 * n]
    tau = np.linalg.solve(np.eye(n) - io.D_open @ np.diag(N), io.C_open @ x)
    s = float(np.max(np.abs(y))) or 1.0
    ref = y[int(np.argmax(np.abs(y)))]
    Y = y / ref if abs(ref) > 0 else y
    return (complex(lam[k]), np.abs(y) / s, np.vstack([np.abs(tau) / s, np.abs(v) / s]), Y)


#: quadrature points over one period of the swing (the geometric describing function)
_THETA = np.linspace(0.0, 2 * math.pi, 24, endpoint=False)


def swing_plant(robot: Any, plant: LinearPlant, Y: np.ndarray, amp: float) -> LinearPlant:
    """The plant with the first-harmonic equivalents of M(q) and dG/dq(q) over the swing
    q(theta) = q0 + amp Re(Y e^{j theta}) (Y: the mode's complex position shape, max |Y_j|
    = 1, the largest joint's phase 0): M_eq = (1/pi) int M(q(theta)) sin^2 theta dtheta
    (the first harmonic of M(q) q̈ along the largest joint's motion), Kg_eq likewise
    (zero when the plant's gravity is compensated). Coriolis and centrifugal torques,
    quadratic in q̇, feed mostly the bias and the second harmonic and are left out."""
    from tddob.analysis.loops import gravity_stiffness

    q0 = np.asarray(plant.q0, dtype=float)
    grav = bool(np.any(plant.Kg))
    w = np.sin(_THETA) ** 2
    w = w / w.sum()
    M = np.zeros_like(plant.M)
    K = np.zeros_like(plant.M)
    for th, wt in zip(_THETA, w, strict=True):
        q = q0 + amp * np.real(Y * np.exp(1j * th))
        M += wt * robot.mass_matrix(robot.configuration(q))
        if grav:
            K += wt * gravity_stiffness(robot, q)
    return replace(plant, M=0.5 * (M + M.T), Kg=K if grav else plant.Kg)


def _rho_at(spec: Any, plant: LinearPlant, amp: float, sat: Any, cou: Any,
            iters: int = 12, robot: Any = None, start: complex | None = None
            ) -> tuple[float, float, np.ndarray]:
    """(|lambda| of the oscillating mode, its frequency [Hz], per-joint position
    amplitudes) at amplitude ``amp``: the mode of the linear loop (its dominant one),
    followed by continuity while the equivalent gains are iterated to a fixed point
    (half steps: the gains and the mode shape depend on each other)."""
    n = plant.nv
    N = np.ones(n)
    b = np.zeros(n)
    A, io = equivalent_loop(spec, plant, N, b)
    lam, yshape, other, Y = _mode(A, io, N, near=start)
    for _ in range(iters):
        a_tau, V = amp * other[0], amp * other[1]
        N1 = np.array([1.0 if sat is None else float(np.real(sat[j].describing_function(
            max(a_tau[j], 1e-300)))) for j in range(n)])
        b1 = np.array([0.0 if cou is None else float(np.real(cou[j].describing_function(
            max(V[j], 1e-300)))) for j in range(n)])
        b1 = np.minimum(b1, 1e12)  # V -> 0: stuck (an enormous damping, finite)
        if np.allclose(N1, N, rtol=1e-9, atol=1e-12) and np.allclose(b1, b, rtol=1e-9):
            break
        N, b = 0.5 * (N + N1), 0.5 * (b + b1)
        p = plant if robot is None else swing_plant(robot, plant, Y, amp)
        same = cou is None and robot is None  # only the actuator gains change
        A, io = equivalent_loop(spec, p, N, b, io=io if same else None)
        lam, yshape, other, Y = _mode(A, io, N, near=lam)
    T = io.T
    return abs(lam), abs(math.atan2(lam.imag, lam.real)) / (2 * math.pi * T), amp * yshape


def limit_cycles(spec: Any, plant: LinearPlant, *, tau_limit: Any = None,
                 coulomb: Any = None, robot: Any = None,
                 tau_bias: Any = None, amplitudes: Any = None,
                 max_modes: int = 3) -> dict[str, Any]:
    """The limit cycles saturation and Coulomb friction predict (see the module).

    Args:
        spec: a LoopSpec (or a controller); plant: the linearised plant (its viscous
            friction B in it).
        tau_limit: (nv,) or scalar torque limits [N m], or None (no saturation).
        coulomb: (nv,) or scalar Coulomb friction Fc [N m], or None.
        tau_bias: (nv,) the static torque the actuators hold at the configuration [N m]
            (e.g. gravity, ``robot.gravity``), so that a limit is reached on one side
            first (the saturation's describing function with a bias); None: zero.
        robot: the Robot the plant was linearised from (about ``plant.q0``): also the
            geometric describing function, M(q) and dG/dq over the swing
            (:func:`swing_plant`); None: the plant's M and Kg at every amplitude.
        amplitudes: position amplitudes [rad] scanned (default 1e-6 .. 3, log-spaced;
            with saturation, finer from the amplitude at which the mode's torque reaches
            a limit).
        max_modes: the oscillating modes followed (each of the linear loop's unstable or
            nearly unstable ones, largest first), each scanned on its own.

    Returns:
        ``{"cycles": [{"amplitude_rad" (largest joint), "amplitudes_rad" (per joint),
        "frequency_hz", "stable", "mode_hz" (the linear mode it grew from)}...],
        "stable_cycle": the first stable one or None, "rho_small", "rho_large" (the first
        mode's rho at the smallest and largest amplitude), "scans": per mode {"mode_hz",
        "linear_rho", "amplitude", "rho", "frequency_hz"}, "verdict": one line}``.
    """
    from scipy.optimize import brentq

    n = plant.nv
    lim = None if tau_limit is None else val.joint_vector("tau_limit", tau_limit, n,
                                                          minimum=0.0, strict=True)
    fc = None if coulomb is None else val.joint_vector("coulomb", coulomb, n, minimum=0.0)
    bias = None if tau_bias is None else val.finite_array("tau_bias", tau_bias, (n,))
    if bias is not None and lim is not None and np.any(np.abs(bias) >= lim):
        from tddob.errors import ConfigError

        j = int(np.argmax(np.abs(bias) - lim))
        raise ConfigError(f"tau_bias: joint {j} needs {bias[j]:g} N m at rest, beyond its "
                          f"limit {lim[j]:g} N m (the arm cannot hold the configuration)")
    sat, cou = _dfs(lim, fc, bias)
    amps = (np.geomspace(1e-6, 3.0, 60) if amplitudes is None
            else val.finite_array("amplitudes", amplitudes))
    if amps.ndim != 1 or amps.size < 2 or np.any(amps <= 0):
        from tddob.errors import ConfigError

        raise ConfigError(f"amplitudes: expected >= 2 positive amplitudes [rad], got "
                          f"{np.asarray(amplitudes).tolist()}")
    if robot is not None and plant.q0 is None:
        from tddob.errors import ConfigError

        raise ConfigError("robot: the geometric describing function needs the plant's q0 "
                          "(LinearPlant.from_robot)")
    A0, io0 = equivalent_loop(spec, plant, np.ones(n), np.zeros(n))
    lam0 = np.linalg.eigvals(A0)
    # the oscillating modes that can hold a cycle: unstable or nearly so, largest first
    cand = sorted((x for x in lam0 if x.imag > 1e-9 and abs(x) >= 1.0 - 1e-3),
                  key=lambda x: -abs(x))[:max_modes]
    if not cand:
        cand = [max((x for x in lam0 if x.imag > 1e-9), key=abs, default=lam0[0])]
    cycles: list[dict[str, Any]] = []
    scans = []
    T = io0.T
    for mode in cand:
        grid = amps
        if lim is not None and amplitudes is None:  # resolve the onset of saturation finely
            tau_per_rad = _mode(A0, io0, np.ones(n), near=mode)[2][0]
            room = lim - (0.0 if bias is None else np.abs(bias))
            onset = float(np.min(room / np.maximum(tau_per_rad, 1e-300)))
            if 1e-6 < onset < 3.0:
                grid = np.unique(np.concatenate([amps, onset * np.geomspace(0.98, 1.5, 30)]))
        scan = [_rho_at(spec, plant, float(x), sat, cou, robot=robot, start=mode)
                for x in grid]
        r = np.array([v[0] for v in scan]) - 1.0
        mode_hz = abs(math.atan2(mode.imag, mode.real)) / (2 * math.pi * T)
        scans.append({"mode_hz": mode_hz, "linear_rho": float(abs(mode)),
                      "amplitude": grid.tolist(), "rho": (r + 1).tolist(),
                      "frequency_hz": [v[1] for v in scan]})
        for i in np.nonzero(np.sign(r[:-1]) * np.sign(r[1:]) < 0)[0]:
            def f(la: float, mode: complex = mode) -> float:
                return _rho_at(spec, plant, math.exp(la), sat, cou, robot=robot,
                               start=mode)[0] - 1.0

            la = brentq(f, math.log(grid[i]), math.log(grid[i + 1]), xtol=1e-6)
            rho, freq, per = _rho_at(spec, plant, math.exp(la), sat, cou, robot=robot,
                                     start=mode)
            cycles.append({"amplitude_rad": float(math.exp(la)),
                           "amplitudes_rad": per.tolist(), "frequency_hz": float(freq),
                           "stable": bool(r[i] > 0 > r[i + 1]), "mode_hz": mode_hz})
    r_first = np.array(scans[0]["rho"]) - 1.0
    r = r_first
    cycles.sort(key=lambda c: c["amplitude_rad"])
    stable = next((c for c in cycles if c["stable"]), None)
    if not cycles:
        word = ("none predicted: the loop is " + ("stable" if r[0] < 0 else "unstable") +
                " at every amplitude scanned")
    else:
        word = "; ".join(
            f"{'stable' if c['stable'] else 'unstable (a threshold)'} limit cycle at "
            f"{c['amplitude_rad']:.3g} rad, {c['frequency_hz']:.3g} Hz" for c in cycles)
        if stable is None and any(sc["rho"][-1] > 1 for sc in scans):
            word += "; beyond it the loop grows at every amplitude scanned (nothing bounds it)"
    return {"cycles": cycles, "stable_cycle": stable, "rho_small": float(r[0] + 1),
            "rho_large": float(r[-1] + 1), "scans": scans, "verdict": word}


def format_cycles(d: dict[str, Any]) -> str:
    """The prediction's one line."""
    return str(d["verdict"])


def plot_cycles(d: dict[str, Any], path: Any = None, *, title: str = "") -> Any:
    """|lambda| of each followed mode against the amplitude (log), rho = 1 drawn, the
    predicted cycles marked (filled: stable, open: unstable)."""
    from pathlib import Path

    from tddob.plotting import save, subplots

    fig, axes = subplots(1, 1, size=(6.4, 4.0))
    ax = axes[0, 0]
    for i, sc in enumerate(d["scans"]):
        ax.semilogx(sc["amplitude"], np.array(sc["rho"]) - 1.0, color=f"C{i}",
                    label=f"mode {sc['mode_hz']:.3g} Hz (linear rho {sc['linear_rho']:.6f})")
    for c in d["cycles"]:
        i = next((k for k, sc in enumerate(d["scans"]) if sc["mode_hz"] == c["mode_hz"]), 0)
        ax.plot(c["amplitude_rad"], 0.0, "o", ms=8, color=f"C{i}",
                mfc=f"C{i}" if c["stable"] else "none")
    ax.axhline(0.0, color="k", lw=0.7)
    ax.set_yscale("symlog", linthresh=1e-5)
    ax.set_xlabel("amplitude of the largest joint [rad]")
    ax.set_ylabel("|lambda| - 1 of the mode (> 0 grows)")
    ax.set_title(title or d["verdict"], fontsize=8, wrap=True)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    return save(fig, None if path is None else Path(path))
