"""The main job: the paper's Section V, reproduced and judged claim by claim.

``reproduce(out)`` runs every run of :mod:`tddob.paper` at the chosen T over 20 s (the
paper's 5 s window is its first part), computes the metrics, the claims' verdicts
(:mod:`tddob.report`), the verdicts again at the other sampling times (5 s and 20 s runs
there too), the analysis of each loop, the TDE condition of eq. (24)'s M̂ and a
recommendation, and writes figures, tables, claims.json and REPORT.md into ``out``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob import paper, report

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
    Us = paper.KD * ed + paper.KP * e
    inc = K * Us @ Mh.T
    tau = result.tau_applied
    n = min(len(tau), 2000)  # the transient, before any growth: unsaturated here
    resid = tau[1:n] - tau[: n - 1] - inc[1:n]
    rel = float(np.max(np.abs(resid)) / max(float(np.max(np.abs(tau[:n]))), 1e-300))
    ratio = K * paper.KD / (T * paper.KP)  # (K M̂ Kd / T) / (M̂ Kp)
    return rel, ratio


def claims_at(results: dict[str, Any], *, mechanisms: dict[str, str] | None = None,
              long_horizon: float = paper.LONG_HORIZON,
              accumulator_run: Any = None) -> tuple[list[dict[str, Any]], dict[str, Any],
                                                    dict[str, Any]]:
    """Claims from a set of runs (each at least ``long_horizon`` long, or diverged).

    ``accumulator_run``: an undecimated STD DOB k = 1 run for C6's identity check
    (default ``results["stddob_k1"]``, which must then be logged at every step).
    """
    m5 = {k: report.run_metrics(r, paper.HORIZON) for k, r in results.items()}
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
    lim = stddob_limit_growth(m_worst, paper.FV, paper.KP, paper.KD)
    std = (f"; fast-sampling limit (any k, any M̂): the oscillatory pair has real part "
           f"kp/(2 kd) - b/(2 m) = {lim:+.3f} 1/s at m = {m_worst:g} kg m^2, b = {paper.FV:g}: "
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


def recommend(T: float, *, analysis_rows: Any = None, progress: bool = False) -> dict[str, Any]:
    """A controller for the paper's scenario that the analysis predicts stable, simulated.

    Candidates: STD DOB k = 1 with damping D (outside the accumulator) from a ladder, and
    TD DOB `sensor` with the TDE-safe M̂. Each is checked with the exact discrete
    analysis at the initial, the goal and the worst-q2 configuration; the stable ones are
    simulated over 20 s and the one with the lowest worst-joint RMS error is returned.
    """
    from dataclasses import replace

    from tddob import inertia
    from tddob.analysis import LinearPlant, LoopSpec, closed_loop, eigen_summary

    robot = paper.paper_robot()
    Mh = inertia.constant_part(robot)
    alpha = inertia.tde_safe(robot, Mh)
    qs = [paper.Q0, paper.Q_GOAL, (paper.Q_GOAL[0], 0.0), (paper.Q_GOAL[0], math.pi)]
    plants = [LinearPlant.from_robot(robot, q, viscous=paper.FV, gravity="linearised")
              for q in qs]
    base = LoopSpec("stddob", Mh, T, Kp=paper.KP, Kd=paper.KD, K=1.0)
    candidates: list[tuple[str, str, dict[str, Any], LoopSpec]] = []
    for D in (3.0, 10.0, 30.0):
        for K in (1.0, 2.0):
            candidates.append((f"STD DOB k = {K:g}, D = {D:g} N m s/rad", "stddob_k1",
                               {"K": K, "D": D}, replace(base, K=K, D=D)))
    candidates.append(("TD DOB sensor, TDE-safe M̂", "tddob_safe", {},
                       LoopSpec("tddob", alpha * Mh, T, Kp=paper.KP, Kd=paper.KD,
                                accel="sensor")))
    stable = []
    for label, key, over, spec in candidates:
        growth = max(eigen_summary(closed_loop(spec, p)[0], T)[2] for p in plants)
        if growth < 0:
            stable.append((growth, label, key, over))
    if not stable:
        return {}
    best: dict[str, Any] | None = None
    for growth, label, key, over in stable:
        res = paper.run_paper(T, keys=[key], overrides={key: over})[key]
        m20 = report.run_metrics(res, paper.LONG_HORIZON)
        worst_rms = max(r["rms"] for r in m20)
        if any(r["diverged"] for r in m20):
            continue
        if best is None or worst_rms < best["worst_rms"]:
            best = {"label": label, "run": key, "params": over, "predicted_growth": growth,
                    "worst_rms": worst_rms, "metrics20": m20}
    if best is None:
        return {}
    best["why"] = (
        f"Among {len(candidates)} candidates, {len(stable)} are predicted stable by the exact "
        f"discrete analysis at q(0), the goal, q2 = 0 and q2 = pi at T = {T * 1e3:g} ms; "
        f"simulated over 20 s, the lowest worst-joint RMS error is **{best['label']}** "
        f"(predicted worst growth {best['predicted_growth']:+.3f} 1/s). For STD DOB the "
        "damping D q̇ is applied outside the accumulator (not in the paper): it supplies the "
        "b kd > m kp the loop needs; TDE-safe M̂ scales eq. (24) so that "
        "rho(I - M(q)^-1 alpha M̂) <= 0.9 over the workspace.")
    return best


def reproduce(out: str | Path = "out/paper", *, T: float = 1e-3,
              other_T: tuple[float, ...] = DEFAULT_OTHER_T, progress: bool = False,
              recommend_controller: bool = True,
              substeps: int | None = None) -> ReproduceResult:
    """Run the reproduction and write its outputs into ``out`` (see the module docstring).

    Args:
        T: the main sampling time [s].
        other_T: further sampling times whose verdicts the report shows.
        recommend_controller: run the analysis-backed recommendation (about 20 s).
        substeps: plant steps per period at T (default ceil(T / 0.1 ms)).
    """
    from tddob import inertia
    from tddob.analysis.paper import paper_loops

    t0 = time.perf_counter()
    T = val.positive_scalar("T", T)
    other = tuple(val.positive_scalar("other_T", t) for t in other_T)
    out = Path(out)
    robot = paper.paper_robot()
    Mh = inertia.constant_part(robot)
    rep = inertia.tde_condition(robot, Mh)
    tde = dict(rep.to_dict(), safe_alpha=inertia.safe_alpha(rep))
    for name, q in (("radius_at_q0", paper.Q0), ("radius_at_goal", paper.Q_GOAL)):
        lam = inertia.pencil_eigenvalues(robot.mass_matrix(q), Mh)
        tde[name] = float(max(abs(1.0 - lam[0]), abs(1.0 - lam[-1])))
    rows = paper_loops(T)
    mech = _mechanisms(rows, tde, T)
    results = paper.run_paper(T, paper.LONG_HORIZON, progress=progress, substeps=substeps)
    claims, m5, m20 = claims_at(results, mechanisms=mech)
    verdicts: dict[float, dict[str, str]] = {T: {c["id"]: c["verdict"] for c in claims}}
    for t in other:
        if math.isclose(t, T):
            continue
        every = max(1, round(1e-3 / t))  # log at <= 1 ms: memory stays small at 0.1 ms
        res_t = paper.run_paper(t, paper.LONG_HORIZON, progress=progress, log_every=every)
        acc = paper.run_paper(t, 0.2, keys=["stddob_k1"])["stddob_k1"] if every > 1 else None
        c_t, _, _ = claims_at(res_t, accumulator_run=acc)
        verdicts[t] = {c["id"]: c["verdict"] for c in c_t}
    rec = recommend(T) if recommend_controller else None
    wall = time.perf_counter() - t0
    files = report.write_outputs(out, T=T, results=results, claims=claims, metrics5=m5,
                                 metrics20=m20, verdicts_by_T=verdicts, analysis_rows=rows,
                                 tde=tde, recommendation=rec, wall_time=wall)
    return ReproduceResult(T=T, claims=claims, verdicts_by_T=verdicts, results=results,
                           files=files, recommendation=rec, wall_time=wall)
