"""The paper's thesis as a claim (C7): acceleration noise degrades TD DOB, STD DOB avoids it.

The abstract and Sections III-IV say that the acceleration feedback of TD DOB is noisy
enough to degrade performance and that STD DOB, by not using it, fixes that. This
module runs that comparison on the paper's arm and scenario (two_link, friction eq. 22,
the step of Section V, Kp = 80, Kd = 40) with realistic sensors, and judges it.

Sensors (every run, every controller: the same chain):

* Encoder: position quantised to 2 pi / counts (``counts_per_rev``; 2^16 by default: a
  16-bit absolute encoder on a direct-drive joint like the paper's), with an edge
  jitter of 0.1 count (Gaussian, before quantisation: what makes the encoder runs
  differ between seeds).
* Velocity: what the drive reports (tachometer-grade, exact here) so that the laws
  differ only in the acceleration; the backward-differenced encoder velocity
  (v = delta q / T) is run once per law as a named variant, because STD DOB's damping
  depends on it (see the mechanism in the report).
* Accelerometer (TD DOB "sensor" reading only): white Gaussian noise of density rho
  [rad/s^2/sqrt(Hz)] band-limited to the Nyquist frequency by the sensor's anti-alias
  filter, i.e. a per-sample std sigma = rho sqrt(1 / (2 T)). A MEMS accelerometer of
  100-400 ug/sqrt(Hz) on a 0.4 m link measures the joint's angular acceleration to
  about 2.5e-3 - 1e-2 rad/s^2/sqrt(Hz): ``REALISTIC_DENSITY`` = 1e-2 is the realistic
  upper end; the sweep goes 100x beyond.
* TD DOB from the encoder alone (the paper's Fig. 1, "indirect acceleration
  feedback"): the second difference of the encoder, through a first-order low-pass at
  ``LPF_CUTOFF`` = 200 rad/s: five times the PD loop's fast pole (38 rad/s), because a
  slower filter delays the time-delay estimate: at 50 rad/s, with the velocity differenced
  from the encoder, 0.4-1 rad of error is left after 3 s, while 200 rad/s keeps the loop
  on the PD dynamics with either velocity reading; and no faster, because the second
  difference's noise grows with the cutoff.

TD DOB uses the TDE-safe M̂ (alpha x eq. 24): with eq. (24)'s own M̂ the causal TD DOB
diverges without any noise (claim C2), so there would be nothing to compare.

Measures, over the settled window [SETTLE, DURATION] of each run, worst joint:
``error`` = RMS of e [rad]; ``chatter`` = RMS of the torque's first difference over
sqrt(2) [N m] (the std of the torque for white torque noise; ~0 for a smooth torque).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from tddob.io import progress_bar
from tddob.paper import runs

__all__ = ["ACCEL_DENSITIES", "ENCODER_COUNTS", "BASE_COUNTS", "REALISTIC_DENSITY", "SEEDS",
           "DURATION", "SETTLE", "LPF_CUTOFF", "LAWS", "chatter", "peak_chatter", "settled_metrics",
           "accel_sigma", "sensors_for", "NoiseStudy", "run_noise_study", "evaluate_noise_claim",
           "figure_noise", "ONLY_UNREALISTIC"]

ACCEL_DENSITIES = (0.0, 1e-3, 1e-2, 1e-1, 1.0)  # rad/s^2/sqrt(Hz)
REALISTIC_DENSITY = 1e-2
ENCODER_COUNTS = (2**12, 2**14, 2**16, 2**18)
BASE_COUNTS = 2**16
EDGE_JITTER = 0.1  # counts (std)
SEEDS = (0, 1, 2)
DURATION = 3.0
SETTLE = 2.0
LPF_CUTOFF = 200.0
STD_DAMPING = 10.0  # N m s/rad: the toolkit's damped STD DOB (not in the paper)

ONLY_UNREALISTIC = "reproduced only at unrealistic noise"

#: law key -> (label, paper run it derives from, parameter overrides)
LAWS: dict[str, tuple[str, str, dict[str, Any]]] = {
    "tddob_accel": ("TD DOB, accelerometer, TDE-safe M̂", "tddob_safe", {}),
    "tddob_encoder": ("TD DOB, q̈ from the encoder (2nd difference, 200 rad/s low-pass), "
                      "TDE-safe M̂", "tddob_safe",
                      {"accel": "estimated", "estimator": "position",
                       "accel_cutoff": LPF_CUTOFF}),
    "stddob_k1": ("STD DOB k = 1, M̂ eq. (24) (the paper's)", "stddob_k1", {"K": 1.0}),
    "stddob_damped": (f"STD DOB k = 1, D = {STD_DAMPING:g} N m s/rad, M̂ eq. (24)",
                      "stddob_k1", {"K": 1.0, "D": STD_DAMPING}),
}


# ------------------------------------------------------------------------------ measures
def chatter(tau: np.ndarray) -> np.ndarray:
    """RMS(tau_k - tau_(k-1)) / sqrt(2) per joint [N m] ((N, nv) -> (nv,)).

    Equals the standard deviation of the torque when the torque is white noise, and
    tends to 0 for a torque that is smooth at the sampling rate.
    """
    tau = np.asarray(tau, dtype=float)
    if tau.shape[0] < 2:
        return np.full(tau.shape[1:], math.nan)
    return np.sqrt(np.mean(np.diff(tau, axis=0) ** 2, axis=0) / 2.0)


def peak_chatter(t: np.ndarray, tau: np.ndarray, window: float = 0.5,
                 t_from: float = 0.0) -> np.ndarray:
    """Per joint, the largest :func:`chatter` over consecutive ``window``-long pieces of the
    run from ``t_from`` on [N m]: a transient's chatter is not diluted by a calm tail."""
    t = np.asarray(t, dtype=float)
    tau = np.asarray(tau, dtype=float)
    out = np.zeros(tau.shape[1])
    start = t_from
    while start < t[-1]:
        m = (t >= start) & (t < start + window)
        if np.count_nonzero(m) >= 2:
            out = np.maximum(out, chatter(tau[m]))
        start += window
    return out


def settled_metrics(result: Any, t0: float, t1: float) -> dict[str, Any]:
    """Worst-joint RMS error [rad] and chatter [N m] over [t0, t1]; inf when diverged."""
    diverged = result.diverged_at is not None or result.t[-1] < t1 - 1.5 * result.metadata["T"]
    if diverged:
        return {"error": math.inf, "chatter": math.inf, "peak_torque": math.inf,
                "diverged": True}
    m = (result.t >= t0 - 1e-12) & (result.t <= t1 + 1e-12)
    e = result.error[m]
    return {"error": float(np.max(np.sqrt(np.mean(e**2, axis=0)))),
            "chatter": float(np.max(chatter(result.tau_applied[m]))),
            "peak_torque": float(np.max(np.abs(result.tau_applied))), "diverged": False}


def accel_sigma(density: float, T: float) -> float:
    """Per-sample std [rad/s^2] of white noise of ``density`` band-limited to Nyquist."""
    return float(density) * math.sqrt(1.0 / (2.0 * T))


def sensors_for(T: float, *, counts: int = BASE_COUNTS, density: float = 0.0,
                velocity: str = "measured") -> Any:
    """The sensor chain of one run (see the module docstring)."""
    from tddob.plant import Sensors

    return Sensors(counts_per_rev=counts, position_noise=EDGE_JITTER * 2 * math.pi / counts,
                   acceleration_noise=accel_sigma(density, T), velocity=velocity)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------ runs
@dataclass
class NoiseStudy:
    """The runs' measures: rows of dicts (law, sweep, level, seed, velocity, measures)."""

    T: float
    rows: list[dict[str, Any]]
    densities: tuple[float, ...]
    counts: tuple[int, ...]
    seeds: tuple[int, ...]

    def select(self, **kw: Any) -> list[dict[str, Any]]:
        return [r for r in self.rows if all(r.get(k) == v for k, v in kw.items())]

    def mean(self, measure: str, **kw: Any) -> float:
        vals = [r[measure] for r in self.select(**kw)]
        return float(np.mean(vals)) if vals else math.nan


def _batch(law: str, T: float, sensors: Sequence[Any], seeds: Sequence[int],
           duration: float) -> list[Any]:
    """One batched run of ``law``: arm b has ``sensors[b]`` and ``seeds[b]``."""
    from tddob.loop.batched import simulate_batch
    from tddob.plant import Friction, Plant
    from tddob.references import Step

    robot = runs.paper_robot()
    _, key, over = LAWS[law]
    run = next(r for r in runs.RUNS if r.key == key)
    controller = runs.build_run(run, robot, T, **over)
    # Section V's plant as the paper states it: no actuator limit (tau_limit=None, explicit)
    plants = [Plant(robot, friction=Friction(Fc=runs.FC, Fv=runs.FV), tau_limit=None,
                    sensors=s) for s in sensors]
    br = simulate_batch(plants, controller, Step(list(runs.Q_GOAL)), T=T, duration=duration,
                        q0=np.array(runs.Q0), substeps=runs.default_substeps(T),
                        seeds=list(seeds))
    return [br[b] for b in range(len(plants))]


def run_noise_study(T: float = 1e-3, *, densities: Sequence[float] = ACCEL_DENSITIES,
                    counts: Sequence[int] = ENCODER_COUNTS, seeds: Sequence[int] = SEEDS,
                    duration: float = DURATION, settle: float = SETTLE,
                    progress: bool = False) -> NoiseStudy:
    """Sweep A (accelerometer density) and sweep B (encoder counts), several seeds.

    STD DOB reads no acceleration, so its runs do not depend on the accelerometer: its
    sweep-A values are its runs at the base encoder (sweep B's, the same sensors). Each
    law's runs are one batch (``tddob.loop.batched``).
    """
    plan: dict[str, list[tuple[str, float, int, str]]] = {law: [] for law in LAWS}
    for d in densities:
        plan["tddob_accel"] += [("accel", d, s, "measured") for s in seeds]
    for c in counts:
        for law in ("tddob_encoder", "stddob_k1", "stddob_damped"):
            plan[law] += [("encoder", c, s, "measured") for s in seeds]
    for law in LAWS:
        plan[law].append(("difference", BASE_COUNTS, seeds[0], "difference"))
    bar = progress_bar(len(plan), progress, f"noise T={T * 1e3:g} ms")
    rows = []
    for law, items in plan.items():
        sens = [sensors_for(T, density=lv) if sw == "accel" else
                sensors_for(T, counts=int(lv), velocity=vel) for sw, lv, _, vel in items]
        results = _batch(law, T, sens, [s for _, _, s, _ in items], duration)
        for (sweep, level, seed, vel), res in zip(items, results, strict=True):
            rows.append({"law": law, "sweep": sweep, "level": level, "seed": seed,
                         "velocity": vel, "diverged_at": res.diverged_at,
                         **settled_metrics(res, settle, duration)})
        bar.update(1)
    bar.close()
    return NoiseStudy(T=T, rows=rows, densities=tuple(densities), counts=tuple(counts),
                      seeds=tuple(seeds))


# ------------------------------------------------------------------------------ claim
def _overtake(study: NoiseStudy, std_law: str) -> float | None:
    """Smallest density where ``std_law`` has lower mean error AND chatter than TD DOB."""
    for d in study.densities:
        td_e = study.mean("error", law="tddob_accel", sweep="accel", level=d)
        td_c = study.mean("chatter", law="tddob_accel", sweep="accel", level=d)
        kw = {"law": std_law, "sweep": "encoder", "level": BASE_COUNTS}
        if study.mean("error", **kw) < td_e and study.mean("chatter", **kw) < td_c:
            return d
    return None


def _overtake_encoder(study: NoiseStudy, std_law: str) -> int | None:
    """Largest encoder counts where ``std_law`` beats TD DOB (q̈ from the encoder) on both
    mean error and mean chatter (reported; not part of the verdict)."""
    for c in sorted(study.counts, reverse=True):
        kw = {"sweep": "encoder", "level": c}
        if (study.mean("error", law=std_law, **kw) < study.mean("error", law="tddob_encoder", **kw)
                and study.mean("chatter", law=std_law, **kw)
                < study.mean("chatter", law="tddob_encoder", **kw)):
            return c
    return None


def evaluate_noise_claim(study: NoiseStudy, *, mhat_safe: np.ndarray | None = None,
                         mechanism: str = "") -> dict[str, Any]:
    """Claim C7 with its computed verdict (criterion in the returned dict)."""
    from tddob.paper.claims import NOT_REPRODUCED, REPRODUCED, rounded

    d0, dtop = study.densities[0], study.densities[-1]
    c0 = study.mean("chatter", law="tddob_accel", sweep="accel", level=d0)
    ctop = study.mean("chatter", law="tddob_accel", sweep="accel", level=dtop)
    degraded = bool(math.isfinite(c0) and ctop >= 2.0 * c0) or math.isinf(ctop)
    over = _overtake(study, "stddob_k1")
    over_damped = _overtake(study, "stddob_damped")
    if degraded and over is not None and over <= REALISTIC_DENSITY:
        verdict = REPRODUCED
    elif degraded and over is not None:
        verdict = ONLY_UNREALISTIC
    else:
        verdict = NOT_REPRODUCED
    numbers: dict[str, Any] = {"T_ms": study.T * 1e3, "seeds": len(study.seeds),
                               "tddob_chatter_at_rho0_Nm": c0,
                               "tddob_chatter_at_top_Nm": ctop,
                               "overtake_density_paper_stddob": over,
                               "overtake_density_damped_stddob": over_damped,
                               "encoder_overtake_counts_paper_stddob":
                                   _overtake_encoder(study, "stddob_k1"),
                               "encoder_overtake_counts_damped_stddob":
                                   _overtake_encoder(study, "stddob_damped")}
    for d in study.densities:
        numbers[f"tddob_accel_rho{d:g}"] = {
            "error_rad": study.mean("error", law="tddob_accel", sweep="accel", level=d),
            "chatter_Nm": study.mean("chatter", law="tddob_accel", sweep="accel", level=d)}
    for law in ("stddob_k1", "stddob_damped", "tddob_encoder"):
        for c in study.counts:
            numbers[f"{law}_counts{c}"] = {
                "error_rad": study.mean("error", law=law, sweep="encoder", level=c),
                "chatter_Nm": study.mean("chatter", law=law, sweep="encoder", level=c)}
    for law in LAWS:
        r = study.select(law=law, sweep="difference")
        if r:
            numbers[f"{law}_velocity_by_difference"] = {
                "error_rad": r[0]["error"], "chatter_Nm": r[0]["chatter"],
                "diverged_at_s": r[0]["diverged_at"]}
    if mhat_safe is not None:  # the accelerometer's direct path: tau noise = M̂ sigma
        sig = accel_sigma(dtop, study.T)
        numbers["predicted_tddob_chatter_at_top_Nm"] = float(
            np.max(np.linalg.norm(np.asarray(mhat_safe), axis=1)) * sig)
    return {
        "id": "C7", "claim": "the acceleration feedback of TD DOB is noisy enough to degrade "
        "it; STD DOB, which does not use it, overtakes TD DOB", "figure": "Sec. III-IV, abstract",
        "criterion": (
            f"on the paper's arm and step, {len(study.seeds)} seeds, settled window "
            f"[{SETTLE:g}, {DURATION:g}] s: TD DOB (accelerometer, TDE-safe M̂) is degraded if "
            "its mean chatter at the highest accelerometer noise is >= 2x that at none; "
            "STD DOB (the paper's, k = 1) overtakes at the smallest noise density where its "
            "mean settled RMS error AND mean chatter are both below TD DOB's; reproduced if "
            f"degraded and it overtakes at <= {REALISTIC_DENSITY:g} rad/s^2/sqrt(Hz) (a MEMS "
            f"accelerometer), '{ONLY_UNREALISTIC}' if only above, otherwise not reproduced. "
            "Sweep B (q̈ from the encoder) is reported (the finest encoder at which STD DOB "
            "beats that TD DOB on both), not part of the verdict"),
        "numbers": rounded(numbers), "verdict": verdict, "mechanism": mechanism}


# ------------------------------------------------------------------------------ figure
def figure_noise(study: NoiseStudy, path: Any = None) -> Any:
    """Settled error and chatter against accelerometer density and encoder counts."""
    from tddob.plotting import save, subplots

    fig, axes = subplots(2, 2, size=(11, 7))
    styles = {"tddob_accel": ("C0", "o", "-"), "tddob_encoder": ("C1", "s", "--"),
              "stddob_k1": ("C3", "^", "-."), "stddob_damped": ("C2", "v", ":")}
    x0 = study.densities[1] / 10 if len(study.densities) > 1 else 1e-4  # where rho = 0 sits
    for row, measure, unit in ((0, "error", "settled RMS error [rad]"),
                               (1, "chatter", "chatter [N m]")):
        ax = axes[row, 0]
        for law in ("tddob_accel", "stddob_k1", "stddob_damped"):
            col, mk, ls = styles[law]
            sweep, lv = (("accel", list(study.densities)) if law == "tddob_accel" else
                         ("encoder", [BASE_COUNTS] * len(study.densities)))
            xs = [d if d > 0 else x0 for d in study.densities]
            ys = [study.mean(measure, law=law, sweep=sweep, level=v) for v in lv]
            ax.plot(xs, _finite(ys), color=col, marker=mk, ls=ls, label=LAWS[law][0])
            if law == "tddob_accel":
                for d, x in zip(study.densities, xs, strict=True):
                    pts = [r[measure] for r in study.select(law=law, sweep=sweep, level=d)]
                    ax.scatter([x] * len(pts), _finite(pts), color=col, s=10, alpha=0.5)
        ax.axvline(REALISTIC_DENSITY, color="k", lw=0.8, ls=":")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("accelerometer noise density [rad/s²/√Hz] (leftmost point: none)")
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3, which="both")
        ax = axes[row, 1]
        for law in ("tddob_encoder", "stddob_k1", "stddob_damped"):
            col, mk, ls = styles[law]
            ys = [study.mean(measure, law=law, sweep="encoder", level=c) for c in study.counts]
            ax.plot(study.counts, _finite(ys), color=col, marker=mk, ls=ls, label=LAWS[law][0])
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("encoder counts per revolution (no accelerometer)")
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].set_title("A: TD DOB with an accelerometer (dotted: realistic MEMS bound)",
                         fontsize=9)
    axes[0, 1].set_title("B: TD DOB with q̈ from the encoder", fontsize=9)
    for ax in axes[0]:
        ax.legend(fontsize=7)
    fig.suptitle(f"Noise claim C7: the paper's arm and step, T = {study.T * 1e3:g} ms, "
                 f"{len(study.seeds)} seeds (diverged runs not drawn)")
    return save(fig, path)


def _finite(ys: Sequence[float]) -> list[float]:
    return [y if math.isfinite(y) else math.nan for y in ys]
