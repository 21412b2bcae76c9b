"""The main job: the paper's Sections V and VI, reproduced and judged claim by claim.

``reproduce(out)`` runs every run of :mod:`tddob.paper` at the chosen T over 20 s (the
paper's 5 s window is its first part), computes the metrics, the claims' verdicts
(:mod:`tddob.paper.report`), the noise claim C7 (:mod:`tddob.paper.noise_study`) and Section VI's C8
(:mod:`tddob.paper.section6`), all of them again at the other sampling times, the analysis of
each loop, the TDE condition of eq. (24)'s M̂, the large-amplitude runs
(:mod:`tddob.paper.large_amplitude`) and a limit-respecting recommendation, and writes figures,
tables, claims.json and REPORT.md into ``out``.

Actuator limits are passed explicitly per run (never left to the Plant's default): the
Section V runs and the noise runs are unsaturated, as the paper states no limits;
Section VI and the recommendation saturate at the URDF's effort limits.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.paper import interface, noise_study, report, robustness, runs, section6

__all__ = ["ReproduceResult", "reproduce", "claims_at", "recommend", "DEFAULT_OTHER_T"]

DEFAULT_OTHER_T = (1e-4, 5e-3)


@dataclass
class ReproduceResult:
    """What ``reproduce`` computed and wrote.

    Attributes:
        T: the main sampling time [s].
        claims: the claims C1-C6 at T (dicts: id, claim, figure, criterion, numbers,
            verdict, mechanism).
        verdicts_by_T: T -> claim id -> verdict.
        results: run key -> Result (the 20 s runs at T).
        files: name -> path of every file written.
        recommendation: the recommended controller and its 20 s metrics, or None.
        wall_time: [s].
    """

    T: float
    claims: list[dict[str, Any]]
    verdicts_by_T: dict[float, dict[str, str]]
    results: dict[str, Any] = field(repr=False)
    files: dict[str, str]
    recommendation: dict[str, Any] | None
    wall_time: float

    def table(self) -> list[dict[str, Any]]:
        """The claims table (id, claim, figure, verdict at each T)."""
        rows = []
        for c in self.claims:
            row = {"id": c["id"], "claim": c["claim"], "figure": c["figure"],
                   "verdict": c["verdict"]}
            for t, v in sorted(self.verdicts_by_T.items()):
                row[f"verdict_T_{t * 1e3:g}ms"] = v.get(c["id"])
            rows.append(row)
        return rows


def _accumulator_check(result: Any, K: float = 1.0) -> tuple[float, float]:
    """(relative residual of tau_k - tau_{k-1} = K M̂ Ū_s,k, effective gain ratio)."""
    Mh = np.asarray(result.metadata["controller"]["Mhat"], dtype=float)
    T = float(result.metadata["T"])
    # measurement = truth here (no sensor noise in the paper's scenario)
    e = result.q_ref - result.theta
    ed = result.v_ref - result.v
    Us = runs.KD * ed + runs.KP * e
    inc = K * Us @ Mh.T
    tau = result.tau_applied
    n = min(len(tau), 2000)  # the transient, before any growth: unsaturated here
    resid = tau[1:n] - tau[: n - 1] - inc[1:n]
    rel = float(np.max(np.abs(resid)) / max(float(np.max(np.abs(tau[:n]))), 1e-300))
    ratio = K * runs.KD / (T * runs.KP)  # (K M̂ Kd / T) / (M̂ Kp)
    return rel, ratio


def claims_at(results: dict[str, Any], *, mechanisms: dict[str, str] | None = None,
              long_horizon: float = runs.LONG_HORIZON,
              accumulator_run: Any = None) -> tuple[list[dict[str, Any]], dict[str, Any],
                                                    dict[str, Any]]:
    """Claims from a set of runs (each at least ``long_horizon`` long, or diverged).

    ``accumulator_run``: an undecimated STD DOB k = 1 run for C6's identity check
    (default ``results["stddob_k1"]``, which must then be logged at every step).
    """
    m5 = {k: report.run_metrics(r, runs.HORIZON) for k, r in results.items()}
    m20 = {k: report.run_metrics(r, long_horizon) for k, r in results.items()}
    acc_run = results["stddob_k1"] if accumulator_run is None else accumulator_run
    if int(acc_run.metadata.get("log_every", 1)) != 1:
        raise ValueError("accumulator_run: expected a run logged at every step")
    resid, ratio = _accumulator_check(acc_run)
    claims = report.evaluate_claims(m5, m20, gain_ratio=ratio, accumulator_residual=resid,
                                    mechanisms=mechanisms)
    return claims, m5, m20


def _mechanisms(rows: list[dict[str, Any]], tde: dict[str, Any], T: float) -> dict[str, str]:
    def worst(fig: str) -> dict[str, Any] | None:
        sel = [r for r in rows if r["figure"] == fig]
        return max(sel, key=lambda r: r["rho"]) if sel else None

    def say(fig: str) -> str:
        r = worst(fig)
        if r is None:
            return ""
        kind = "stable" if r["stable"] else "UNSTABLE"
        return (f"{r['controller']} at T = {T * 1e3:g} ms is {kind}: worst mode rho = "
                f"{r['rho']:.6f} ({r['where']}), growth {r['growth']:+.3g} 1/s at "
                f"{r['freq']:.3g} Hz")

    from tddob.analysis.closed_forms import stddob_limit_growth

    m_worst = 4.0  # M11 at q2 = 0 on two_link: (m1+m2) l1^2 + 2 m2 l1 l2 + m2 l2^2
    lim = stddob_limit_growth(m_worst, runs.FV, runs.KP, runs.KD)
    std = (f"; fast-sampling limit (any k, any M̂): the oscillatory pair has real part "
           f"kp/(2 kd) - b/(2 m) = {lim:+.3f} 1/s at m = {m_worst:g} kg m^2, b = {runs.FV:g}: "
           f"STD DOB needs b kd > m kp, which eq. (22)'s viscous friction does not give")
    return {
        "C1": say("Fig. 7") + "; PD has no integral action, so friction and gravity leave a "
              "static error",
        "C2": say("Fig. 8") + f"; the TDE condition of eq. (24)'s M̂ is violated on "
              f"{100 * tde['violation_fraction']:.0f} % of the workspace (max radius "
              f"{tde['max_radius']:.3f}) and the paper's own configurations sit on its "
              f"boundary (rho(I - M^-1 M̂) = {tde.get('radius_at_q0', math.nan):.4f} at q(0), "
              f"{tde.get('radius_at_goal', math.nan):.4f} at the goal: det(M̂ - 2M) = "
              "1.28 - 2.56 cos^2 q2 = 0 at q2 = ±pi/4), where the one-sample delay tips it "
              "over; " + say("Fig. 8 (idealisation)") + "; with "
              f"`tde_safe` M̂ (alpha = {tde['safe_alpha']:.3f}): "
              + say(f"Fig. 8, tde_safe M̂ (alpha={tde['safe_alpha']:.3g})"),
        "C3": say("Fig. 9") + std,
        "C4": say("Fig. 10") + std,
        "C5": say("Fig. 11") + "; " + say("Sec. V k=3") + std,
        "C6": "u_k = u_(k-1) + K M̂ Ū_s is a discrete integrator of the PD law: a PI "
              "controller with gains K M̂ Kd / T and K M̂ Kp / T, i.e. 1/T times the PD's; "
              + say("Fig. 10"),
    }


#: a recommended controller's chatter (after the step's first 0.1 s, which carry the step
#: itself) must stay below this share of the effort limit: over the transient too, where
#: the undamped or lightly damped STD DOB swings by hundreds of N m per sample
CHATTER_SHARE = 0.01
CHATTER_FROM = 0.1  # s


def recommend(T: float, *, analysis_rows: Any = None, progress: bool = False) -> dict[str, Any]:
    """A controller for the paper's scenario that the analysis predicts stable and that
    respects the arm's actuators, simulated with saturation on.

    Candidates: STD DOB k = 1, 2 with damping D (outside the accumulator) from a ladder,
    and TD DOB `sensor` with the TDE-safe M̂. Each is checked with the exact discrete
    analysis at the initial, the goal and the worst-q2 configurations; the stable ones are
    simulated over 20 s with the URDF's effort limits saturating the torque, and are
    admissible if they do not diverge, never exceed the URDF's velocity limits, and chatter
    (RMS of the torque's first difference / sqrt 2, the largest over 0.5 s pieces from
    ``CHATTER_FROM`` on) below ``CHATTER_SHARE`` of the effort limit. The admissible one
    with the lowest worst-joint RMS error is returned.
    """
    from dataclasses import replace

    from tddob.analysis import LinearPlant, LoopSpec, closed_loop, eigen_summary
    from tddob.model import inertia
    from tddob.paper.noise_study import chatter, peak_chatter

    robot = runs.paper_robot()
    Mh = inertia.constant_part(robot)
    alpha = runs.safe_alpha(robot)
    tlim, vlim = robot.effort_limits, robot.velocity_limits
    qs = [runs.Q0, runs.Q_GOAL, (runs.Q_GOAL[0], 0.0), (runs.Q_GOAL[0], math.pi)]
    plants = [LinearPlant.from_robot(robot, q, viscous=runs.FV, gravity="linearised")
              for q in qs]
    base = LoopSpec("stddob", Mh, T, Kp=runs.KP, Kd=runs.KD, K=1.0)
    candidates: list[tuple[str, str, dict[str, Any], LoopSpec]] = []
    for D in (3.0, 10.0, 30.0):
        for K in (1.0, 2.0):
            candidates.append((f"STD DOB k = {K:g}, D = {D:g} N m s/rad", "stddob_k1",
                               {"K": K, "D": D}, replace(base, K=K, D=D)))
    candidates.append(("TD DOB sensor, TDE-safe M̂", "tddob_safe", {},
                       LoopSpec("tddob", alpha * Mh, T, Kp=runs.KP, Kd=runs.KD,
                                accel="sensor")))
    table, best = [], None
    for label, key, over, spec in candidates:
        growth = max(eigen_summary(closed_loop(spec, p)[0], T)[2] for p in plants)
        row: dict[str, Any] = {"label": label, "predicted_growth_per_s": growth}
        table.append(row)
        if growth >= 0:
            row["admissible"], row["why_not"] = False, "predicted unstable"
            continue
        res = runs.run_paper(T, keys=[key], overrides={key: over}, tau_limit="urdf")[key]
        m20 = report.run_metrics(res, runs.LONG_HORIZON)
        tail = res.t >= res.t[-1] - 5.0
        vmax = np.max(np.abs(res.v), axis=0)
        chat = peak_chatter(res.t, res.tau_applied, t_from=CHATTER_FROM)
        sat = np.mean(np.abs(res.tau_applied) >= tlim * (1 - 1e-9), axis=0)
        row.update(worst_rms_rad=max(r["rms"] for r in m20),
                   peak_torque_Nm=np.max(np.abs(res.tau_applied), axis=0).tolist(),
                   chatter_Nm=chat.tolist(),
                   chatter_last_5s_Nm=chatter(res.tau_applied[tail]).tolist(),
                   max_abs_v_rad_s=vmax.tolist(),
                   saturated_fraction=sat.tolist())
        why = ("diverged" if any(r["diverged"] for r in m20) else
               "exceeds the velocity limit" if np.any(vmax > vlim) else
               "chatters above the bound" if np.any(chat > CHATTER_SHARE * tlim) else "")
        row["admissible"], row["why_not"] = not why, why
        if not why and (best is None or row["worst_rms_rad"] < best["worst_rms"]):
            best = {"label": label, "run": key, "params": over, "predicted_growth": growth,
                    "worst_rms": row["worst_rms_rad"], "metrics20": m20, "row": row}
    if best is None:
        return {"candidates": table}
    n_adm = sum(1 for r in table if r["admissible"])
    best["candidates"] = table
    n_stable = sum(1 for r in table if r["predicted_growth_per_s"] < 0)
    best["why"] = (
        f"Among {len(candidates)} candidates, {n_stable} "
        f"are predicted stable by the exact discrete analysis at q(0), the goal, q2 = 0 and "
        f"q2 = pi at T = {T * 1e3:g} ms. Simulated over 20 s **with saturation on** (the URDF's "
        f"effort limits {tlim.tolist()} N m), {n_adm} "
        f"{'respects' if n_adm == 1 else 'respect'} the actuators: no divergence, "
        f"|q̇| within the URDF's velocity limits {vlim.tolist()} rad/s, chatter (the largest "
        f"over 0.5 s pieces from {CHATTER_FROM:g} s on: the transient included) below "
        f"{CHATTER_SHARE:.0%} of the effort limit. The lowest worst-joint RMS error "
        f"among them is **{best['label']}** (predicted worst growth "
        f"{best['predicted_growth']:+.3f} 1/s). For STD DOB the damping D q̇ is applied outside "
        "the accumulator (not in the paper): it supplies the b kd > m kp the loop needs; "
        "TDE-safe M̂ scales eq. (24) so that rho(I - M(q)^-1 alpha M̂) <= 0.9 over the workspace. "
        "Sensors are exact here; claim C7 gives TD DOB's chatter with a noisy accelerometer.")
    return best


def _noise_mechanism(study: Any, claim: dict[str, Any], Ms: np.ndarray,
                     rows: Any) -> str:
    """C7's "why", from the claim's numbers (claims.json), the eigenvalues and the frequency
    analysis."""
    n = claim["numbers"]
    t0, t1 = study.window
    top = study.densities[-1]
    base = noise_study.BASE_COUNTS

    def g(x: Any, i: int = 0) -> Any:  # the value at h (a pair holds h and h / 2)
        return x[i] if isinstance(x, list) else x

    def fmt(x: Any, i: int = 0) -> str:
        v = g(x, i)
        return "—" if v is None else f"{v:.2g}"

    def at(d: float) -> dict[str, Any]:
        return n.get(f"tddob_accel_rho{d:g}", {})

    def where(d: float | None) -> str:
        if d is None:
            return f"never overtakes TD DOB (accelerometer densities up to {top:g})"
        if d == study.densities[0]:
            return ("beats TD DOB at every accelerometer density, already with an exact "
                    "accelerometer")
        return f"overtakes TD DOB from rho = {d:g} rad/s^2/sqrt(Hz)"

    def enc(c: int | None) -> str:
        return "at no encoder of the sweep" if c is None else f"up to {c} counts per revolution"

    td0, tdr, tdt = at(study.densities[0]), at(noise_study.REALISTIC_DENSITY), at(top)
    free_td = n.get("tddob_accel_noise_free", {})
    dmp = n.get(f"stddob_damped_counts{base}", {})
    free_d = n.get("stddob_damped_noise_free", {})
    k1 = n.get(f"stddob_k1_counts{base}", {})
    growth = n.get("slowest_mode_at_goal", {})
    gk1 = growth.get("stddob_k1", {}).get("growth_per_s")
    gd = growth.get("stddob_damped", {})
    diff = {law: n.get(f"{law}_velocity_by_difference", {}) for law in noise_study.LAWS}
    diverging = [law for law, d in diff.items() if d.get("diverged_at_s") is not None]
    parts = [
        f"In steady state ([{t0:g}, {t1:g}] s, T = {study.T * 1e3:g} ms, {len(study.seeds)} "
        f"seeds) TD DOB with the {base}-count encoder holds {fmt(td0.get('error_rad'))} rad "
        f"and {fmt(td0.get('chatter_Nm'))} N m of chatter with an exact accelerometer, "
        f"{fmt(tdr.get('error_rad'))} rad and {fmt(tdr.get('chatter_Nm'))} N m at the MEMS "
        f"density {noise_study.REALISTIC_DENSITY:g}, {fmt(tdt.get('error_rad'))} rad and "
        f"{fmt(tdt.get('chatter_Nm'))} N m at {top:g}; without any noise (the negative "
        f"control) {fmt(free_td.get('error_rad'))} rad and {fmt(free_td.get('chatter_Nm'))} "
        "N m: its whole steady floor is the sensors'",
        f"the damped STD DOB (D = {noise_study.STD_DAMPING:g} N m s/rad, not in the paper) "
        f"holds {fmt(dmp.get('error_rad'))} rad and {fmt(dmp.get('chatter_Nm'))} N m with the "
        f"same encoder and {where(n['overtake_density_damped_stddob'])} (at both plant "
        "steps); without noise it holds "
        f"{fmt(free_d.get('error_rad'))} rad and {fmt(free_d.get('chatter_Nm'))} N m and does "
        "not beat TD DOB, so the difference is the sensors' noise: with an exact "
        "accelerometer the encoder's quantisation alone lifts TD DOB's floor above the damped "
        "STD DOB's, and the accelerometer's noise widens the gap "
        f"({fmt(tdt.get('chatter_Nm'))} / {fmt(td0.get('chatter_Nm'))} N m from none to the "
        "highest density). Its noise-free chatter "
        f"({fmt(free_d.get('chatter_Nm'))} N m at h, {fmt(free_d.get('chatter_Nm'), 1)} at "
        "h / 2) halves with the plant step: it is the fixed-step integration of Coulomb "
        "friction's sgn(q̇) at rest, not the loop",
        f"the paper's STD DOB is unstable on this arm (linear growth "
        f"{'—' if gk1 is None else f'{gk1:+.2f}'} 1/s at the goal): over the window it is in "
        f"its own limit cycle ({fmt(k1.get('error_rad'))} rad, {fmt(k1.get('chatter_Nm'))} "
        "N m), whatever the sensor, and never overtakes",
        f"the transient [0, {t0:g}] s is another matter: RMS error "
        f"{fmt(td0.get('transient_error_rad'))} rad (TD DOB) and "
        f"{fmt(dmp.get('transient_error_rad'))} rad (damped STD DOB), peak chatter over "
        f"0.5 s pieces {fmt(td0.get('transient_peak_chatter_Nm'))} and "
        f"{fmt(dmp.get('transient_peak_chatter_Nm'))} N m; the damped STD DOB's slowest mode "
        f"is a lightly damped {gd.get('freq_Hz', math.nan):.0f} Hz pair at "
        f"{gd.get('growth_per_s', math.nan):+.2f} 1/s, whose ringing a window inside the "
        "first seconds would count as chatter",
        "TD DOB's torque contains -M̂ q̈ (eq. 14), so accelerometer noise reaches the torque "
        "directly with gain M̂: at the highest density the direct path predicts a chatter "
        f"max_i |row_i(M̂)| sigma = {fmt(n.get('predicted_tddob_chatter_at_top_Nm'))} N m; "
        f"simulated {fmt(n['tddob_chatter_at_top_Nm'])} N m",
        "with q̈ from the encoder (sweep B), the second difference amplifies the quantisation "
        "by ~1/T^2 before the low-pass; the damped STD DOB beats that TD DOB on both error "
        f"and chatter {enc(n['encoder_overtake_counts_damped_stddob'])}",
    ]
    if diverging:
        parts.append(
            "with the velocity as a backward difference of the encoder, "
            f"{' and '.join(noise_study.LAWS[law][0] for law in diverging)} diverge (at "
            f"{', '.join(fmt(diff[law]['diverged_at_s']) + ' s' for law in diverging)}): STD "
            "DOB's accumulator sums K M̂ Kd ė_k, and for a measured velocity "
            "sum_k v_k T = (q_k - q_0) + T (v_k - v_0) / 2 + O(T^2), a damping term "
            "K M̂ Kd / 2 that the difference (whose sum is exactly (q_k - q_0) / T) removes")
    hook = _frequency_hook(Ms, study.T)
    if hook:
        parts.append(hook)
    return "; ".join(parts)


def _frequency_hook(Ms: np.ndarray, T: float) -> str:
    """The noise-to-torque gains from ``tddob.analysis.frequency`` (at the goal)."""
    try:
        from tddob.analysis import LinearPlant, LoopSpec
        from tddob.analysis.frequency import noise_to_torque_gain
        from tddob.model.inertia import constant_part
    except ImportError:  # the frequency analysis is not in this tree
        return ""
    robot = runs.paper_robot()
    plant = LinearPlant.from_robot(robot, runs.Q_GOAL, viscous=runs.FV, gravity="linearised")
    td = noise_to_torque_gain(LoopSpec("tddob", Ms, T, Kp=runs.KP, Kd=runs.KD,
                                       accel="sensor"), plant)
    st = noise_to_torque_gain(LoopSpec("stddob", constant_part(robot), T, Kp=runs.KP,
                                       Kd=runs.KD, K=1.0, D=noise_study.STD_DAMPING), plant)

    def h2(d: dict[str, Any] | None, key: str = "rms") -> str:
        if d is None:
            return "none (no accelerometer input)"
        v = d.get(key)
        return "— (unstable)" if v is None else ", ".join(f"{x:.3g}" for x in v)

    unit = td["acceleration"]["unit"] if td["acceleration"] else ""
    return ("frequency responses (`tddob.analysis.frequency`, linearised at the goal): "
            "torque RMS per unit per-sample noise std (H2), per joint: TD DOB's accelerometer "
            f"-> torque {h2(td['acceleration'])} {unit}, "
            f"its position -> torque {h2(td['position'])} N m/rad; damped STD DOB's "
            f"accelerometer path {h2(st['acceleration'])}, its position -> torque "
            f"{h2(st['position'])} N m/rad (the high gain K M̂ Kd / T acting on the encoder)")


def thesis_claims(T: float, *, tde: dict[str, Any], analysis_rows: Any = None,
                  progress: bool = False, seeds: tuple[int, ...] = noise_study.SEEDS,
                  figures: bool = True, half_step: bool = True,
                  substeps: int | None = None,
                  densities: tuple[float, ...] = noise_study.ACCEL_DENSITIES,
                  counts: tuple[int, ...] = noise_study.ENCODER_COUNTS) -> dict[str, Any]:
    """C7 (the noise claim) and C8 (Section VI) at T, with what the report draws;
    ``half_step``: C7's convergence check (the deciding runs again at half the plant step);
    ``substeps``: the plant steps per period both start from (default h <= 0.1 ms)."""
    robot = runs.paper_robot()
    Ms = runs.paper_mhat(robot, "tde_safe")
    study = noise_study.run_noise_study(T, seeds=seeds, progress=progress,
                                        half_step=half_step, substeps=substeps,
                                        densities=densities, counts=counts)
    c7 = noise_study.evaluate_noise_claim(study, mhat_safe=Ms,
                                          modes=noise_study.slowest_modes(T))
    c7["mechanism"] = _noise_mechanism(study, c7, Ms, analysis_rows)
    # C8's verdict turns on the plant step (Coulomb friction at rest): refined until converged
    conv6 = section6.converged_substeps(T, n0=substeps)
    n6 = conv6["substeps"]
    runs6 = section6.run_section6(T, substeps=n6)
    fvg = {sc: section6.linear_growth(T, sc) for sc in section6.FV_SCALES}
    c8 = section6.evaluate_section6(runs6, T, growth=fvg[1.0],
                                    fv=section6.run_fv_sweep(T, substeps=n6), fv_growth=fvg,
                                    boundary=section6.fv_boundary(T), convergence=conv6)
    c8["mechanism"] = section6.mechanism(T, c8)
    out: dict[str, Any] = {"claims": [c7, c8]}
    if figures:
        out.update(noise=study, section6=runs6)
    return out


def large_amplitude_numbers(T: float, results: dict[str, Any], rows: Any) -> dict[str, Any]:
    """The limit cycle of the paper's STD DOB k = 1 run and the Coulomb sticking runs."""
    from tddob.paper import large_amplitude as la

    std = [r for r in rows if r["figure"] == "Fig. 10"]
    linear = max(r["growth"] for r in std) if std else math.nan
    robot = runs.paper_robot()
    sticking = la.sticking_runs(T)
    return {"linear_growth_per_s": linear,
            "limit_cycle": la.limit_cycle(results["stddob_k1"], robot.velocity_limits),
            "variants": la.variant_runs(T),
            "sticking": {k: {kk: vv for kk, vv in v.items() if kk != "result"}
                         for k, v in sticking.items()},
            "_long_run": results["stddob_k1"], "_sticking": sticking}


def tde_numbers() -> dict[str, Any]:
    """The TDE condition of eq. (24)'s M̂ on two_link, its safe alpha and the radius at q(0)
    and at the goal."""
    from tddob.model import inertia

    robot = runs.paper_robot()
    Mh = inertia.constant_part(robot)
    rep = inertia.tde_condition(robot, Mh)
    tde = dict(rep.to_dict(), safe_alpha=inertia.tde_safe(rep))
    for name, q in (("radius_at_q0", runs.Q0), ("radius_at_goal", runs.Q_GOAL)):
        lam = inertia.pencil_eigenvalues(robot.mass_matrix(q), Mh)
        tde[name] = float(max(abs(1.0 - lam[0]), abs(1.0 - lam[-1])))
    return tde


def divergence_by_loop(T: float, key: str = "tddob_sensor", *, duration: float = 3.0,
                       substeps: int | None = None) -> dict[str, float | None]:
    """When the run ``key`` diverges on each loop strategy (reference, fused, the compiled
    kernel where it is built; batched) [s].

    An unstable mode seeded by rounding (TD DOB's 500 Hz mode with eq. 24's M̂) passes the
    divergence bound at a time that depends on the order of the floating-point operations,
    so a divergence time is stated as the range over the loops, beside the predicted growth.
    """
    from tddob.loop.batched import simulate_batch

    run = next(r for r in runs.RUNS if r.key == key)
    sc = runs.scenario(run, T, duration=duration, substeps=substeps)
    out: dict[str, float | None] = {}
    from tddob.loop.kernel import unsupported

    for loop in ("reference", "fused"):
        out[loop] = sc.replace(loop=loop).run().diverged_at
    b = sc.build()
    if not unsupported(b.plant, getattr(b.controller, "law", None)):
        out["kernel"] = sc.replace(loop="kernel").run().diverged_at
    out["batched"] = simulate_batch([b.plant], b.controller, b.reference, T=T,
                                    duration=duration, q0=b.q0,
                                    substeps=b.sim_kwargs["substeps"], seeds=[0])[0].diverged_at
    return out


def headline(T: float, *, tde: dict[str, Any], rows: list[dict[str, Any]],
             substeps: int | None = None) -> dict[str, Any]:
    """The numbers the README's claims table quotes, each computed here (claims.json's
    ``headline``; tests/test_readme_claims.py holds the README to a fresh one)."""
    from tddob.analysis import LinearPlant
    from tddob.analysis.closed_forms import stddob_fast_growth_mimo
    from tddob.model import inertia

    def rows_of(fig: str, where: str | None = None) -> list[dict[str, Any]]:
        return [r for r in rows if r["figure"] == fig and (where is None or r["where"] == where)]

    div = divergence_by_loop(T, substeps=substeps)
    times = [t for t in div.values() if t is not None]
    c2 = rows_of("Fig. 8", "initial")
    robot = runs.paper_robot()
    plant = LinearPlant.from_robot(robot, runs.Q_GOAL, viscous=runs.FV, gravity="linearised")
    Mh = inertia.constant_part(robot)
    g0 = stddob_fast_growth_mimo(plant.M, Mh, 0 * plant.B, runs.KP, runs.KD)
    gb = stddob_fast_growth_mimo(plant.M, Mh, plant.B, runs.KP, runs.KD)
    b_needed = float(np.max(runs.FV * np.asarray(g0) / (np.asarray(g0) - np.asarray(gb))))
    std_goal = rows_of("Fig. 10", "goal")
    return {
        "T_ms": T * 1e3,
        "tde_safe_alpha": float(tde["safe_alpha"]),
        "tde_radius_at_q0": float(tde["radius_at_q0"]),
        "tde_violation_fraction": float(tde["violation_fraction"]),
        "c2_divergence_by_loop_s": div,
        "c2_divergence_range_s": [min(times), max(times)] if times else None,
        "c2_predicted_growth_per_s": c2[0]["growth"] if c2 else None,
        "c2_predicted_freq_Hz": c2[0]["freq"] if c2 else None,
        "stddob_growth_at_goal_per_s": std_goal[0]["growth"] if std_goal else None,
        "stddob_growth_worst_per_s": max(r["growth"] for r in rows_of("Fig. 10")),
        "stddob_b_needed_at_goal_Nm_s_rad": b_needed,
        "stddob_damping_needed_Nm_s_rad": b_needed - runs.FV,
        "plant_viscous_Nm_s_rad": runs.FV,
        "stddob_gain_ratio": runs.KD / (T * runs.KP),
        "c7_damping_Nm_s_rad": noise_study.STD_DAMPING,
        "c7_window_s": [noise_study.SETTLE, noise_study.DURATION],
        "c8_fv_boundary_scale": section6.fv_boundary(T),
        "c8_stddob_growth_at_half_fv_per_s": section6.linear_growth(T, 0.5)["stddob"],
        "c8_chatter_share_pct": 100 * section6.CHATTER_SHARE,
        "default_plant_step_ms": runs.MAX_PLANT_STEP * 1e3,
    }


def _add_headline(claims: list[dict[str, Any]], head: dict[str, Any]) -> None:
    """The headline numbers into the claims they explain (numbers and mechanism)."""
    from tddob.paper.claims import rounded

    by = {c["id"]: c for c in claims}
    rng = head["c2_divergence_range_s"]
    if "C2" in by and rng:
        c2 = by["C2"]
        c2["numbers"]["sensor_eq24_diverged_by_loop_s"] = rounded(head["c2_divergence_by_loop_s"])
        c2["numbers"]["sensor_eq24_diverged_range_s"] = rounded(rng)
        c2["mechanism"] += (
            f"; the causal TD DOB with eq. (24)'s M̂ diverges between {rng[0]:.3g} and "
            f"{rng[1]:.3g} s depending on the loop strategy (reference, fused, batched): its "
            f"{head['c2_predicted_freq_Hz']:.3g} Hz mode, growing at "
            f"{head['c2_predicted_growth_per_s']:+.3g} 1/s, is seeded by rounding, so the "
            "time at which it passes the divergence bound depends on the order of the "
            "floating-point operations; the growth rate does not")
    for cid in ("C3", "C4", "C5"):
        if cid in by:
            by[cid]["mechanism"] += (
                f"; at the goal the stiffest pencil mode needs b = "
                f"{head['stddob_b_needed_at_goal_Nm_s_rad']:.3g} N m s/rad "
                f"(eq. 22 gives {head['plant_viscous_Nm_s_rad']:g}): a damping D >= "
                f"{head['stddob_damping_needed_Nm_s_rad']:.3g} N m s/rad outside the "
                "accumulator fixes it (the condition is on the arm's M(q), not on M̂)")


def half_step_check(results: dict[str, Any], claims: list[dict[str, Any]], T: float,
                    substeps: int | None = None, *,
                    mechanisms: dict[str, str] | None = None) -> dict[str, Any]:
    """The convergence check of C1-C6: every Section V run again at half the plant step
    (``tddob.loop.check_convergence`` per run), the claims judged again on those runs; a
    claim whose verdict changes is marked undetermined. Returns the per-run checks."""
    from tddob.loop.convergence import check_convergence
    from tddob.paper.claims import UNCONVERGED

    n = runs.default_substeps(T) if substeps is None else int(substeps)
    fine = runs.run_paper(T, runs.LONG_HORIZON, substeps=2 * n, tau_limit=None)
    fine_claims, _, _ = claims_at(fine, mechanisms=mechanisms)
    for c, f in zip(claims, fine_claims, strict=True):
        c["numbers"]["verdict_at_half_step"] = f["verdict"]
        if f["verdict"] != c["verdict"]:
            c["verdict"] = UNCONVERGED
    return {k: check_convergence(results[k], fine=fine[k]).to_dict() for k in results}


def _verdicts_at(Ts: tuple[float, ...], tde: dict[str, Any]) -> dict[float, dict[str, str]]:
    """Every claim's verdict at each T of ``Ts`` (C1-C8; no figures, no progress bars)."""
    verdicts = {}
    for t in Ts:
        every = max(1, round(1e-3 / t))  # log at <= 1 ms: memory stays small at 0.1 ms
        res_t = runs.run_paper(t, runs.LONG_HORIZON, log_every=every, tau_limit=None)
        acc = (runs.run_paper(t, 0.2, keys=["stddob_k1"], tau_limit=None)["stddob_k1"]
               if every > 1 else None)
        c_t, _, _ = claims_at(res_t, accumulator_run=acc)
        c_t += thesis_claims(t, tde=tde, figures=False, half_step=False,
                             seeds=noise_study.SEEDS if t >= 1e-3 else noise_study.SEEDS[:2])[
                                 "claims"]
        verdicts[t] = {c["id"]: c["verdict"] for c in c_t}
    return verdicts


def reproduce(out: str | Path = "out/paper", *, T: float = 1e-3,
              other_T: tuple[float, ...] = DEFAULT_OTHER_T, progress: bool = False,
              recommend_controller: bool = True,
              substeps: int | None = None, workers: int = 1) -> ReproduceResult:
    """Run the reproduction and write its outputs into ``out`` (see the module docstring).

    Args:
        T: the main sampling time [s].
        other_T: further sampling times whose verdicts the report shows.
        recommend_controller: run the analysis-backed recommendation (about 20 s).
        substeps: plant steps per period at T (default ceil(T / 0.1 ms)).
        workers: 1 computes the other T's verdicts in one second process (the machine's
            second core) while this one does T; 0 does everything in this process.
    """
    from tddob.paper.loops import paper_loops

    t0 = time.perf_counter()
    T = val.positive_scalar("T", T)
    other = tuple(val.positive_scalar("other_T", t) for t in other_T)
    out = Path(out)
    tde = tde_numbers()
    todo = tuple(t for t in other if not math.isclose(t, T))
    pool = pending = None
    if todo and workers > 0:  # the other T in a second process while this one does T
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn"))
        pending = pool.submit(_verdicts_at, todo, tde)
    try:
        rows = paper_loops(T)
        mech = _mechanisms(rows, tde, T)
        # Section V as the paper states it: no actuator limit (tau_limit=None, passed explicitly)
        results = runs.run_paper(T, runs.LONG_HORIZON, progress=progress, substeps=substeps,
                                  tau_limit=None)
        claims, m5, m20 = claims_at(results, mechanisms=mech)
        convergence = half_step_check(results, claims, T, substeps, mechanisms=mech)
        head = headline(T, tde=tde, rows=rows, substeps=substeps)
        _add_headline(claims, head)
        extra = thesis_claims(T, tde=tde, analysis_rows=rows, progress=progress,
                              substeps=substeps)
        claims += extra["claims"]
        verdicts: dict[float, dict[str, str]] = {T: {c["id"]: c["verdict"] for c in claims}}
        for t, v in (pending.result() if pending is not None else _verdicts_at(todo, tde)).items():
            verdicts[t] = v
    finally:
        if pool is not None:  # no worker outlives the call, even on an error
            pool.shutdown(wait=pending is not None and pending.done(), cancel_futures=True)
    rec = recommend(T) if recommend_controller else None
    large = large_amplitude_numbers(T, results, rows)
    # the torque-rate-limit and robustness studies (tddob.paper.interface, .robustness): their
    # own files; their sections and numbers into claims.json (REPORT.md is claims.json rendered)
    out.mkdir(parents=True, exist_ok=True)
    inter_files, inums, ilin = interface.run_and_write(out, T, substeps=substeps,
                                                       progress=progress)
    robust_files, rnums = robustness.run_and_write(out, T, substeps=substeps,
                                                   recommended=rec, large=large)
    sections = [{"id": "interface", "numbers": {"cases": inums, "analysis": ilin},
                 "markdown": "\n".join(interface.markdown(inums, ilin))},
                {"id": "robustness", "numbers": rnums,
                 "markdown": "\n".join(robustness.markdown(rnums))}]
    section_files = {**inter_files, **robust_files}
    wall = time.perf_counter() - t0
    files = report.write_outputs(out, T=T, results=results, claims=claims, metrics5=m5,
                                 metrics20=m20, verdicts_by_T=verdicts, analysis_rows=rows,
                                 tde=tde, recommendation=rec, wall_time=wall,
                                 extras={**extra, "large": large, "headline": head,
                                         "convergence": convergence,
                                         "sections": sections, "files": section_files})
    return ReproduceResult(T=T, claims=claims, verdicts_by_T=verdicts, results=results,
                           files=files, recommendation=rec, wall_time=wall)
