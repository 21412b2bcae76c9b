"""What the linear growth rate does not say: STD DOB's large-amplitude behaviour.

The exact discrete analysis gives the undamped STD DOB on the paper's arm a growth rate
of about +0.63 1/s. That is the small-signal story. A run says what happens next:

* ``limit_cycle``: the paper's 20 s STD DOB k = 1 run (no actuator limit, as Section V),
  its error envelope (max |e| over the joints per 0.1 s), the growth rate fitted in the
  linear regime (envelope between 1e-4 rad and 0.1 rad), and over the last 5 s the
  amplitude, the dominant frequency and the largest |q̇| against the URDF's velocity limit.
* ``variants``: the same run without Coulomb friction (does friction bound the cycle?)
  and with the URDF's effort limits saturating the torque (what a real actuator does).
* ``sticking``: the same controller started at rest 1e-3 rad off the goal, with gravity
  off (so that the only torque at rest is the controller's), once with the paper's
  friction eq. (22) and once with its viscous part only: Coulomb friction (5 N m) holds
  a small perturbation still while the accumulator's increments stay below it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tddob.paper import runs
from tddob.plotting import bin_max

__all__ = ["envelope", "fit_growth", "limit_cycle", "variant_runs", "sticking_runs",
           "figure_large_amplitude"]

BIN = 0.1  # s


def envelope(result: Any, bin_s: float = BIN) -> tuple[np.ndarray, np.ndarray]:
    """(t_bin [s], max over joints of |e| in each bin [rad])."""
    return bin_max(result.t, np.max(np.abs(result.error), axis=1), bin_s)


def fit_growth(t: np.ndarray, env: np.ndarray, lo: float = 1e-4, hi: float = 0.1,
               t_from: float = 1.0) -> float:
    """Slope of ln(envelope) [1/s] from the envelope's minimum after ``t_from`` until it
    first leaves [lo, hi] upwards (the linear regime); NaN if fewer than 5 bins qualify."""
    after = np.where((t >= t_from) & np.isfinite(env))[0]
    if after.size == 0:
        return math.nan
    start = int(after[np.argmin(env[after])])
    keep = []
    for ti, x in zip(t[start:], env[start:], strict=True):
        if not math.isfinite(x):
            continue
        if x > hi:
            break
        if x >= lo:
            keep.append((ti, x))
    if len(keep) < 5:
        return math.nan
    tt, xx = np.array(keep).T
    return float(np.polyfit(tt, np.log(xx), 1)[0])


def limit_cycle(result: Any, velocity_limit: np.ndarray, last: float = 5.0) -> dict[str, Any]:
    """The large-amplitude numbers of a long run (see the module docstring)."""
    t, env = envelope(result)
    m = result.t >= result.t[-1] - last
    e = result.error[m]
    j = int(np.argmax(np.max(np.abs(e), axis=0)))
    x = e[:, j] - np.mean(e[:, j])
    spec = np.abs(np.fft.rfft(x))
    freqs = np.fft.rfftfreq(x.size, d=float(np.median(np.diff(result.t[m]))))
    vmax = np.max(np.abs(result.v[m]), axis=0)
    return {"fitted_growth_per_s": fit_growth(t, env),
            "amplitude_last_5s_rad": float(np.max(np.abs(e))),
            "min_envelope_last_5s_rad": float(np.nanmin(env[t >= t[-1] - last])),
            "frequency_Hz": float(freqs[1 + int(np.argmax(spec[1:]))]) if x.size > 2 else math.nan,
            "max_abs_v_last_5s_rad_s": vmax.tolist(),
            "peak_torque_last_5s_Nm": np.max(np.abs(result.tau_applied[m]), axis=0).tolist(),
            "velocity_limit_rad_s": np.asarray(velocity_limit).tolist(),
            "velocity_limit_exceeded": bool(np.any(vmax > velocity_limit)),
            "diverged_at": result.diverged_at}


def variant_runs(T: float = 1e-3, duration: float = 20.0) -> dict[str, Any]:
    """The paper's STD DOB k = 1 run without Coulomb friction, and with saturation on."""
    robot = runs.paper_robot()
    out = {}
    for key, fc, lim in (("no_coulomb", 0.0, None), ("saturated", runs.FC, "urdf")):
        from tddob.loop import simulate
        from tddob.plant import Friction, Plant
        from tddob.references import Step

        run = next(r for r in runs.RUNS if r.key == "stddob_k1")
        res = simulate(Plant(robot, friction=Friction(Fc=fc, Fv=runs.FV), tau_limit=lim),
                       runs.build_run(run, robot, T), Step(list(runs.Q_GOAL)), T=T,
                       duration=duration, q0=np.array(runs.Q0),
                       substeps=runs.default_substeps(T), seed=0)
        out[key] = limit_cycle(res, robot.velocity_limits)
    return out


def sticking_runs(T: float = 1e-3, duration: float = 10.0, offset: float = 1e-3) -> dict[str, Any]:
    """STD DOB k = 1 from rest at goal + offset, gravity off: with and without Coulomb."""
    import pinocchio as pin

    from tddob.loop import simulate
    from tddob.model.robot import Robot
    from tddob.plant import Friction, Plant
    from tddob.references import Step

    base = runs.paper_robot()
    model = pin.Model(base.model)
    model.gravity = pin.Motion.Zero()
    robot = Robot(model, name=base.name, source=base.source, variant="gravity off")
    run = next(r for r in runs.RUNS if r.key == "stddob_k1")
    out: dict[str, Any] = {}
    for key, fc in (("coulomb", runs.FC), ("viscous_only", 0.0)):
        plant = Plant(robot, friction=Friction(Fc=fc, Fv=runs.FV), tau_limit=None)
        ctrl = runs.build_run(run, robot, T)
        res = simulate(plant, ctrl, Step(list(runs.Q_GOAL)), T=T, duration=duration,
                       q0=np.array(runs.Q_GOAL) + offset, substeps=runs.default_substeps(T),
                       seed=0)
        t, env = envelope(res)
        out[key] = {"result": res, "fitted_growth_per_s": fit_growth(t, env, lo=1e-6, t_from=0.5),
                    "max_e_last_5s_rad": float(np.nanmax(env[t >= duration - 5.0])),
                    "max_abs_tau_last_5s_Nm": float(np.max(np.abs(
                        res.tau_applied[res.t >= res.t[-1] - 5.0]))),
                    "e_end_rad": float(env[-1]), "diverged_at": res.diverged_at}
    return out


def figure_large_amplitude(long_run: Any, sticking: dict[str, Any], linear_growth: float,
                           path: Any = None) -> Any:
    """Envelopes on a log scale with the linear prediction e^(growth t)."""
    from tddob.plotting import save, subplots

    fig, axes = subplots()
    ax = axes[0, 0]
    t, env = envelope(long_run)
    ax.semilogy(t, env, "C3-", lw=1.4, label="STD DOB k = 1, paper's run (max |e| per 0.1 s)")
    k = int(np.nanargmin(np.where(t >= 1.0, env, np.nan)))
    if k < env.size and math.isfinite(env[k]):
        ax.semilogy(t, env[k] * np.exp(linear_growth * (t - t[k])), "k--", lw=1,
                    label=f"linear analysis, growth {linear_growth:+.2f} 1/s")
    ax.set_ylim(1e-5, 10)
    ax.set_title("(a) growth, then a limit cycle (no actuator limit)", fontsize=9)
    ax = axes[0, 1]
    for key, style, label in (("coulomb", "C0-", "friction eq. (22): 5 sgn(q̇) + 3 q̇"),
                              ("viscous_only", "C1--", "viscous only: 3 q̇")):
        t, env = envelope(sticking[key]["result"])
        ax.semilogy(t, env, style, lw=1.4, label=label)
    ax.set_title("(b) 1e-3 rad off the goal, at rest, gravity off", fontsize=9)
    for ax in axes[0]:
        ax.set_xlabel("time [s]")
        ax.set_ylabel("max |e| over joints [rad]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.suptitle("STD DOB k = 1, M̂ eq. (24): the large-amplitude behaviour behind the linear rate")
    return save(fig, path)
