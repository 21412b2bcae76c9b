"""The report's robustness section: the paper's arm, when it is not quite the paper's arm.

For the paper's laws and the recommended controller on two_link (M̂ eq. 24, Kp = 80,
Kd = 40, friction eq. 22, the paper's move), at the sampling time T:

* **margins at the goal** (gravity linearised, viscous 3 N m s/rad): the loop-at-a-time
  phase and delay margins (:mod:`tddob.analysis.frequency`), the fragile-margin flag
  (:mod:`tddob.judgment.fragility`) and the disk margins with every joint's actuator
  perturbed at once (:mod:`tddob.analysis.disk`);
* **Monte Carlo** (:mod:`tddob.robust`): payload 0-2 kg at the last link, each link's
  inertia x0.8-1.2, viscous 1.5-4.5 N m s/rad and Coulomb 0-10 N m friction, M̂ x0.8-1.2,
  drawn by a Latin hypercube; the probability of instability predicted by the analysis and
  simulated (no torque limit, as Section V), with intervals;
* **workspace**: the share of sampled poses at which each loop is stable, per alpha
  (:mod:`tddob.analysis.workspace`);
* **limit cycles** (:mod:`tddob.analysis.describing`): the describing-function prediction
  of the undamped STD DOB's cycle beside the reproduction's runs (with the URDF's torque
  limits, and Section V's without).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from tddob.paper import runs

__all__ = ["write", "compute", "markdown", "N_PLANTS", "VARY"]

#: the Monte Carlo's plants (at T > 1 ms, a preview: a quarter of them)
N_PLANTS = 100
#: the workspace map's poses
N_POSES = 32
#: what the Monte Carlo varies (docs/robustness.md)
VARY = ("payload=0:2", "inertia=0.8:1.2", "Fv=1.5:4.5", "Fc=0:10", "alpha=0.8:1.2")


def _laws(recommended: dict[str, Any] | None) -> list[tuple[str, str, dict[str, Any], Any]]:
    """(label, controller spelling, params, M̂ scale) of the loops the section covers."""
    rec = ({"K": 2.0, "D": 10.0} if not recommended or "params" not in recommended
           else dict(recommended["params"]))
    rec_label = (recommended or {}).get("label") or (
        f"STD DOB k = {rec.get('K', 1.0):g}, D = {rec.get('D', 0.0):g}")
    return [("PD", "pd", {}, 1.0),
            ("TD DOB sensor, TDE-safe M̂", "tddob", {"accel": "sensor"}, "tde_safe"),
            ("STD DOB k = 1 (the paper's)", "stddob", {"K": 1.0}, 1.0),
            (f"{rec_label} (recommended)", "stddob", rec, 1.0)]


def _spelling(name: str, params: dict[str, Any]) -> str:
    return name + (":" + ",".join(f"{k}={v}" for k, v in params.items()) if params else "")


def compute(T: float = 1e-3, *, substeps: int | None = None, n: int | None = None,
            recommended: dict[str, Any] | None = None,
            large: dict[str, Any] | None = None) -> dict[str, Any]:
    """The section's numbers (see the module); ``large``: the reproduction's
    large-amplitude numbers (its runs, shown beside the prediction)."""
    from tddob.analysis import LinearPlant, LoopSpec, linearize
    from tddob.analysis.describing import limit_cycles
    from tddob.analysis.disk import disk_margins
    from tddob.analysis.frequency import loop_io, stability_margins
    from tddob.analysis.workspace import workspace_map
    from tddob.judgment.fragility import fragile_flags
    from tddob.model import inertia
    from tddob.robust import robust

    robot = runs.paper_robot()
    Mh = inertia.constant_part(robot)
    alpha_safe = runs.safe_alpha(robot)
    sub = runs.default_substeps(T) if substeps is None else int(substeps)
    n = n if n is not None else (N_PLANTS if T <= 1e-3 + 1e-12 else N_PLANTS // 4)
    plant = LinearPlant.from_robot(robot, list(runs.Q_GOAL), viscous=runs.FV,
                                   gravity="linearised")
    laws = _laws(recommended)
    margins, mc, ws = [], [], []
    mc_fig = None
    for label, name, params, scale in laws:
        a = alpha_safe if scale == "tde_safe" else float(scale)
        spec = LoopSpec(name, a * Mh, T, Kp=runs.KP, Kd=runs.KD, **params)
        lin = linearize(spec, plant)
        io = loop_io(spec, plant)
        m = stability_margins(io, plant)
        names = robot.joint_names
        pms = [(x["phase_margin_deg"], names[x["joint"]]) for x in m
               if x["phase_margin_deg"] is not None]
        dms = [(x["delay_margin_s"], names[x["joint"]]) for x in m
               if x["delay_margin_s"] is not None]
        dk = disk_margins(io, plant, joint_names=robot.joint_names)
        margins.append({
            "controller": label, "stable": lin.stable, "growth_per_s": lin.growth,
            "min_phase_margin_deg": min(pms) if pms else None,
            "min_delay_margin_s": min(dms) if dms else None,
            "fragile": fragile_flags(m, T, robot.joint_names) if lin.stable else None,
            "disk_multiloop": dk["multiloop"],
            "disk_per_joint_alpha": [x["alpha"] for x in dk["loops"]]})
        wmap = workspace_map(robot, spec, alpha=np.linspace(0.4, 1.6, 7), n_poses=N_POSES,
                             viscous=runs.FV, gravity="linearised")
        ws.append({"controller": label, **wmap.summary()})
        if name == "pd" or label.startswith("STD DOB k = 1 (the paper's)"):
            continue  # PD: nothing to fail; the paper's STD DOB: unstable at nominal already
        res = robust("two_link", controller=_spelling(name, params), vary=list(VARY), n=n,
                     seed=0, T=T, duration=runs.HORIZON, Kp=runs.KP, Kd=runs.KD,
                     mhat="constant_part", mhat_scale=scale, start=list(runs.Q0),
                     goal=list(runs.Q_GOAL), substeps=sub)
        mc.append({**res.to_dict(), "controller": label, "spelling": res.summary["controller"]})
        if "recommended" in label:
            mc_fig = res
    std = LoopSpec("stddob", Mh, T, Kp=runs.KP, Kd=runs.KD, K=1.0)
    g = robot.gravity(robot.configuration(list(runs.Q_GOAL)))
    lc = {"saturated": limit_cycles(std, plant, tau_limit=robot.effort_limits, tau_bias=g),
          "coulomb_no_limit": limit_cycles(std, plant, coulomb=runs.FC,
                                           amplitudes=np.geomspace(1e-5, 3.0, 30))}
    sim = {}
    if large is not None:
        sim = {"saturated": (large.get("variants") or {}).get("saturated"),
               "paper": large.get("limit_cycle"),
               "no_coulomb": (large.get("variants") or {}).get("no_coulomb")}
    for v in lc.values():
        v.pop("scans", None)
    return {"T": T, "substeps": sub, "n_plants": n, "vary": list(VARY),
            "alpha_safe": alpha_safe, "margins": margins, "monte_carlo": mc,
            "workspace": ws, "limit_cycles": lc, "simulated_cycles": sim,
            "_figure": mc_fig}


def _f(x: Any, fmt: str = ".3g") -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def markdown(d: dict[str, Any]) -> list[str]:
    """The section's lines."""
    T = d["T"]
    out = ["## Robustness: the arm that is not quite the paper's arm", "",
           f"At T = {T * 1e3:g} ms, the paper's arm and move, friction eq. (22), M̂ eq. (24) "
           f"(TDE-safe: alpha = {d['alpha_safe']:.3g}); `tddob.paper.robustness`, "
           "docs/robustness.md.", "",
           "**Margins at the goal** (gravity linearised, viscous 3 N m s/rad; the loop broken "
           "at the torque input; disk margins with every actuator perturbed at once, mu by "
           "D scaling; FRAGILE: phase margin < 10° or delay margin < T on a joint):", "",
           "| loop | stable | min phase margin | min delay margin | disk margin, all joints "
           "(gain, phase) | fragile |", "|---|---|---|---|---|---|"]
    for m in d["margins"]:
        pm = m["min_phase_margin_deg"]
        dm = m["min_delay_margin_s"]
        dk = m["disk_multiloop"]
        frag = ("–" if m["fragile"] is None else "FRAGILE: " + "; ".join(m["fragile"])
                if m["fragile"] else "no")
        out.append(
            f"| {m['controller']} | {'yes' if m['stable'] else 'NO'} "
            f"(growth {m['growth_per_s']:+.3g} 1/s) | "
            f"{'–' if pm is None else f'{pm[0]:.3g}° ({pm[1]})'} | "
            f"{'–' if dm is None else f'{dm[0] * 1e3:.3g} ms ({dm[1]})'} | "
            f"alpha {_f(dk['alpha'])} (±{_f(dk['gain_margin_db'])} dB, "
            f"±{_f(dk['phase_margin_deg'])}°) | {frag} |")
    out += ["", f"**Monte Carlo** ({d['n_plants']} plants, Latin hypercube, seed 0: "
            f"{', '.join(d['vary'])}; payload at the last link, inertia per link, friction "
            "on both joints, alpha scales M̂; no torque limit, as Section V; 5 s runs judged "
            "by their verdict; predicted: the exact discrete loop of each plant at its start "
            "and goal, growing faster than a 5 s run's verdict can see):", "",
            "| loop | predicted P(unstable) | rho >= 1 on the straight path | simulated "
            "P(unstable) | agreement | verdicts | drives failure (Spearman with the runs' "
            "rates) | failure boundary |", "|---|---|---|---|---|---|---|---|"]
    for r in d["monte_carlo"]:
        pp = r["predicted"]
        kinds = ", ".join(f"{k} {v['count']}" for k, v in r["simulated"]["kinds"].items()
                          if v["count"])
        drv = ", ".join(f"{x['parameter']} ({x['spearman']:+.2f})"
                        for x in (r.get("sensitivity_simulated") or r["sensitivity"])[:2])
        b = r.get("boundary")
        bd = ("–" if not b else f"{b['parameter']} {'>' if b['fails_above'] else '<'} "
              f"{b['value']:.3g} ({100 * b['accuracy']:.0f} %)")
        out.append(
            f"| {r['controller']} | {pp['p_unstable']:.3f} [{pp['interval'][0]:.3f}, "
            f"{pp['interval'][1]:.3f}] | {pp['p_unstable_on_path']:.3f} | "
            f"{r['p_unstable']:.3f} [{r['p_unstable_interval'][0]:.3f}, "
            f"{r['p_unstable_interval'][1]:.3f}] | {100 * r['simulated']['agreement']:.0f} % | "
            f"{kinds} | {drv or '–'} | {bd} |")
    out += ["", f"**Workspace** ({d['workspace'][0]['n_poses']} poses within the joint "
            "limits, gravity linearised, viscous 3): the share of poses at which the loop is "
            "stable, per alpha (the scale of the loop's own M̂):", "",
            "| loop | " + " | ".join(f"alpha {a:.2g}" for a in d["workspace"][0]["alpha"])
            + " | stable everywhere for alpha in |",
            "|---|" + "---|" * (len(d["workspace"][0]["alpha"]) + 1)]
    for w in d["workspace"]:
        ev = w["alpha_stable_everywhere"]
        out.append(f"| {w['controller']} | " + " | ".join(
            f"{100 * x:.0f} %" for x in w["share_stable"]) + " | "
            + ("none" if ev is None else f"[{ev[0]:.2g}, {ev[1]:.2g}]") + " |")
    lc, sim = d["limit_cycles"], d["simulated_cycles"]
    sat = lc["saturated"].get("stable_cycle")
    out += ["", "**Limit cycles predicted** (describing functions of the torque limit, biased "
            "by gravity's static torque, and of Coulomb friction; harmonic balance on the "
            "sampled loop of the undamped STD DOB k = 1) beside the reproduction's 20 s runs "
            "(last 5 s):", "", "| case | predicted | simulated |", "|---|---|---|"]
    s_sat = sim.get("saturated") or {}
    out.append(
        "| URDF torque limits (1000 N m) | "
        + ("none predicted" if sat is None else
           f"stable cycle {sat['amplitudes_rad'][0]:.3g} rad, {sat['frequency_hz']:.3g} Hz")
        + " | " + (f"{_f(s_sat.get('amplitude_last_5s_rad'))} rad, "
                   f"{_f(s_sat.get('frequency_Hz'))} Hz" if s_sat else "–") + " |")
    s_p = sim.get("paper") or {}
    s_n = sim.get("no_coulomb") or {}
    out.append(
        f"| Section V (no limit), Coulomb 5 N m | {lc['coulomb_no_limit']['verdict']} | "
        + (f"{_f(s_p.get('amplitude_last_5s_rad'))} rad, {_f(s_p.get('frequency_Hz'))} Hz "
           f"(without Coulomb: {_f(s_n.get('amplitude_last_5s_rad'))} rad)" if s_p else "–")
        + " |")
    a_p, a_n = s_p.get("amplitude_last_5s_rad"), s_n.get("amplitude_last_5s_rad")
    if a_p and a_n and 0.8 <= a_n / a_p <= 1.25:
        out += ["", f"Section V's cycle ({a_p:.3g} rad) is bounded by neither: its runs have no "
                "torque limit, so nothing saturates, and the run without Coulomb friction "
                f"keeps the same cycle ({a_n:.3g} rad). docs/robustness.md: nor does the "
                "configuration dependence of M(q) over the swing bound it; left out are the "
                "velocity-squared Coriolis and centrifugal torques."]
    out += ["", "![robustness](fig_robustness.png)", ""]
    return out


def run_and_write(out: str | Path, T: float = 1e-3, *, substeps: int | None = None,
                  recommended: dict[str, Any] | None = None,
                  large: dict[str, Any] | None = None,
                  n: int | None = None) -> tuple[dict[str, str], dict[str, Any]]:
    """Compute the section's numbers, write ``robustness.json`` and ``fig_robustness.png``
    into ``out``: (the files written, the numbers for :func:`markdown`); the reproduction
    puts the section and its numbers into claims.json."""
    from tddob.io import json_ready, write_json

    out = Path(out)
    d = compute(T, substeps=substeps, n=n, recommended=recommended, large=large)
    fig = d.pop("_figure")
    files = {"robustness.json": str(write_json(out / "robustness.json", json_ready(d)))}
    if fig is not None:
        fig.plot(out / "fig_robustness.png")
        files["fig_robustness.png"] = str(out / "fig_robustness.png")
    return files, d


def write(out: str | Path, T: float = 1e-3, *, substeps: int | None = None,
          report: str | Path | None = None, recommended: dict[str, Any] | None = None,
          large: dict[str, Any] | None = None, n: int | None = None) -> dict[str, str]:
    """Compute the section, write ``robustness.json`` and ``fig_robustness.png`` into
    ``out`` and append the section to ``report`` (REPORT.md) when given."""
    from tddob.io import write_text

    files, d = run_and_write(out, T, substeps=substeps, recommended=recommended, large=large,
                             n=n)
    if report is not None:
        text = Path(report).read_text(encoding="utf-8").rstrip("\n")
        write_text(report, text + "\n\n" + "\n".join(markdown(d)) + "\n")
    return files
