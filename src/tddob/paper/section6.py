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

The criterion has teeth: each law must *track* (settle into 2 % of the move within
``SETTLE_MAX``, hold the steady band ``STEADY_BAND`` of the move over the last second, keep
its steady chatter below ``CHATTER_SHARE`` of the effort limit, stay within the velocity
limits) and the two must be comparable (RMS within ``COMPARABLE_RATIO``, settling times
within ``SETTLING_RATIO``). Plain PD is the negative control: it must fail (no integral
action, so Coulomb friction leaves a static error). The exact discrete analysis must call
both loops stable: a slow growth is invisible in a 5 s run. And since STD DOB's stability
rests on the assumed viscous friction (b kd > m kp), the verdict is recomputed over a range
of Fv (``FV_SCALES`` x the assumed), which gives the range over which it holds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["ROBOT", "MHAT", "Q0", "Q_GOAL", "FC", "FV", "MOTOR_COUNTS", "SEEDS", "DURATION",
           "LAWS", "robot", "run_section6", "run_fv_sweep", "evaluate_section6", "figure12",
           "figure13", "COMPARABLE_RATIO", "SETTLED_BAND", "STEADY_BAND", "SETTLE_MAX",
           "SETTLING_RATIO", "CHATTER_SHARE", "FV_SCALES", "linear_growth", "fv_boundary",
           "converged_substeps", "MAX_HALVINGS"]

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
#: the settling band (a fraction of the move) and the time by which a law must stay in it
SETTLED_BAND = 0.02
SETTLE_MAX = 3.0
#: and the settling times of the two laws within this factor of each other
SETTLING_RATIO = 1.5
#: a tracking law holds max |e| over the last second within this fraction of the move
STEADY_BAND = 0.005
#: and its chatter over the last second below this share of the effort limit
CHATTER_SHARE = 0.01
#: the viscous friction scales the verdict is recomputed at (x FV)
FV_SCALES = (0.5, 0.75, 1.0, 2.0, 4.0)
#: the plant-step refinement: at most this many halvings of h = T / default_substeps(T)
MAX_HALVINGS = 3

LAWS: dict[str, tuple[str, str, dict[str, Any]]] = {
    "tddob": ("TD DOB (q̈ from the encoder)", "tddob",
              {"accel": "estimated", "estimator": "position", "accel_cutoff": 200.0}),
    "stddob": ("STD DOB, k1 = k2 = 1", "stddob", {"K": 1.0}),
    "pd": ("PD (the negative control)", "pd", {}),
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


def _plant(rb: Any, fv_scale: float = 1.0) -> Any:
    """desktop_two_link's plant: friction (Fv scaled), motor-side encoders, saturation ON."""
    from tddob.plant import Friction, Plant, Sensors

    res_step = 2 * math.pi / (MOTOR_COUNTS * _gear_ratios(rb))
    sensors = Sensors(resolution=tuple(res_step), position_noise=tuple(0.1 * res_step),
                      velocity="difference")
    # saturation ON, explicitly: the URDF's effort limits (whatever Plant's default is)
    return Plant(rb, friction=Friction(Fc=FC, Fv=tuple(fv_scale * np.array(FV))),
                 tau_limit=rb.effort_limits.copy(), sensors=sensors)


def _batch(law: str, T: float, plants: Sequence[Any], seeds: Sequence[int], duration: float,
           substeps: int | None) -> list[Any]:
    from tddob.controllers import build
    from tddob.loop.batched import simulate_batch
    from tddob.paper import KD, KP, default_substeps
    from tddob.references import Step

    _, name, params = LAWS[law]
    c = build(name, nv=2, Mhat=np.array(MHAT), T=T, Kp=KP, Kd=KD, **params)
    br = simulate_batch(list(plants), c, Step(list(Q_GOAL)), T=T, duration=duration,
                        q0=np.array(Q0),
                        substeps=default_substeps(T) if substeps is None else substeps,
                        seeds=list(seeds))
    return [br[b] for b in range(len(plants))]


def run_section6(T: float = 1e-3, *, seeds: Sequence[int] = SEEDS,
                 duration: float = DURATION, laws: Sequence[str] = tuple(LAWS),
                 substeps: int | None = None) -> dict[str, list[Any]]:
    """law -> the Results of its seeds (one batch per law; "pd" is the negative control)."""
    rb = robot()
    plant = _plant(rb)
    return {law: _batch(law, T, [plant] * len(seeds), seeds, duration, substeps)
            for law in laws}


def run_fv_sweep(T: float = 1e-3, *, scales: Sequence[float] = FV_SCALES,
                 duration: float = DURATION,
                 substeps: int | None = None) -> dict[float, dict[str, Any]]:
    """scale -> law -> the seed-0 Result with viscous friction scale x FV (TD and STD DOB)."""
    rb = robot()
    plants = [_plant(rb, sc) for sc in scales]
    out: dict[float, dict[str, Any]] = {float(sc): {} for sc in scales}
    for law in ("tddob", "stddob"):
        for sc, r in zip(scales, _batch(law, T, plants, [0] * len(plants), duration, substeps),
                         strict=True):
            out[float(sc)][law] = r
    return out


def linear_growth(T: float, fv_scale: float = 1.0) -> dict[str, float]:
    """law -> the worst linear growth [1/s] at q(0) and the goal (exact discrete analysis,
    viscous friction fv_scale x FV, Coulomb dropped)."""
    from tddob.analysis import LinearPlant, LoopSpec, closed_loop, eigen_summary
    from tddob.paper import KD, KP

    rb = robot()
    Mh = np.array(MHAT)
    plants = [LinearPlant.from_robot(rb, q, viscous=fv_scale * np.array(FV),
                                     gravity="linearised") for q in (Q0, Q_GOAL)]
    specs = {"stddob": LoopSpec("stddob", Mh, T, Kp=KP, Kd=KD, K=1.0),
             "tddob": LoopSpec("tddob", Mh, T, Kp=KP, Kd=KD, accel="estimated",
                               estimator="position", accel_cutoff=200.0),
             "pd": LoopSpec("pd", Mh, T, Kp=KP, Kd=KD)}
    return {law: max(eigen_summary(closed_loop(spec, p)[0], T)[2] for p in plants)
            for law, spec in specs.items()}


def fv_boundary(T: float, lo: float = 0.01, hi: float = 1.0) -> float | None:
    """The viscous-friction scale below which STD DOB is linearly unstable (bisection on the
    analysis to 1e-4); None if it is stable at ``lo`` or unstable at ``hi``."""
    g_lo, g_hi = linear_growth(T, lo)["stddob"], linear_growth(T, hi)["stddob"]
    if g_lo < 0 or g_hi >= 0:
        return None
    while hi - lo > 1e-4:
        mid = 0.5 * (lo + hi)
        if linear_growth(T, mid)["stddob"] >= 0:
            lo = mid
        else:
            hi = mid
    return hi


def converged_substeps(T: float, *, n0: int | None = None,
                       max_halvings: int = MAX_HALVINGS,
                       duration: float = DURATION) -> dict[str, Any]:
    """The plant step at which the criterion's verdict has converged: TD and STD DOB (seed
    0) judged at n0 = default_substeps(T) sub-steps, then at 2 n0, 4 n0, ... until two
    successive steps agree (converged at the coarser of the two); ``converged`` False if no
    two agree within ``max_halvings``. ``history`` has each step's verdict and chatter."""
    from tddob.paper import default_substeps

    rb = robot()
    n = default_substeps(T) if n0 is None else int(n0)
    history: list[dict[str, Any]] = []
    for _ in range(max_halvings + 1):
        rs = run_section6(T, seeds=(0,), laws=("tddob", "stddob"), duration=duration,
                          substeps=n)
        m = {law: _law_metrics(r, rb.velocity_limits, rb.effort_limits) for law, r in rs.items()}
        h = _holds(m, rb.effort_limits, None)
        history.append({"substeps": n, "h_s": T / n, "holds": h["holds"],
                        "stddob_chatter_Nm": m["stddob"]["chatter"].tolist(),
                        "tddob_chatter_Nm": m["tddob"]["chatter"].tolist(),
                        "stddob_max_e_last_1s_rad": m["stddob"]["max_e_last_1s"].tolist()})
        if len(history) >= 2 and history[-1]["holds"] == history[-2]["holds"]:
            return {"substeps": history[-2]["substeps"], "converged": True, "history": history}
        n *= 2
    return {"substeps": history[-1]["substeps"], "converged": False, "history": history}


def _settling_time(r: Any, band: np.ndarray) -> np.ndarray:
    """Per joint, the first time after which |e| stays within ``band`` (inf if never)."""
    out = np.full(r.error.shape[1], math.inf)
    for j in range(r.error.shape[1]):
        outside = np.nonzero(np.abs(r.error[:, j]) > band[j])[0]
        if outside.size == 0:
            out[j] = float(r.t[0])
        elif outside[-1] < r.t.size - 1:
            out[j] = float(r.t[outside[-1] + 1])
    return out


def _law_metrics(results: Sequence[Any], vlim: np.ndarray, tlim: np.ndarray) -> dict[str, Any]:
    """Worst seed: RMS error per joint [rad], max |e| over the last second [rad], settling
    time into 2 % of the move [s], peaks, the last second's chatter [N m]."""
    from tddob.paper.noise_study import chatter

    move = np.abs(np.subtract(Q_GOAL, Q0))
    rms, last, vmax, tmax, sat, chat, st = [], [], [], [], [], [], []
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
        st.append(_settling_time(r, SETTLED_BAND * move))
    if diverged or not rms:
        inf = np.full(2, math.inf)
        return {"diverged": True, "rms": inf, "max_e_last_1s": inf, "settling_time": inf,
                "max_v": inf, "peak_torque": inf, "saturated_fraction": inf, "chatter": inf,
                "velocity_limit_exceeded": True}
    return {"diverged": False, "rms": np.max(rms, axis=0), "max_e_last_1s": np.max(last, axis=0),
            "settling_time": np.max(st, axis=0),
            "max_v": np.max(vmax, axis=0), "peak_torque": np.max(tmax, axis=0),
            "saturated_fraction": np.max(sat, axis=0), "chatter": np.max(chat, axis=0),
            "velocity_limit_exceeded": bool(np.any(np.max(vmax, axis=0) > vlim))}


def _tracks(m: dict[str, Any], tlim: np.ndarray) -> list[str]:
    """Why a law does not track ([] if it does): the criterion's four parts."""
    move = np.abs(np.subtract(Q_GOAL, Q0))
    why = []
    if m["diverged"]:
        return ["diverges"]
    if np.any(m["settling_time"] > SETTLE_MAX):
        why.append(f"does not settle into {SETTLED_BAND:.0%} of the move by {SETTLE_MAX:g} s")
    if np.any(m["max_e_last_1s"] > STEADY_BAND * move):
        why.append(f"leaves max |e| above {STEADY_BAND:.1%} of the move over the last second")
    if np.any(m["chatter"] > CHATTER_SHARE * np.asarray(tlim)):
        why.append(f"chatters above {CHATTER_SHARE:.0%} of the effort limit")
    if m["velocity_limit_exceeded"]:
        why.append("exceeds the velocity limit")
    return why


def _comparable(td: dict[str, Any], st: dict[str, Any]) -> tuple[bool, np.ndarray, np.ndarray]:
    if td["diverged"] or st["diverged"]:
        return False, np.full(2, math.inf), np.full(2, math.inf)
    ratio = np.maximum(st["rms"] / td["rms"], td["rms"] / st["rms"])
    sratio = np.maximum(st["settling_time"] / td["settling_time"],
                        td["settling_time"] / st["settling_time"])
    return (bool(np.all(ratio <= COMPARABLE_RATIO) and np.all(sratio <= SETTLING_RATIO)),
            ratio, sratio)


def _holds(m: dict[str, dict[str, Any]], tlim: np.ndarray,
           growth: dict[str, float] | None) -> dict[str, Any]:
    """The criterion on one set of metrics (TD DOB, STD DOB and, if run, PD)."""
    why = {law: _tracks(mm, tlim) for law, mm in m.items()}
    comp, ratio, sratio = _comparable(m["tddob"], m["stddob"])
    stable = None if growth is None else bool(growth["tddob"] < 0 and growth["stddob"] < 0)
    ok = (not why["tddob"] and not why["stddob"] and comp and stable is not False)
    return {"holds": ok, "why_not": why, "comparable": comp, "rms_ratio": ratio,
            "settling_ratio": sratio, "linearly_stable": stable}


def evaluate_section6(runs: dict[str, list[Any]], T: float, *, mechanism: str = "",
                      growth: dict[str, float] | None = None,
                      fv: dict[float, dict[str, Any]] | None = None,
                      fv_growth: dict[float, dict[str, float]] | None = None,
                      boundary: float | None = None,
                      convergence: dict[str, Any] | None = None) -> dict[str, Any]:
    """Claim C8 with its computed verdict.

    Args:
        runs: law -> Results of its seeds ("tddob", "stddob"; "pd", the negative control).
        growth: law -> the analysis' worst linear growth [1/s] at the assumed friction.
        fv, fv_growth: the same judged at other viscous-friction scales (scale -> law ->
            seed-0 Result; scale -> law -> growth).
        boundary: the scale below which STD DOB is linearly unstable (``fv_boundary``).
        convergence: :func:`converged_substeps` (the runs are at its ``substeps``).
    """
    from tddob.paper.claims import NOT_REPRODUCED, REPRODUCED, UNCONVERGED, rounded

    rb = robot()
    vlim, tlim = rb.velocity_limits, rb.effort_limits
    move = np.abs(np.subtract(Q_GOAL, Q0))
    m = {law: _law_metrics(rs, vlim, tlim) for law, rs in runs.items()}
    main = _holds({k: v for k, v in m.items() if k != "pd"}, tlim, growth)
    control = None
    if "pd" in m:  # plain PD against TD DOB, judged by the same criterion, must fail
        control = _holds({"tddob": m["tddob"], "stddob": m["pd"]}, tlim, None)
    ok = main["holds"] and (control is None or not control["holds"])
    verdict = REPRODUCED if ok else NOT_REPRODUCED
    if convergence is not None and not convergence["converged"]:
        verdict = UNCONVERGED
    n_seeds = len(next(iter(runs.values())))
    numbers: dict[str, Any] = {"T_ms": T * 1e3, "seeds": n_seeds,
                               "rms_ratio_per_joint": main["rms_ratio"],
                               "settling_ratio_per_joint": main["settling_ratio"],
                               "settled_threshold_rad": SETTLED_BAND * move,
                               "steady_band_rad": STEADY_BAND * move,
                               "chatter_bound_Nm": CHATTER_SHARE * np.asarray(tlim),
                               "tddob_tracks": not main["why_not"]["tddob"],
                               "stddob_tracks": not main["why_not"]["stddob"],
                               "why_not": {k: "; ".join(v) for k, v in main["why_not"].items()
                                           if v}}
    if growth is not None:
        numbers["linear_growth_per_s"] = dict(growth)
    if control is not None:
        numbers["pd_control_tracks"] = not control["why_not"]["stddob"]
        numbers["pd_control_why_not"] = "; ".join(control["why_not"]["stddob"])
        numbers["pd_control_rms_ratio_vs_tddob"] = control["rms_ratio"]
        numbers["pd_control_fails"] = not control["holds"]
    if convergence is not None:
        numbers["plant_substeps"] = convergence["substeps"]
        numbers["plant_step_converged"] = convergence["converged"]
        numbers["plant_step_check"] = convergence["history"]
    for law, mm in m.items():
        for k, v in mm.items():
            unit = {"rms": "_rad", "max_e_last_1s": "_rad", "max_v": "_rad_s",
                    "peak_torque": "_Nm", "chatter": "_Nm", "settling_time": "_s"}.get(k, "")
            numbers[f"{law}_{k}{unit}"] = v
    if fv:
        table = {}
        for sc in sorted(fv):
            ms = {law: _law_metrics([r], vlim, tlim) for law, r in fv[sc].items()}
            h = _holds(ms, tlim, None if fv_growth is None else fv_growth.get(sc))
            table[f"{sc:g}"] = {"Fv_Nm_s_rad": (sc * np.array(FV)).tolist(),
                                "holds": h["holds"],
                                "stddob_growth_per_s": None if fv_growth is None else
                                fv_growth[sc]["stddob"],
                                "why_not": "; ".join(f"{law}: {', '.join(w)}" for law, w in
                                                     h["why_not"].items() if w) or
                                ("" if h["holds"] else "not comparable" if
                                 h["linearly_stable"] is not False else
                                 "linearly unstable (the analysis)")}
        numbers["fv_scales"] = table
        scales = sorted(fv)
        held = [sc for sc in scales if table[f"{sc:g}"]["holds"]]
        if 1.0 in scales and table["1"]["holds"]:  # the contiguous range around the assumed
            i = scales.index(1.0)
            lo = hi = i
            while lo > 0 and table[f"{scales[lo - 1]:g}"]["holds"]:
                lo -= 1
            while hi < len(scales) - 1 and table[f"{scales[hi + 1]:g}"]["holds"]:
                hi += 1
            numbers["fv_range_held_scales"] = [scales[lo], scales[hi]]
        else:
            numbers["fv_range_held_scales"] = None
        numbers["fv_scales_held"] = held
    if boundary is not None:
        numbers["stddob_fv_stability_boundary_scale"] = boundary
        numbers["stddob_fv_stability_boundary_Nm_s_rad"] = (boundary * np.array(FV)).tolist()
    return {"id": "C8", "claim": "in the experiment (45°, -30°, m̂ = 0.3, 0.5, k = 1), TD DOB "
            "and STD DOB track comparably", "figure": "Sec. VI, Figs. 12-13",
            "criterion": (f"desktop_two_link with friction, motor-side encoders and saturation "
                          f"on, worst of {n_seeds} seeds: each law tracks (no divergence, "
                          f"settles into {SETTLED_BAND:.0%} of the move by {SETTLE_MAX:g} s, "
                          f"max |e| over the last second <= {STEADY_BAND:.1%} of the move, "
                          f"chatter over the last second <= {CHATTER_SHARE:.0%} of the effort "
                          "limit, velocity limits kept), and the two are comparable (per "
                          f"joint RMS errors within a factor {COMPARABLE_RATIO:g}, settling "
                          f"times within {SETTLING_RATIO:g}); the exact discrete analysis "
                          "calls both loops stable at q(0) and the goal (a slow growth is "
                          "invisible in a 5 s run); plain PD in TD DOB's place, judged the "
                          "same way, must fail (the negative control); the plant step is "
                          "halved from T / default_substeps(T) until the verdict is the same "
                          "at two successive steps, and the runs are at the coarser of the two "
                          f"(else '{UNCONVERGED}'). Recomputed "
                          f"at viscous friction {', '.join(f'{x:g}' for x in FV_SCALES)} x "
                          "the assumed (seed 0): the range over which it holds"),
            "numbers": {k: rounded(v) for k, v in numbers.items()},
            "verdict": verdict, "mechanism": mechanism}


_LAW_STYLES = {"tddob": ("C0", "-"), "stddob": ("C3", "--")}


def _draw_row(axes: Any, runs: dict[str, list[Any]], what: str) -> None:
    for j in range(2):
        ax = axes[j]
        for law, rs in runs.items():
            if law not in _LAW_STYLES:  # the negative control (PD) is not in the paper's figure
                continue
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


def mechanism(T: float, claim: dict[str, Any] | None = None) -> str:
    """What the exact discrete analysis says about both loops on desktop_two_link, and (from
    the claim's numbers) what the negative control and the friction range show."""
    from tddob.model import inertia
    from tddob.paper import KD, KP

    rb = robot()
    Mh = np.array(MHAT)
    n = {} if claim is None else claim["numbers"]
    g = n.get("linear_growth_per_s") or linear_growth(T)
    parts = [f"STD DOB k = 1: worst linear growth {g['stddob']:+.3g} 1/s at q(0) and the goal; "
             f"TD DOB (encoder q̈): {g['tddob']:+.3g} 1/s; PD: {g['pd']:+.3g} 1/s"]
    lam = inertia.pencil_eigenvalues(rb.mass_matrix(np.array(Q0)), Mh)
    rho = float(max(abs(1.0 - lam[0]), abs(1.0 - lam[-1])))
    m = np.diag(rb.mass_matrix(np.array(Q0)))
    cond = ", ".join(f"joint {j + 1}: b kd = {FV[j] * KD:.3g} vs m kp = {m[j] * KP:.3g}"
                     for j in range(2))
    text = (f"{'; '.join(parts)} (exact discrete analysis, Coulomb dropped); TDE condition of "
            f"the diagonal M̂ at q(0): rho(I - M^-1 M̂) = {rho:.3f} (< 1: satisfied, because "
            f"the reflected rotor inertias make M nearly diagonal); STD DOB's fast-sampling "
            f"condition b kd > m kp ({cond}) holds only through the assumed viscous friction")
    if "pd_control_fails" in n:
        text += (f"; the negative control, plain PD, "
                 f"{'fails' if n['pd_control_fails'] else 'PASSES (the criterion has no teeth)'}"
                 f": it {n.get('pd_control_why_not') or 'tracks'} (max |e| over the last "
                 f"second {', '.join(f'{x:.2g}' for x in n['pd_max_e_last_1s_rad'])} rad: "
                 "Coulomb friction against a law without integral action), while its RMS "
                 "error is within "
                 f"{max(n['pd_control_rms_ratio_vs_tddob']):.3g}x of TD DOB's: an RMS ratio "
                 "alone is the step's transient")
    hist = n.get("plant_step_check") or []
    if len(hist) >= 2 and "stddob_chatter_Nm" in n:
        lim = n.get("chatter_bound_Nm") or [math.nan, math.nan]
        first = hist[0]
        text += (f"; at the converged plant step (h = T / {n.get('plant_substeps')}) STD DOB's "
                 "steady chatter is "
                 f"{', '.join(f'{x:.3g}' for x in n['stddob_chatter_Nm'])} N m against the bound "
                 f"{', '.join(f'{x:.3g}' for x in lim)} N m (TD DOB "
                 f"{', '.join(f'{x:.3g}' for x in n['tddob_chatter_Nm'])} N m); at h = "
                 f"{first['h_s'] * 1e6:.3g} µs it read "
                 f"{', '.join(f'{x:.3g}' for x in first['stddob_chatter_Nm'])} N m: the "
                 "coarser fixed step hid it (what the step changes is how Coulomb friction's "
                 "sgn(q̇), the plant's one discontinuity, acts near rest)")
    b = n.get("stddob_fv_stability_boundary_scale")
    if b is not None:
        text += (f"; STD DOB is linearly stable only for Fv above {b:.3g} x the assumed "
                 f"({', '.join(f'{x:.3g}' for x in n['stddob_fv_stability_boundary_Nm_s_rad'])}"
                 " N m s/rad)")
    table = n.get("fv_scales")
    if table:
        rng = n.get("fv_range_held_scales")
        bits = []
        for sc, row in table.items():
            gs = row.get("stddob_growth_per_s")
            bits.append(f"{sc}x: {'holds' if row['holds'] else 'fails'}"
                        + ("" if gs is None else f" (STD DOB {gs:+.2g} 1/s)")
                        + ("" if row["holds"] else f" [{row['why_not']}]"))
        held = n.get("fv_scales_held") or []
        text += ("; over the viscous friction (seed 0): " + ", ".join(bits) + " — "
                 + (f"it holds from {rng[0]:g} to {rng[1]:g} x the assumed Fv (the tested "
                    "range)" if rng is not None else
                    "it holds at none of the tested scales" if not held else
                    f"not at the assumed Fv; it holds at {', '.join(f'{x:g}' for x in held)} "
                    "x the assumed"))
    return text
