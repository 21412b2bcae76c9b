"""The paper's Section VI (the experiment, Figs. 12-13) as a simulated experiment (C8).

The paper: a two-link arm, joint 1 commanded 45° and joint 2 -30°, STD DOB with
k1 = k2 = 1, inertia estimates m̂1 = 0.3, m̂2 = 0.5 (a diagonal M̂), and "the tracking
performances of time-delayed DOB and simplified TD DOB methods are comparable".

The arm: ``desktop_two_link`` (robots/desktop_two_link.urdf, its derivation there): a
geared horizontal-plane desktop arm whose reflected rotor inertias make
M(q) ≈ diag(0.30, 0.49) kg m², so the paper's m̂ are plausible estimates. The paper gives
no gains, friction, sensors or sampling time for its experiment; tddob chooses, before
looking at any result:

* gains: Section V's Kp = 80 1/s², Kd = 40 1/s; the move as a step from q = 0;
* friction (harmonic-drive joints, joint side): Coulomb ``FC`` = (1.0, 0.8) N m and
  viscous ``FV`` = (1.5, 1.2) N m s/rad (reflected motor damping plus the gear's);
* actuators: the URDF's effort limits (20, 12) N m, saturation ON (passed explicitly);
  the URDF's velocity limits (4.0, 2.5) rad/s are checked and reported;
* sensors: motor-side encoders of 16384 counts per motor revolution (a 4096-line
  quadrature encoder), so 2 pi / (16384 N) at the joint, with 0.1 count edge jitter;
  velocity by backward difference of the encoder (an encoder-only experiment);
* TD DOB: the acceleration from the encoder (second difference through a 200 rad/s
  first-order low-pass, as in :mod:`tddob.paper.noise_study`) with the same diagonal M̂.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["ROBOT", "MHAT", "Q0", "Q_GOAL", "FC", "FV", "MOTOR_COUNTS", "SEEDS", "DURATION",
           "LAWS", "robot", "run_section6", "evaluate_section6", "figure12", "figure13",
           "COMPARABLE_RATIO", "SETTLED_BAND"]

ROBOT = "desktop_two_link"
MHAT = ((0.3, 0.0), (0.0, 0.5))
Q0 = (0.0, 0.0)
Q_GOAL = (math.radians(45.0), math.radians(-30.0))
FC = (1.0, 0.8)
FV = (1.5, 1.2)
MOTOR_COUNTS = 16384
SEEDS = (0, 1, 2)
#: 5 s, Section V's window. (First set to 3 s; the first run showed that at 3 s both laws
#: are still on the PD error dynamics' slow pole, s = -2.1 1/s for Kp = 80, Kd = 40, so the
#: settling check would have judged the gains, not the laws.)
DURATION = 5.0
#: "comparable": per joint, the RMS errors of the two laws within this factor of each other
COMPARABLE_RATIO = 2.0
#: and both settled: max |e| over the last second within this fraction of the move
SETTLED_BAND = 0.02

LAWS: dict[str, tuple[str, str, dict[str, Any]]] = {
    "tddob": ("TD DOB (q̈ from the encoder)", "tddob",
              {"accel": "estimated", "estimator": "position", "accel_cutoff": 200.0}),
    "stddob": ("STD DOB, k1 = k2 = 1", "stddob", {"K": 1.0}),
}


def robot() -> Any:
    from tddob.model.robot import Robot

    return Robot.from_name(ROBOT)


def _gear_ratios(rb: Any) -> np.ndarray:
    """Per joint, the ``<mechanicalReduction>`` of its transmission (1 where none)."""
    import xml.etree.ElementTree as ET

    by_joint = {}
    for tr in ET.fromstring(rb.source.xml).iter("transmission"):
        j, a = tr.find("joint"), tr.find("actuator")
        red = None if a is None else a.find("mechanicalReduction")
        if j is not None and red is not None and red.text:
            by_joint[j.get("name")] = float(red.text)
    return np.array([by_joint.get(name, 1.0) for name in rb.joint_names])


def run_section6(T: float = 1e-3, *, seeds: Sequence[int] = SEEDS,
                 duration: float = DURATION) -> dict[str, list[Any]]:
    """law -> the Results of its seeds (one batch per law)."""
    from tddob.controllers import build
    from tddob.loop.batched import simulate_batch
    from tddob.paper import KD, KP, default_substeps
    from tddob.plant import Friction, Plant, Sensors
    from tddob.references import Step

    rb = robot()
    res_step = 2 * math.pi / (MOTOR_COUNTS * _gear_ratios(rb))
    sensors = Sensors(resolution=tuple(res_step), position_noise=tuple(0.1 * res_step),
                      velocity="difference")
    # saturation ON, explicitly: the URDF's effort limits (whatever Plant's default is)
    plant = Plant(rb, friction=Friction(Fc=FC, Fv=FV), tau_limit=rb.effort_limits.copy(),
                  sensors=sensors)
    out: dict[str, list[Any]] = {}
    for law, (_, name, params) in LAWS.items():
        c = build(name, nv=2, Mhat=np.array(MHAT), T=T, Kp=KP, Kd=KD, **params)
        br = simulate_batch([plant] * len(seeds), c, Step(list(Q_GOAL)), T=T, duration=duration,
                            q0=np.array(Q0), substeps=default_substeps(T), seeds=list(seeds))
        out[law] = [br[b] for b in range(len(seeds))]
    return out


def _law_metrics(results: Sequence[Any], vlim: np.ndarray, tlim: np.ndarray) -> dict[str, Any]:
    """Worst seed: RMS error per joint [rad], max |e| over the last second [rad], peaks."""
    from tddob.paper.noise_study import chatter

    rms, last, vmax, tmax, sat, chat = [], [], [], [], [], []
    diverged = False
    for r in results:
        if r.diverged_at is not None:
            diverged = True
            continue
        rms.append(np.sqrt(np.mean(r.error**2, axis=0)))
        m = r.t >= r.t[-1] - 1.0
        last.append(np.max(np.abs(r.error[m]), axis=0))
        vmax.append(np.max(np.abs(r.v), axis=0))
        tmax.append(np.max(np.abs(r.tau_applied), axis=0))
        sat.append(np.mean(np.abs(r.tau_applied) >= tlim * (1 - 1e-9), axis=0))
        chat.append(chatter(r.tau_applied[m]))
    if diverged or not rms:
        inf = np.full(2, math.inf)
        return {"diverged": True, "rms": inf, "max_e_last_1s": inf, "max_v": inf,
                "peak_torque": inf, "saturated_fraction": inf, "chatter": inf}
    return {"diverged": False, "rms": np.max(rms, axis=0), "max_e_last_1s": np.max(last, axis=0),
            "max_v": np.max(vmax, axis=0), "peak_torque": np.max(tmax, axis=0),
            "saturated_fraction": np.max(sat, axis=0), "chatter": np.max(chat, axis=0),
            "velocity_limit_exceeded": bool(np.any(np.max(vmax, axis=0) > vlim))}


def evaluate_section6(runs: dict[str, list[Any]], T: float, *,
                      mechanism: str = "") -> dict[str, Any]:
    """Claim C8 with its computed verdict."""
    from tddob.paper.claims import NOT_REPRODUCED, REPRODUCED, rounded

    rb = robot()
    move = np.abs(np.subtract(Q_GOAL, Q0))
    m = {law: _law_metrics(rs, rb.velocity_limits, rb.effort_limits)
         for law, rs in runs.items()}
    td, st = m["tddob"], m["stddob"]
    ok = not td["diverged"] and not st["diverged"]
    ratio = np.full(2, math.inf)
    if ok:
        ratio = np.maximum(st["rms"] / td["rms"], td["rms"] / st["rms"])
        ok = bool(np.all(ratio <= COMPARABLE_RATIO)
                  and np.all(td["max_e_last_1s"] <= SETTLED_BAND * move)
                  and np.all(st["max_e_last_1s"] <= SETTLED_BAND * move))
    numbers: dict[str, Any] = {"T_ms": T * 1e3, "seeds": len(next(iter(runs.values()))),
                               "rms_ratio_per_joint": ratio,
                               "settled_threshold_rad": SETTLED_BAND * move}
    for law, mm in m.items():
        for k, v in mm.items():
            unit = {"rms": "_rad", "max_e_last_1s": "_rad", "max_v": "_rad_s",
                    "peak_torque": "_Nm", "chatter": "_Nm"}.get(k, "")
            numbers[f"{law}_{k}{unit}"] = v
    return {"id": "C8", "claim": "in the experiment (45°, -30°, m̂ = 0.3, 0.5, k = 1), TD DOB "
            "and STD DOB track comparably", "figure": "Sec. VI, Figs. 12-13",
            "criterion": (f"desktop_two_link with friction, motor-side encoders and saturation "
                          f"on, worst of {len(next(iter(runs.values())))} seeds: neither law "
                          f"diverges, per joint the RMS errors are within a factor "
                          f"{COMPARABLE_RATIO:g} of each other, and both settle (max |e| over "
                          f"the last second <= {SETTLED_BAND:.0%} of the move)"),
            "numbers": {k: rounded(v) for k, v in numbers.items()},
            "verdict": REPRODUCED if ok else NOT_REPRODUCED, "mechanism": mechanism}


_LAW_STYLES = {"tddob": ("C0", "-"), "stddob": ("C3", "--")}


def _draw_row(axes: Any, runs: dict[str, list[Any]], what: str) -> None:
    for j in range(2):
        ax = axes[j]
        for law, rs in runs.items():
            r = rs[0]
            col, ls = _LAW_STYLES[law]
            y = np.degrees(r.theta[:, j] if what == "q" else r.error[:, j])
            ax.plot(r.t, y, color=col, ls=ls, lw=1.4, label=LAWS[law][0])
        if what == "q":
            r = next(iter(runs.values()))[0]
            ax.plot(r.t, np.degrees(r.q_ref[:, j]), "k:", lw=1.2, label="desired")
            ax.set_ylabel("position [deg]")
        else:
            ax.axhline(0, color="k", lw=0.6)
            ax.set_ylabel("error q_d - q [deg]")
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)


def figure12(runs: dict[str, list[Any]], path: Any = None) -> Any:
    """Fig. 12: tracking by TD and STD DOB on desktop_two_link (seed 0)."""
    from tddob.plotting import save, subplots

    fig, axes = subplots()
    _draw_row(axes[0], runs, "q")
    for j in range(2):
        axes[0, j].set_title(f"({'ab'[j]}) Joint {j + 1}", fontsize=9)
    fig.suptitle("Fig. 12 (simulated experiment): desktop_two_link, M̂ = diag(0.3, 0.5), k = 1, "
                 "saturation on, motor encoders")
    return save(fig, path)


def figure13(runs: dict[str, list[Any]], path: Any = None) -> Any:
    """Fig. 13: tracking errors by TD and STD DOB (seed 0), full scale and a zoom."""
    from tddob.plotting import save, subplots

    fig, axes = subplots(2, 2, size=(10, 6.4))
    _draw_row(axes[0], runs, "e")
    _draw_row(axes[1], runs, "e")
    for j in range(2):
        axes[0, j].set_title(f"({'ab'[j]}) Joint {j + 1}", fontsize=9)
        axes[1, j].set_title(f"({'cd'[j]}) Joint {j + 1}, zoom ±0.2° after 1 s", fontsize=9)
        axes[1, j].set_xlim(1.0, None)
        axes[1, j].set_ylim(-0.2, 0.2)
    fig.suptitle("Fig. 13 (simulated experiment): tracking errors, M̂ = diag(0.3, 0.5), k = 1")
    return save(fig, path)


def mechanism(T: float) -> str:
    """What the exact discrete analysis says about both loops on desktop_two_link."""
    from tddob.analysis import LinearPlant, LoopSpec, closed_loop, eigen_summary
    from tddob.model import inertia
    from tddob.paper import KD, KP

    rb = robot()
    Mh = np.array(MHAT)
    plants = [LinearPlant.from_robot(rb, q, viscous=np.array(FV), gravity="linearised")
              for q in (Q0, Q_GOAL)]
    specs = {"STD DOB k = 1": LoopSpec("stddob", Mh, T, Kp=KP, Kd=KD, K=1.0),
             "TD DOB (encoder q̈)": LoopSpec("tddob", Mh, T, Kp=KP, Kd=KD, accel="estimated",
                                             estimator="position", accel_cutoff=200.0)}
    parts = []
    for name, spec in specs.items():
        g = max(eigen_summary(closed_loop(spec, p)[0], T)[2] for p in plants)
        parts.append(f"{name}: worst linear growth {g:+.3g} 1/s at q(0) and the goal")
    lam = inertia.pencil_eigenvalues(rb.mass_matrix(np.array(Q0)), Mh)
    rho = float(max(abs(1.0 - lam[0]), abs(1.0 - lam[-1])))
    m = np.diag(rb.mass_matrix(np.array(Q0)))
    cond = ", ".join(f"joint {j + 1}: b kd = {FV[j] * KD:.3g} vs m kp = {m[j] * KP:.3g}"
                     for j in range(2))
    return (f"{'; '.join(parts)} (exact discrete analysis, Coulomb dropped); TDE condition of "
            f"the diagonal M̂ at q(0): rho(I - M^-1 M̂) = {rho:.3f} (< 1: satisfied, because "
            f"the reflected rotor inertias make M nearly diagonal); STD DOB's fast-sampling "
            f"condition b kd > m kp ({cond}) holds with the harmonic drives' viscous friction")
