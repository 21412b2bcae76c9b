"""The paper reproduction's report: metrics, claim verdicts, figures, REPORT.md.

Nothing here is written by hand: every verdict is computed from the runs by the
criteria below (each criterion is stated in the report next to its numbers), and the
"mechanism" of each claim comes from ``tddob.analysis`` (the exact discrete closed loop)
and ``tddob.model.inertia.tde_condition``.

Verdicts: ``reproduced``; ``not reproduced``; ``reproduced only under the idealisation``
(holds for the ``ideal`` acceleration reading, which a sampled controller cannot have,
and fails for the causal one); ``reproduced only within the paper's time window`` (holds
over the paper's 5 s, fails over 20 s).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tddob.paper import runs
from tddob.paper.claims import (
    IDEAL_ONLY,
    NOT_REPRODUCED,
    REPRODUCED,
    VERDICTS,
    WINDOW_ONLY,
    rounded,
    verdict_of,
)
from tddob.plotting import bin_max, save, subplots

__all__ = ["REPRODUCED", "NOT_REPRODUCED", "IDEAL_ONLY", "WINDOW_ONLY", "VERDICTS",
           "window", "run_metrics", "evaluate_claims", "verdict_of", "write_outputs",
           "SS_BAND", "ZERO_BAND", "OSC_OVERSHOOT"]


#: a "clear" or "compensated" error is judged against 2 % of the move (the settling band)
SS_BAND = 0.02
#: "zero" steady-state error: within 0.5 % of the move
ZERO_BAND = 0.005
#: an oscillating transient: overshoot above 5 % of the move on some joint
OSC_OVERSHOOT = 5.0


# ------------------------------------------------------------------------------ metrics
def window(result: Any, t_end: float) -> Any:
    """The part of a Result with t <= t_end (a new Result)."""
    keep = result.t <= t_end + 1e-12
    fields = {}
    for f in dataclasses.fields(result):
        v = getattr(result, f.name)
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == result.t.shape[0]:
            fields[f.name] = v[keep]
    return dataclasses.replace(result, **fields)


def _abs_e_at(result: Any, t: float) -> np.ndarray:
    """|e| at the last logged instant <= t, per joint; NaN if the run ended before t."""
    if result.t.size == 0 or result.t[-1] < t - 1e-9:
        return np.full(result.nv, math.nan)
    k = int(np.searchsorted(result.t, t + 1e-12, side="right")) - 1
    return np.abs(result.error[k])


def _max_abs_e_between(result: Any, t0: float, t1: float) -> np.ndarray:
    if result.t.size == 0 or result.t[-1] < t1 - 1e-9:
        return np.full(result.nv, math.inf)  # diverged before t1: no bound holds
    m = (result.t >= t0 - 1e-12) & (result.t <= t1 + 1e-12)
    return np.max(np.abs(result.error[m]), axis=0)


def run_metrics(result: Any, horizon: float) -> list[dict[str, Any]]:
    """Per joint, over [0, horizon]: the reproduction's metrics (see REPORT.md)."""
    from tddob.metrics import joint_metrics

    w = window(result, horizon)
    diverged = result.diverged_at is not None and result.diverged_at <= horizon + 1e-12
    base = joint_metrics(w, ss_window=0.5) if w.t.size else [{} for _ in range(result.nv)]
    rows = []
    e15, e2, e5, eh = (_abs_e_at(w, t) for t in (1.5, 2.0, 5.0, horizon))
    after1 = _max_abs_e_between(w, 1.0, horizon)
    after15 = _max_abs_e_between(w, 1.5, horizon)
    after2 = _max_abs_e_between(w, 2.0, horizon)
    tail = _max_abs_e_between(w, horizon - 5.0, horizon)
    for j in range(result.nv):
        b = base[j]
        rows.append({
            "joint": j + 1,
            "rms": b.get("rms_error", math.nan),
            "max_e_after_1s": float(after1[j]),
            "max_e_after_1.5s": float(after15[j]),
            "max_e_after_2s": float(after2[j]),
            "max_e_last_5s": float(tail[j]),
            "e_at_1.5s": float(e15[j]), "e_at_2s": float(e2[j]), "e_at_5s": float(e5[j]),
            "e_at_end": float(eh[j]),
            "ss_error": abs(b.get("ss_error", math.nan)),
            "settling_time": b.get("settling_time", math.nan),
            "overshoot_pct": b.get("overshoot_pct", math.nan),
            "peak_torque": b.get("peak_torque", math.nan),
            "diverged": bool(diverged),
            "diverged_at": result.diverged_at if diverged else None,
        })
    return rows


# ------------------------------------------------------------------------------- claims
def _col(rows: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    return np.array([r[key] for r in rows], dtype=float)


def _any_div(rows: Sequence[Mapping[str, Any]]) -> bool:
    return any(r["diverged"] for r in rows)


def evaluate_claims(m5: Mapping[str, Sequence[Mapping[str, Any]]],
                    m20: Mapping[str, Sequence[Mapping[str, Any]]], *,
                    step: Sequence[float] | None = None,
                    gain_ratio: float | None = None,
                    accumulator_residual: float | None = None,
                    mechanisms: Mapping[str, str] | None = None) -> list[dict[str, Any]]:
    """The claims C1-C6 with verdicts, from per-run metrics over 5 s (m5) and 20 s (m20).

    Args:
        m5, m20: run key -> per-joint rows of :func:`run_metrics`.
        step: the move per joint [rad] (default the paper's).
        gain_ratio: STD DOB's effective proportional gain over PD's (C6).
        accumulator_residual: max |tau_k - tau_{k-1} - K M̂ Ū_s,k| / max |tau| on the
            k = 1 run (C6: the law really is an accumulator).
        mechanisms: claim id -> text from the analysis (added to each claim).
    """
    s = np.asarray(runs.steps() if step is None else step, dtype=float)
    mech = dict(mechanisms or {})
    claims: list[dict[str, Any]] = []

    def add(cid: str, text: str, figure: str, criterion: str, numbers: dict[str, Any],
            verdict: str) -> None:
        claims.append({"id": cid, "claim": text, "figure": figure, "criterion": criterion,
                       "numbers": {k: rounded(v) for k, v in numbers.items()}, "verdict": verdict,
                       "mechanism": mech.get(cid, "")})

    # C1: PD leaves clear errors in both joints
    def c1(m: Mapping[str, Any]) -> tuple[bool, np.ndarray]:
        e = _col(m["pd"], "e_at_end")
        return bool(not _any_div(m["pd"]) and np.all(e > SS_BAND * s)), e

    ok5, e5 = c1(m5)
    ok20, e20 = c1(m20)
    add("C1", "PD leaves clear tracking errors in both joints", "Fig. 7",
        f"|e| at the end of the window > {SS_BAND:.0%} of the move on both joints "
        f"(move = {np.round(s, 4).tolist()} rad), no divergence",
        {"e_at_5s": e5, "e_at_20s": e20, "threshold": SS_BAND * s}, verdict_of(ok5, ok20))

    # C2: TD DOB compensates modelling error and friction
    def c2(m: Mapping[str, Any], key: str) -> bool:
        rows = m[key]
        e = _col(rows, "e_at_end")
        return bool(not _any_div(rows) and np.all(e <= SS_BAND * s)
                    and np.all(_col(rows, "rms") < _col(m["pd"], "rms"))
                    and np.all(e < 0.1 * _col(m["pd"], "e_at_end")))

    s5, s20 = c2(m5, "tddob_sensor"), c2(m20, "tddob_sensor")
    i5, i20 = c2(m5, "tddob_ideal"), c2(m20, "tddob_ideal")
    f5, f20 = c2(m5, "tddob_safe"), c2(m20, "tddob_safe")
    add("C2", "TD DOB compensates the errors from modelling error and friction", "Fig. 8",
        f"no divergence, |e| at the end <= {SS_BAND:.0%} of the move and < 10 % of PD's, "
        "RMS below PD's, both joints; judged on the causal `sensor` reading with eq. (24)'s "
        "M̂ (the paper's M̂), the `ideal` reading deciding 'only under the idealisation'",
        {"sensor_eq24_holds_5s": s5, "sensor_eq24_holds_20s": s20,
         "ideal_holds_5s": i5, "ideal_holds_20s": i20,
         "sensor_tde_safe_holds_5s": f5, "sensor_tde_safe_holds_20s": f20,
         "sensor_eq24_diverged_at": m20["tddob_sensor"][0]["diverged_at"],
         "e_at_5s_ideal": _col(m5["tddob_ideal"], "e_at_end"),
         "e_at_5s_tde_safe": _col(m5["tddob_safe"], "e_at_end"),
         "e_at_5s_pd": _col(m5["pd"], "e_at_end")},
        verdict_of(s5, s20, ideal_ok=i5 and i20))

    # C3: STD DOB with the exact inertia oscillates in the transient, follows after 2 s
    def c3(m: Mapping[str, Any]) -> tuple[bool, bool, bool]:
        rows = m["stddob_exact"]
        osc = bool(np.any(_col(rows, "overshoot_pct") > OSC_OVERSHOOT))
        follows = bool(not _any_div(rows) and np.all(_col(rows, "max_e_after_2s") <= SS_BAND * s))
        tail = bool(not _any_div(rows) and np.all(_col(rows, "max_e_last_5s") <= SS_BAND * s))
        return osc, follows, tail

    osc5, fol5, _ = c3(m5)
    _, fol20, tail20 = c3(m20)
    add("C3", "STD DOB with the exact inertia oscillates in the transient and follows the "
        "desired position after 2 s", "Fig. 9",
        f"overshoot > {OSC_OVERSHOOT:g} % of the move on some joint, and max |e| after 2 s "
        f"<= {SS_BAND:.0%} of the move on both joints; over 20 s also in the last 5 s",
        {"overshoot_pct": _col(m5["stddob_exact"], "overshoot_pct"),
         "max_e_after_2s_5s_window": _col(m5["stddob_exact"], "max_e_after_2s"),
         "max_e_last_5s_of_20s": _col(m20["stddob_exact"], "max_e_last_5s"),
         "diverged_at": m20["stddob_exact"][0]["diverged_at"]},
        verdict_of(osc5 and fol5, fol20 and tail20))

    # C4: constant M̂ (k = 1) reduces the deviated error compared with the exact inertia
    def c4(m: Mapping[str, Any]) -> bool:
        return bool(not _any_div(m["stddob_k1"]) and
                    np.all(_col(m["stddob_k1"], "rms") < _col(m["stddob_exact"], "rms")))

    add("C4", "STD DOB with the constant M̂ reduces the deviated error compared with the "
        "exact inertia", "Fig. 10",
        "RMS error of k = 1 with eq. (24)'s M̂ below that with M(q), both joints, no divergence",
        {"rms_k1_5s": _col(m5["stddob_k1"], "rms"),
         "rms_exact_5s": _col(m5["stddob_exact"], "rms"),
         "rms_k1_20s": _col(m20["stddob_k1"], "rms"),
         "rms_exact_20s": _col(m20["stddob_exact"], "rms")},
        verdict_of(c4(m5), c4(m20)))

    # C5: k = 2 reduces the oscillation, zero steady-state error after 1.5 s; k = 3 better
    def c5(m: Mapping[str, Any], long: bool) -> bool:
        k1, k2, k3 = m["stddob_k1"], m["stddob_k2"], m["stddob_k3"]
        if _any_div(k2) or _any_div(k3):
            return False
        less_osc = float(np.max(_col(k2, "overshoot_pct"))) < float(
            np.max(_col(k1, "overshoot_pct")))
        key = "max_e_last_5s" if long else "max_e_after_1.5s"
        zero = bool(np.all(_col(k2, key) <= ZERO_BAND * s))
        better = bool(np.all(_col(k3, "rms") <= _col(k2, "rms")) and
                      np.all(_col(k3, key) <= _col(k2, key)))
        return less_osc and zero and better

    add("C5", "k = 2 reduces the oscillation and reaches zero steady-state error after 1.5 s; "
        "k = 3 is better still", "Fig. 11",
        f"max overshoot of k = 2 below k = 1's; max |e| after 1.5 s <= {ZERO_BAND:.1%} of the "
        "move for k = 2 on both joints (over 20 s: in the last 5 s); k = 3 no worse than k = 2 "
        "in RMS and in that max, both joints",
        {"overshoot_pct_k1": _col(m5["stddob_k1"], "overshoot_pct"),
         "overshoot_pct_k2": _col(m5["stddob_k2"], "overshoot_pct"),
         "max_e_after_1.5s_k2": _col(m5["stddob_k2"], "max_e_after_1.5s"),
         "max_e_after_1.5s_k3": _col(m5["stddob_k3"], "max_e_after_1.5s"),
         "zero_threshold": ZERO_BAND * s,
         "rms_k2_5s": _col(m5["stddob_k2"], "rms"), "rms_k3_5s": _col(m5["stddob_k3"], "rms"),
         "max_e_last_5s_of_20s_k2": _col(m20["stddob_k2"], "max_e_last_5s"),
         "max_e_last_5s_of_20s_k3": _col(m20["stddob_k3"], "max_e_last_5s")},
        verdict_of(c5(m5, False), c5(m20, True)))

    # C6: STD DOB acts as high-gain feedback
    hg = gain_ratio is not None and gain_ratio >= 10.0
    acc = accumulator_residual is not None and accumulator_residual < 1e-9
    add("C6", "STD DOB acts as high-gain feedback", "Sec. IV-B, VII",
        "the simulated torque obeys the accumulator tau_k = tau_(k-1) + K M̂ Ū_s,k "
        "(relative residual < 1e-9 while unsaturated), which makes it a PI law with "
        "proportional gain K M̂ Kd / T on e; high gain: that gain is >= 10x PD's M̂ Kp",
        {"effective_gain_ratio": gain_ratio, "accumulator_residual": accumulator_residual},
        REPRODUCED if (hg and acc) else NOT_REPRODUCED)
    return claims


# ------------------------------------------------------------------------------ figures
def panel_letter(k: int) -> str:
    """The letter of a figure's k-th panel (row by row): a, b, c, ... (every panel its own)."""
    return "abcdefghijklmnopqrstuvwxyz"[k]


#: line styles / markers cycled over the series of one figure (every curve visible)
_STYLES = (("C0", "-", "o"), ("C3", "--", "s"), ("C2", "-.", "^"), ("C1", ":", "v"))


def _envelope_or_line(ax: Any, t: np.ndarray, y: np.ndarray, style: tuple[str, str, str],
                      label: str) -> None:
    """A line, or where y oscillates faster than the axis can draw (> ~50 cycles), its
    running min-max envelope about the running mean (three periods wide), the mean as the
    line."""
    from scipy.ndimage import maximum_filter1d, minimum_filter1d, uniform_filter1d

    col, ls, mk = style
    flips = int(np.sum(np.diff(np.sign(np.diff(y))) != 0)) if y.size > 2 else 0
    if flips <= 100 or t.size < 2000:
        ax.plot(t, y, color=col, ls=ls, lw=1.4, marker=mk, markevery=max(1, t.size // 12),
                ms=4, label=label)
        return
    width = max(3, int(3 * 2 * t.size / flips))  # three periods, in samples
    mean = uniform_filter1d(y, width, mode="nearest")  # the slow motion ...
    lo = mean + minimum_filter1d(y - mean, width, mode="nearest")  # ... and the band around it
    hi = mean + maximum_filter1d(y - mean, width, mode="nearest")
    ax.fill_between(t, lo, hi, color=col, alpha=0.3, lw=0,
                    label=f"{label}\n(min-max envelope: oscillates faster than drawn)")
    ax.plot(t, mean, color=col, ls=ls, lw=1.0, marker=mk,
            markevery=max(1, t.size // 12), ms=4)


def figure_tracking(results: Mapping[str, Any], keys: Sequence[str], title: str,
                    path: Path | None = None, horizon: float = runs.HORIZON) -> Any:
    """Joint 1 and joint 2, desired vs actual, one row per run (the Figure if no path).

    Each run has its own row (no curve hides another); a run that oscillates faster than
    the axis can draw is shown as its min-max envelope."""
    fig, axes = subplots(len(keys), 2, size=(10, 2.9 * len(keys) + 0.6))
    labels = {r.key: r.label for r in runs.RUNS}
    for i, key in enumerate(keys):
        w = window(results[key], horizon)
        for j in range(2):
            ax = axes[i, j]
            _envelope_or_line(ax, w.t, w.theta[:, j], _STYLES[i % len(_STYLES)],
                              f"actual: {labels[key]}")
            ax.plot(w.t, w.q_ref[:, j], "k--", lw=1, label="desired")
            dv = results[key].diverged_at
            if dv is not None and dv <= horizon:
                ax.axvline(dv, color="r", ls=":", lw=1)
                ax.annotate(f"diverged {dv:.2f} s", (dv, 0.5), xycoords=("data", "axes fraction"),
                            color="r", fontsize=8, rotation=90)
            ax.set_title(f"({panel_letter(2 * i + j)}) Joint {j + 1}: {labels[key]}", fontsize=9)
            ax.set_xlabel("time [s]")
            ax.set_ylabel("position [rad]")
            ax.set_xlim(0, horizon)
            ax.grid(alpha=0.3)
            lo, hi = min(runs.Q0[j], runs.Q_GOAL[j]), max(runs.Q0[j], runs.Q_GOAL[j])
            pad = 0.6 * (hi - lo)
            ax.set_ylim(lo - pad, hi + pad)
        axes[i, 0].legend(fontsize=7, loc="lower right")
    fig.suptitle(title)
    return save(fig, path)


def figure_friction(result: Any, path: Path | None = None,
                    horizon: float = runs.HORIZON) -> Any:
    """The paper's Fig. 6 from a run (the Figure if no path)."""
    fig, axes = subplots()
    w = window(result, horizon)
    for j in range(2):
        ax = axes[0, j]
        ax.plot(w.t, w.friction[:, j], lw=1)
        ax.set_title(f"Joint {j + 1}")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("friction torque [N m]")
        ax.grid(alpha=0.3)
    fig.suptitle("Fig. 6: friction torque f = 5 sgn(q̇) + 3 q̇ at the sampling instants (PD run)")
    return save(fig, path)


def figure_errors(results: Mapping[str, Any], path: Path | None = None,
                  horizon: float = runs.HORIZON, title: str = "Tracking error") -> Any:
    """max |e| per 50 ms (the upper envelope: an oscillation is drawn by its size, not as a
    solid band) on a log scale, PD/TD DOB and STD DOB on separate rows."""
    labels = {r.key: r.label for r in runs.RUNS}
    groups = [[k for k in results if not k.startswith("stddob")],
              [k for k in results if k.startswith("stddob")]]
    groups = [g for g in groups if g]
    fig, axes = subplots(len(groups), 2, size=(11, 3.6 * len(groups) + 0.4))
    bin_s = 0.05
    for gi, keys in enumerate(groups):
        for j in range(2):
            ax = axes[gi, j]
            for i, key in enumerate(keys):
                w = window(results[key], horizon)
                if not w.t.size:
                    continue
                tb, eb = bin_max(w.t, np.abs(w.error[:, j]), bin_s)
                col, ls, mk = _STYLES[i % len(_STYLES)]
                every = max(1, tb.size // 10)
                ax.semilogy(tb, np.maximum(eb, 1e-8), color=col, ls=ls, lw=1.4 + 0.8 * (i == 0),
                            marker=mk, markevery=(i * every // max(1, len(keys)), every), ms=5,
                            label=labels.get(key, key))
            ax.set_title(f"Joint {j + 1}: max |e| per {bin_s * 1e3:g} ms", fontsize=9)
            ax.set_xlabel("time [s]")
            ax.set_ylabel("|q_d - q| [rad]")
            ax.set_ylim(1e-7, 1e2)
            ax.grid(alpha=0.3, which="both")
        axes[gi, 1].legend(fontsize=7, loc="upper right")
    fig.suptitle(title)
    return save(fig, path)


# ------------------------------------------------------------------------------ outputs
def _md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    def f(x: Any) -> str:
        if isinstance(x, float):
            if not math.isfinite(x):
                return "—"
            return f"{x:.4g}"
        if x is None:
            return "—"
        return str(x)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(f(x) for x in r) + " |" for r in rows]
    return "\n".join(lines)


METRIC_COLUMNS = ("rms", "max_e_after_1s", "e_at_1.5s", "e_at_2s", "e_at_5s", "ss_error",
                  "settling_time", "overshoot_pct", "peak_torque", "diverged", "diverged_at")


def metrics_rows(m: Mapping[str, Sequence[Mapping[str, Any]]], horizon: float,
                 T: float) -> list[dict[str, Any]]:
    labels = {r.key: r.label for r in runs.RUNS}
    out = []
    for key, rows in m.items():
        for r in rows:
            out.append({"run": key, "label": labels.get(key, key), "T": T,
                        "horizon": horizon, **{c: r[c] for c in ("joint", *METRIC_COLUMNS)}})
    return out


def write_outputs(out: Path, *, T: float, results: Mapping[str, Any],
                  claims: Sequence[Mapping[str, Any]], metrics5: Any, metrics20: Any,
                  verdicts_by_T: Mapping[float, Mapping[str, str]],
                  analysis_rows: Sequence[Mapping[str, Any]], tde: Mapping[str, Any],
                  recommendation: Mapping[str, Any] | None, wall_time: float,
                  extras: Mapping[str, Any] | None = None) -> dict[str, str]:
    """Write figures, metrics.csv/md, claims.json and REPORT.md into ``out`` (atomically).

    ``extras`` (from :func:`tddob.paper.reproduce.thesis_claims` and
    :func:`tddob.paper.reproduce.large_amplitude_numbers`): ``noise`` (a NoiseStudy),
    ``section6`` (law -> Results), ``large`` (numbers, with the runs under ``_``-keys),
    ``headline`` (the README's numbers), ``convergence`` (the half-step checks), ``sections``
    (other studies' REPORT sections, see :func:`render_report`) and ``files`` (what those
    studies wrote: name -> path).
    """
    from tddob.io import json_ready, write_json, write_text

    out.mkdir(parents=True, exist_ok=True)
    ex = dict(extras or {})
    files: dict[str, Path] = {k: Path(v) for k, v in (ex.get("files") or {}).items()}
    files["fig6"] = figure_friction(results["pd"], out / "fig6.png")
    files["fig7"] = figure_tracking(results, ["pd"], "Fig. 7: uncompensated case (PD)",
                                    out / "fig7.png")
    files["fig8"] = figure_tracking(
        results, ["tddob_ideal", "tddob_sensor", "tddob_safe"],
        "Fig. 8: TD DOB, M̂ eq. (24) (ideal q̈ = the paper's idealisation; sensor q̈ = "
        "causal) and TDE-safe alpha M̂",
        out / "fig8.png")
    files["fig9"] = figure_tracking(results, ["stddob_exact"],
                                    "Fig. 9: STD DOB with the exact inertia M(q)", out / "fig9.png")
    files["fig10"] = figure_tracking(results, ["stddob_k1"],
                                     "Fig. 10: STD DOB, k = 1, constant M̂ (eq. 24)",
                                     out / "fig10.png")
    files["fig11"] = figure_tracking(results, ["stddob_k2", "stddob_k3"],
                                     "Fig. 11: STD DOB, k = 2 and k = 3, constant M̂ (eq. 24)",
                                     out / "fig11.png")
    files["long_horizon"] = figure_errors(
        results, out / "long_horizon.png", runs.LONG_HORIZON,
        f"All runs over {runs.LONG_HORIZON:g} s (the paper's window is 5 s)")
    files["errors"] = figure_errors(results, out / "errors.png", runs.HORIZON,
                                    "Tracking error, the paper's 5 s window")
    if ex.get("noise") is not None:
        from tddob.paper.noise_study import figure_noise

        files["fig_noise"] = figure_noise(ex["noise"], out / "fig_noise.png")
    if ex.get("section6") is not None:
        from tddob.paper import section6

        files["fig12"] = section6.figure12(ex["section6"], out / "fig12.png")
        files["fig13"] = section6.figure13(ex["section6"], out / "fig13.png")
    large = ex.get("large")
    if large:
        from tddob.paper.large_amplitude import figure_large_amplitude

        files["fig_large_amplitude"] = figure_large_amplitude(
            large["_long_run"], large["_sticking"], large["linear_growth_per_s"],
            out / "fig_large_amplitude.png")
        large = {k: v for k, v in large.items() if not k.startswith("_")}
    rows = metrics_rows(metrics5, runs.HORIZON, T) + metrics_rows(metrics20, runs.LONG_HORIZON, T)
    if recommendation and recommendation.get("metrics20"):
        rows += [dict(r, run="recommended", label=recommendation["label"])
                 for r in metrics_rows({"recommended": recommendation["metrics20"]},
                                       runs.LONG_HORIZON, T)]
    from tddob.metrics import to_csv

    files["metrics.csv"] = write_text(out / "metrics.csv", to_csv(rows))
    header = ["run", "horizon [s]", "joint", *METRIC_COLUMNS]
    md = _md_table(header, [[r["run"], r["horizon"], r["joint"], *[r[c] for c in METRIC_COLUMNS]]
                            for r in rows])
    files["metrics.md"] = write_text(out / "metrics.md", "# Metrics (errors in rad, torque in "
                                     "N m, times in s)\n\n" + md + "\n")
    claims_doc = json_ready({
        "T": T, "wall_time": wall_time, "claims": list(claims),
        "verdicts_by_T": {f"{k * 1e3:g} ms": v for k, v in verdicts_by_T.items()},
        "tde_condition_eq24": dict(tde), "analysis_rows": list(analysis_rows),
        "recommendation": recommendation, "large_amplitude": large,
        "headline": ex.get("headline"), "convergence": ex.get("convergence"),
        "sections": list(ex.get("sections") or []), "figures": sorted(files),
        "noise_study_rows": None if ex.get("noise") is None else ex["noise"].rows})
    files["claims.json"] = write_json(out / "claims.json", claims_doc)
    files["REPORT.md"] = write_text(out / "REPORT.md", render_report(claims_doc))
    return {k: str(v) for k, v in files.items()}


def _nan_for_none(x: Any, key: str = "") -> Any:
    """JSON's None back to NaN in numeric leaves (not where None means "did not diverge")."""
    if isinstance(x, dict):
        return {k: _nan_for_none(v, k) for k, v in x.items()}
    if isinstance(x, list):
        return [_nan_for_none(v, key) for v in x]
    if x is None and "diverged" not in key:
        return math.nan
    return x


def render_report(doc: Mapping[str, Any]) -> str:
    """REPORT.md from claims.json's document (every number in it comes from there).

    ``doc["sections"]``: further sections (``{"id", "markdown", "numbers"}``, the markdown
    with its own "## " heading, every number in it from its ``numbers``) that other studies
    add, rendered after the large-amplitude section in their order."""
    verdicts = {float(k.split()[0]) * 1e-3: v for k, v in doc["verdicts_by_T"].items()}
    large = doc.get("large_amplitude")
    return _report_md(
        T=doc["T"], claims=doc["claims"], verdicts_by_T=verdicts,
        analysis_rows=doc["analysis_rows"], tde=_nan_for_none(doc["tde_condition_eq24"]),
        recommendation=doc.get("recommendation"), wall_time=doc["wall_time"],
        large=_nan_for_none(large) if large else None, figures=doc.get("figures", ()),
        sections=doc.get("sections") or (), convergence=doc.get("convergence"))


def _recommendation_md(recommendation: Mapping[str, Any] | None) -> list[str]:
    """The recommendation section: why, its metrics, and every candidate's numbers."""
    parts: list[str] = ["", "## What the toolkit recommends instead", ""]
    if recommendation and recommendation.get("why"):
        parts += [recommendation["why"], ""]
        if recommendation.get("metrics20"):
            parts.append(_md_table(
                ["joint", "RMS (20 s) [rad]", "max abs(e), last 5 s [rad]", "abs(e) at 20 s [rad]",
                 "peak torque [N m]", "diverged"],
                [[r["joint"], r["rms"], r["max_e_last_5s"], r["e_at_end"], r["peak_torque"],
                  r["diverged"]] for r in recommendation["metrics20"]]))
    else:
        parts.append("No candidate was predicted stable at every checked configuration.")
    if recommendation and recommendation.get("candidates"):
        parts += ["", "Every candidate (saturation on; torques in N m, velocities in rad/s):", ""]
        parts.append(_md_table(
            ["candidate", "predicted growth [1/s]", "worst RMS error [rad]",
             "peak torque [N m]", "peak chatter, 0.5 s pieces [N m]", "chatter, last 5 s [N m]",
             "max abs(q̇) [rad/s]",
             "saturated fraction", "admissible"],
            [[c["label"], c["predicted_growth_per_s"], c.get("worst_rms_rad"),
              _vec(c.get("peak_torque_Nm")), _vec(c.get("chatter_Nm")),
              _vec(c.get("chatter_last_5s_Nm")),
              _vec(c.get("max_abs_v_rad_s")), _vec(c.get("saturated_fraction")),
              "yes" if c["admissible"] else f"no: {c['why_not']}"]
             for c in recommendation["candidates"]]))
    return parts


def _report_md(*, T: float, claims: Sequence[Mapping[str, Any]],
               verdicts_by_T: Mapping[float, Mapping[str, str]],
               analysis_rows: Sequence[Mapping[str, Any]], tde: Mapping[str, Any],
               recommendation: Mapping[str, Any] | None,
               wall_time: float, large: Mapping[str, Any] | None = None,
               figures: Sequence[str] = (),
               sections: Sequence[Mapping[str, str]] = (),
               convergence: Mapping[str, Any] | None = None) -> str:
    from tddob import __version__

    Ts = sorted(verdicts_by_T)
    parts = [
        "# Reproduction of Jung, Bae & Tomizuka, Sections V and VI (STD DOB)",
        "",
        f"Generated by `tddob reproduce` (tddob {__version__}) in {wall_time:.0f} s. Every "
        "verdict below is computed from the runs by the stated criterion; nothing is written "
        "by hand.",
        "",
        "## Scenario",
        "",
        f"two_link (point masses 5 kg, links 0.4 m, gravity on), friction eq. (22) "
        f"f = {runs.FC:g} sgn(q̇) + {runs.FV:g} q̇ on both joints, M̂ = eq. (24) = "
        "[[2.4, 0.8], [0.8, 0.8]] (`constant_part`, exact), q(0) = "
        f"{list(runs.Q0)}, step to q_d = {list(runs.Q_GOAL)}, Kp = {runs.KP:g}, "
        f"Kd = {runs.KD:g}. Sampling time T = {T * 1e3:g} ms (the paper never states T), "
        f"plant integrated with h = T / {runs.default_substeps(T)} (semi-implicit Euler), "
        "controllers sampled with zero-order hold and the one-sample delay exact.",
        "",
        "TD DOB's acceleration (eq. 14 prints q̇, eq. 16 shows q̈ is meant) is run in two "
        "readings: `ideal`, the acceleration tau(t) itself produces (the paper's "
        "continuous-time derivation: **an idealisation**, an algebraic loop the simulator "
        "closes with the plant's own dynamics), and `sensor`, the accelerometer at t_k "
        "(caused by tau(t - T)): what a sampled controller has. A third run uses `sensor` "
        "with a TDE-safe M̂ (`tde_safe`).",
        "",
        "**Actuator limits, decided per run**: the Section V runs (C1-C6, Figs. 6-11) are "
        "the paper's, **unsaturated** (no actuator limit, as the paper states none; "
        "`tau_limit=None` passed explicitly); the noise runs (C7) are on the same plant, also "
        "unsaturated; the Section VI experiment (C8) and the recommendation run **with "
        "saturation on** at the URDF's effort limits.",
        "",
        f"**The noise claim (C7)**: the same arm and step, {_c7_window(claims)}, the same "
        "sensors for every law: an encoder (2^16 counts per revolution unless swept, 0.1 "
        "count edge jitter), the drive's velocity, and for TD DOB either an accelerometer "
        "with white noise of density rho [rad/s²/√Hz] (per-sample std rho sqrt(1/(2T))) or the "
        "acceleration from the encoder (second difference, 200 rad/s first-order low-pass); "
        "see `tddob.paper.noise_study` for why these values. Seeds: 3 at the main T and at "
        "other T >= 1 ms, 2 at other T below 1 ms (the run-time budget).",
        "",
        "**Section VI (C8)**: `desktop_two_link` (robots/desktop_two_link.urdf: a geared "
        "horizontal-plane desktop arm whose reflected rotor inertias 0.230 and 0.486 kg m² "
        "make M(q) ≈ diag(0.30, 0.49) kg m², so that m̂ = (0.3, 0.5) is a plausible "
        "estimate), 45° and -30° from q = 0, M̂ = diag(0.3, 0.5), k = 1, Kp = 80, Kd = 40, "
        "harmonic-drive friction, motor-side encoders (16384 counts per motor revolution) "
        "with the velocity by difference, saturation on (20, 12) N m; see `tddob.paper.section6`.",
        "",
        "## Definitions",
        "",
        "- **pencil**: the generalised eigenvalues lambda of (M̂, M(q)), i.e. of "
        "M(q)^-1 M̂: how much of the true inertia the estimate covers in each direction.",
        "- **rho** (of the TDE condition): rho(I - M(q)^-1 M̂) = max |1 - lambda| over the "
        "pencil; the time-delay estimate converges only if rho < 1 (0 < lambda < 2). For a "
        "closed loop, rho is also the spectral radius of its discrete state matrix (the "
        "largest |eigenvalue|): stable iff rho < 1.",
        "- **growth rate**: ln(rho) / T [1/s] of the dominant closed-loop mode: > 0 means "
        "the error grows like e^(growth t), < 0 that it decays.",
        "- **TDE-safe M̂**: alpha M̂ with the largest alpha <= 1 for which "
        "rho(I - M(q)^-1 alpha M̂) <= 0.9 over the gridded workspace "
        "(`tddob.model.inertia.tde_safe`).",
        "- **chatter**: RMS of the applied torque's first difference over sqrt(2) [N m] (the "
        "torque's std for white torque noise; ~0 for a smooth torque); **peak chatter**: the "
        "largest chatter over consecutive 0.5 s pieces of a run (a transient's chatter is not "
        "diluted by a calm tail).",
        "- **saturated fraction**: the share of sampling instants at the effort limit.",
        "",
        "## Claims",
        "",
    ]
    tbl = [[c["id"], c["claim"], c["figure"], f"**{c['verdict']}**"] for c in claims]
    parts.append(_md_table(["id", "claim", "figure", f"verdict (T = {T * 1e3:g} ms)"], tbl))
    parts += ["", "### Verdicts at other sampling times", ""]
    parts.append(_md_table(["id", *[f"T = {t * 1e3:g} ms" for t in Ts]],
                           [[c["id"], *[verdicts_by_T[t].get(c["id"], "—") for t in Ts]]
                            for c in claims]))
    parts += ["", "### Criteria, numbers and mechanism", ""]
    for c in claims:
        parts += [f"**{c['id']}: {c['claim']}** ({c['figure']}) — *{c['verdict']}*", "",
                  f"- criterion: {c['criterion']}",
                  "- numbers: " + ", ".join(f"{k} = {v}" for k, v in c["numbers"].items())]
        if c.get("mechanism"):
            parts.append(f"- mechanism: {c['mechanism']}")
        parts.append("")
    parts += _convergence_md(claims, convergence)
    parts += [
        "## Mechanism: the TDE condition and the eigenvalues of each loop",
        "",
        f"TDE condition of eq. (24)'s M̂ on two_link (gridded workspace, exact worst case): "
        f"max rho(I - M(q)^-1 M̂) = {tde['max_radius']:.4f} "
        f"({'satisfied' if tde['satisfied'] else 'violated'}; "
        f"{100 * tde['violation_fraction']:.1f} % of the workspace violates it); "
        f"`tde_safe` scales M̂ by alpha = {tde['safe_alpha']:.4f}.",
        "",
        "Exact discrete closed loops (`tddob.analysis`: ZOH plant M(q0) with viscous friction "
        "3 N m s/rad, Coulomb dropped, gravity linearised, one-sample delay exact). "
        "rho = spectral radius, growth = ln(rho)/T [1/s] (> 0 grows), freq = oscillation "
        "frequency of the dominant mode:",
        "",
    ]
    parts.append(_md_table(
        ["loop", "figure", "where", "T [ms]", "rho", "growth [1/s]", "freq [Hz]", "stable"],
        [[r["controller"], r["figure"], r["where"], r["T"] * 1e3, r["rho"], r["growth"],
          r["freq"], r["stable"]] for r in analysis_rows]))
    parts += _recommendation_md(recommendation)
    if large:
        parts += ["", *_large_md(large)]
    for sec in sections:  # each with its own "## " heading
        parts += ["", sec["markdown"].rstrip("\n"), ""]
    parts += ["", "## Figures", ""]
    for key, caption in FIGURE_CAPTIONS:
        if key in figures:
            parts += [f"![{caption}]({key}.png)", "", f"*{caption}*", ""]
    parts += ["## Files", "",
              "fig6.png … fig13.png (the paper's figures; 12-13 the simulated experiment), "
              "fig_noise.png (C7), fig_large_amplitude.png, long_horizon.png (all runs over "
              "20 s), errors.png (|e| over the paper's 5 s), metrics.csv / metrics.md (every "
              "run × joint, both horizons; errors in rad, torques in N m), claims.json (this "
              "report's data).", ""]
    return "\n".join(parts)


def _c7_window(claims: Sequence[Mapping[str, Any]]) -> str:
    c7 = next((c for c in claims if c["id"] == "C7"), None)
    w = None if c7 is None else c7["numbers"].get("window_s")
    if not w:
        return "runs judged over their settled window"
    return (f"{w[1]:g} s runs judged in steady state over [{w[0]:g}, {w[1]:g}] s (the transient "
            "reported apart), with a noise-free control and the deciding runs again at half "
            "the plant step")


def _convergence_md(claims: Sequence[Mapping[str, Any]],
                    convergence: Mapping[str, Any] | None) -> list[str]:
    """The plant-step checks: per Section V run (``tddob.loop.check_convergence``), C7's
    half-step verdict, C8's refinement."""
    out = ["## The plant step: convergence checks", ""]
    if convergence:
        out += ["Every Section V run again at half the plant step "
                "(`tddob.loop.check_convergence`; C1-C6 judged again on those runs, their "
                "verdict at half the step under `verdict_at_half_step`). An unstable run "
                "does not converge as a trajectory (its growing mode amplifies any difference, "
                "rounding included); what must not change with the step is the claim's "
                "verdict:", ""]
        out += [f"- {key}: {c['text']}" for key, c in convergence.items()]
        out.append("")
    for c in claims:
        n = c["numbers"]
        if c["id"] == "C7" and "verdict_at_half_step" in n:
            out += [f"- C7: verdict at h: {n.get('verdict_at_h')}; at h / 2: "
                    f"{n.get('verdict_at_half_step')} (plant sub-steps {n.get('plant_substeps')} "
                    "and twice that)"]
        if c["id"] == "C8" and n.get("plant_step_check"):
            steps = "; ".join(
                f"h = {h['h_s'] * 1e6:.3g} µs: {'holds' if h['holds'] else 'fails'} (STD DOB "
                f"chatter {', '.join(f'{x:.3g}' for x in h['stddob_chatter_Nm'])} N m)"
                for h in n["plant_step_check"])
            out += [f"- C8 (seed 0, refined until two successive steps agree; runs at "
                    f"{n.get('plant_substeps')} sub-steps per period, converged: "
                    f"{n.get('plant_step_converged')}): {steps}"]
    out.append("")
    return out


FIGURE_CAPTIONS = (
    ("fig6", "Fig. 6: friction torque eq. (22) on the PD run"),
    ("fig7", "Fig. 7: PD, the uncompensated case"),
    ("fig8", "Fig. 8: TD DOB, one row per acceleration reading / M̂"),
    ("fig9", "Fig. 9: STD DOB with the exact inertia M(q)"),
    ("fig10", "Fig. 10: STD DOB k = 1, constant M̂ eq. (24)"),
    ("fig11", "Fig. 11: STD DOB k = 2 and k = 3, constant M̂ eq. (24)"),
    ("errors", "max |e| per 50 ms over the paper's 5 s window"),
    ("long_horizon", "max |e| per 50 ms over 20 s: what happens after the paper's window"),
    ("fig_noise", "C7: settled error and chatter against accelerometer noise and encoder counts"),
    ("fig12", "Fig. 12 (simulated experiment): tracking on desktop_two_link"),
    ("fig13", "Fig. 13 (simulated experiment): tracking errors"),
    ("fig_large_amplitude", "STD DOB k = 1: linear growth, limit cycle, Coulomb sticking"),
)


def _vec(x: Any) -> str:
    if x is None:
        return "—"
    return ", ".join(f"{v:.3g}" for v in x)


def _large_md(large: Mapping[str, Any]) -> list[str]:
    lc, st = large["limit_cycle"], large["sticking"]
    co, vi = st["coulomb"], st["viscous_only"]
    nc, sat = large["variants"]["no_coulomb"], large["variants"]["saturated"]
    sticks = (" (the arm sticks: the controller's torque stays below the Coulomb level, so "
              "the growing mode never starts)" if co["max_abs_tau_last_5s_Nm"] < runs.FC else "")

    def v3(x: Sequence[float]) -> str:
        return ", ".join(f"{v:.3g}" for v in x)

    def cycle(d: Mapping[str, Any]) -> str:
        if d["diverged_at"] is not None:
            return f"diverges at {d['diverged_at']:.2f} s"
        g = d["fitted_growth_per_s"]
        grows = (f"grows at {g:+.3f} 1/s, then" if math.isfinite(g) else
                 "shows no exponential phase between 1e-4 and 0.1 rad and")
        return (f"{grows} cycles at "
                f"{d['amplitude_last_5s_rad']:.2f} rad, {d['frequency_Hz']:.1f} Hz, |q̇| up to "
                f"{v3(d['max_abs_v_last_5s_rad_s'])} rad/s, torque up to "
                f"{v3(d['peak_torque_last_5s_Nm'])} N m")

    return [
        "## Large amplitudes: what the linear growth rate does not say", "",
        f"The analysis gives the paper's STD DOB (k = 1, M̂ eq. 24) a linear growth rate of "
        f"**{large['linear_growth_per_s']:+.3f} 1/s** (worst configuration). That describes "
        "small errors only. The 20 s run (Section V's plant, no actuator limit) grows at "
        f"**{lc['fitted_growth_per_s']:+.3f} 1/s** (fitted to its error envelope between "
        "1e-4 and 0.1 rad), then stops growing: over the last 5 s it is a **limit cycle** of "
        f"amplitude {lc['amplitude_last_5s_rad']:.2f} rad (envelope never below "
        f"{lc['min_envelope_last_5s_rad']:.2f} rad) at {lc['frequency_Hz']:.1f} Hz, with |q̇| "
        f"up to {v3(lc['max_abs_v_last_5s_rad_s'])} rad/s against the URDF's velocity limit "
        f"of {lc['velocity_limit_rad_s'][0]:g} rad/s"
        f"{' (exceeded)' if lc['velocity_limit_exceeded'] else ''} and torques up to "
        f"{v3(lc['peak_torque_last_5s_Nm'])} N m.", "",
        f"- without Coulomb friction (viscous 3 q̇ only) the same run {cycle(nc)}: Coulomb "
        "friction slows the growth but does not set the cycle; what bounds it is the arm's "
        "nonlinear dynamics at these amplitudes, not an actuator (none is on);",
        f"- with the URDF's effort limits saturating the torque, it {cycle(sat)}.", "",
        "**Coulomb sticking**: started at rest 1e-3 rad off the goal (gravity off, so that the "
        "only torque at rest is the controller's), the same controller with eq. (22)'s "
        f"friction keeps the error at {co['max_e_last_5s_rad']:.2g} rad over the last 5 s of "
        f"10 s, the torque at {co['max_abs_tau_last_5s_Nm']:.3g} N m at most against the "
        f"{runs.FC:g} N m Coulomb level{sticks}, while with the viscous part only the "
        f"error grows at {vi['fitted_growth_per_s']:+.3f} 1/s (linear analysis: "
        f"{large['linear_growth_per_s']:+.3f} 1/s at the worst configuration) to "
        f"{vi['max_e_last_5s_rad']:.2g} rad.", ""]
