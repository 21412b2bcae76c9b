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

Measures (worst joint): ``error`` = RMS of e [rad]; ``chatter`` = RMS of the torque's first
difference over sqrt(2) [N m] (the std of the torque for white torque noise; ~0 for a smooth
torque). The claim is judged in **steady state**: over the window [SETTLE, DURATION] =
[6, 16] s of 16 s runs, after every compared stable loop has settled (the slowest mode at the
goal, the damped STD DOB's lightly damped 26 Hz pair at -0.59 1/s, has had 3.5 time
constants, TD DOB's -2.1 1/s pole 12.7; the run is 9 time constants of the slowest mode
long). Settling is checked, not assumed: each run's measures over the window's two halves
must agree within a factor ``STATIONARY_RATIO``. The transient [0, SETTLE] is reported apart
(RMS error, and the peak chatter over 0.5 s pieces).

Two controls, both in the verdict:

* **No noise** (the negative control): every law once more with exact sensors (no
  quantisation, no jitter, an exact accelerometer). A difference between the laws that is
  there without noise is not attributable to noise; the criterion applied to the noise-free
  runs must fail.
* **Half the plant step**: the runs that decide the verdict again with h / 2 (twice the
  sub-steps); a comparison counts only if it holds at both steps (the Coulomb friction's
  sgn(q̇), integrated at a fixed step, chatters at rest by an amount proportional to h).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from tddob.io import progress_bar
from tddob.paper import runs
from tddob.paper.claims import UNCONVERGED

__all__ = ["ACCEL_DENSITIES", "ENCODER_COUNTS", "BASE_COUNTS", "REALISTIC_DENSITY", "SEEDS",
           "DURATION", "SETTLE", "STATIONARY_RATIO", "LPF_CUTOFF", "LAWS", "chatter",
           "peak_chatter", "settled_metrics", "accel_sigma", "sensors_for", "NoiseStudy",
           "run_noise_study", "evaluate_noise_claim", "figure_noise", "ONLY_UNREALISTIC",
           "DAMPED_ONLY", "UNCONVERGED", "slowest_modes"]

ACCEL_DENSITIES = (0.0, 1e-3, 1e-2, 1e-1, 1.0)  # rad/s^2/sqrt(Hz)
REALISTIC_DENSITY = 1e-2
ENCODER_COUNTS = (2**12, 2**14, 2**16, 2**18)
BASE_COUNTS = 2**16
EDGE_JITTER = 0.1  # counts (std)
SEEDS = (0, 1, 2)
DURATION = 16.0
SETTLE = 6.0
#: settled: a run's measures over the two halves of the window agree within this factor
STATIONARY_RATIO = 2.0
LPF_CUTOFF = 200.0
STD_DAMPING = 10.0  # N m s/rad: the toolkit's damped STD DOB (not in the paper)

ONLY_UNREALISTIC = "reproduced only at unrealistic noise"
DAMPED_ONLY = "reproduced only with the damped STD DOB (not in the paper)"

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
    """Worst-joint RMS error [rad] and chatter [N m] over [t0, t1] and over its two halves
    (``error_first`` ... ``chatter_second``), the transient [0, t0] (``transient_error``,
    ``transient_peak_chatter``); inf when diverged."""
    diverged = result.diverged_at is not None or result.t[-1] < t1 - 1.5 * result.metadata["T"]
    keys = ("error", "chatter", "error_first", "error_second", "chatter_first",
            "chatter_second", "transient_error", "transient_peak_chatter", "peak_torque")
    if diverged:
        return {**dict.fromkeys(keys, math.inf), "diverged": True}

    def on(a: float, b: float) -> tuple[float, float]:
        m = (result.t >= a - 1e-12) & (result.t <= b + 1e-12)
        return (float(np.max(np.sqrt(np.mean(result.error[m] ** 2, axis=0)))),
                float(np.max(chatter(result.tau_applied[m]))))

    mid = 0.5 * (t0 + t1)
    e, c = on(t0, t1)
    e1, c1 = on(t0, mid)
    e2, c2 = on(mid, t1)
    te, _ = on(0.0, t0)
    tr = result.t <= t0 + 1e-12
    tc = float(np.max(peak_chatter(result.t[tr], result.tau_applied[tr])))
    return {"error": e, "chatter": c, "error_first": e1, "error_second": e2,
            "chatter_first": c1, "chatter_second": c2, "transient_error": te,
            "transient_peak_chatter": tc,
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
#: the plant steps of a study: h = T / default_substeps(T) and its half (the convergence check)
STEPS = ("h", "h/2")


@dataclass
class NoiseStudy:
    """The runs' measures: rows of dicts (law, sweep, level, seed, velocity, step, measures).

    ``sweep`` is "accel" (TD DOB's accelerometer density), "encoder" (counts per revolution),
    "difference" (the velocity differenced from the encoder) or "exact" (no noise at all: the
    negative control); ``step`` is "h" or "h/2" (the same run at half the plant step).
    """

    T: float
    rows: list[dict[str, Any]]
    densities: tuple[float, ...]
    counts: tuple[int, ...]
    seeds: tuple[int, ...]
    window: tuple[float, float] = (SETTLE, DURATION)
    substeps: int = 1

    def select(self, **kw: Any) -> list[dict[str, Any]]:
        kw.setdefault("step", "h")
        return [r for r in self.rows if all(r.get(k, "h" if k == "step" else None) == v
                                            for k, v in kw.items())]

    def mean(self, measure: str, **kw: Any) -> float:
        vals = [r[measure] for r in self.select(**kw)]
        return float(np.mean(vals)) if vals else math.nan

    def has(self, **kw: Any) -> bool:
        return bool(self.select(**kw))


def _batch(law: str, T: float, sensors: Sequence[Any], seeds: Sequence[int],
           duration: float, substeps: int | None = None) -> list[Any]:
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
                        q0=np.array(runs.Q0),
                        substeps=runs.default_substeps(T) if substeps is None else substeps,
                        seeds=list(seeds))
    return [br[b] for b in range(len(plants))]


def _plan(densities: Sequence[float], counts: Sequence[int], seeds: Sequence[int],
          half: bool) -> dict[tuple[str, str], list[tuple[str, Any, int, str]]]:
    """(law, step) -> the runs of that batch: (sweep, level, seed, velocity)."""
    plan: dict[tuple[str, str], list[tuple[str, Any, int, str]]] = {}
    for law in LAWS:
        items: list[tuple[str, Any, int, str]] = []
        if law == "tddob_accel":
            items += [("accel", d, s, "measured") for d in densities for s in seeds]
        elif law == "stddob_k1":  # unstable: its runs are its own oscillation, one encoder
            items += [("encoder", BASE_COUNTS, s, "measured") for s in seeds]
        else:
            items += [("encoder", c, s, "measured") for c in counts for s in seeds]
        items += [("difference", BASE_COUNTS, seeds[0], "difference"),
                  ("exact", None, seeds[0], "measured")]
        plan[(law, "h")] = items
        if half:  # what decides the verdict, again at h / 2
            plan[(law, "h/2")] = [it for it in items if it[0] == "exact" or (
                law == "tddob_accel" and it[0] == "accel") or (
                law.startswith("stddob") and it[0] == "encoder" and it[1] == BASE_COUNTS)]
    return plan


def run_noise_study(T: float = 1e-3, *, densities: Sequence[float] = ACCEL_DENSITIES,
                    counts: Sequence[int] = ENCODER_COUNTS, seeds: Sequence[int] = SEEDS,
                    duration: float = DURATION, settle: float = SETTLE,
                    half_step: bool = True, substeps: int | None = None,
                    progress: bool = False) -> NoiseStudy:
    """Sweep A (accelerometer density), sweep B (encoder counts), several seeds, the
    noise-free control and (``half_step``) the deciding runs again at half the plant step.

    STD DOB reads no acceleration, so its runs do not depend on the accelerometer: its
    sweep-A values are its runs at the base encoder (sweep B's, the same sensors). Each
    law's runs at one step are one batch (``tddob.loop.batched``). ``substeps``: the plant
    steps per period (default ``runs.default_substeps(T)``: h <= 0.1 ms).
    """
    from tddob.plant import Sensors

    plan = _plan(densities, counts, seeds, half_step)
    n = runs.default_substeps(T) if substeps is None else int(substeps)
    bar = progress_bar(len(plan), progress, f"noise T={T * 1e3:g} ms")
    rows = []
    for (law, step), items in plan.items():
        sens = [Sensors() if sw == "exact" else sensors_for(T, density=lv) if sw == "accel"
                else sensors_for(T, counts=int(lv), velocity=vel) for sw, lv, _, vel in items]
        results = _batch(law, T, sens, [s for _, _, s, _ in items], duration,
                         substeps=n if step == "h" else 2 * n)
        for (sweep, level, seed, vel), res in zip(items, results, strict=True):
            rows.append({"law": law, "sweep": sweep, "level": level, "seed": seed,
                         "velocity": vel, "step": step, "diverged_at": res.diverged_at,
                         **settled_metrics(res, settle, duration)})
        bar.update(1)
    bar.close()
    return NoiseStudy(T=T, rows=rows, densities=tuple(densities), counts=tuple(counts),
                      seeds=tuple(seeds), window=(settle, duration), substeps=n)


def slowest_modes(T: float) -> dict[str, dict[str, float]]:
    """Per law, the dominant mode of the exact discrete loop at the goal (``tddob.analysis``):
    growth [1/s] and frequency [Hz]; what the settling window is measured against."""
    from tddob.analysis import LinearPlant, LoopSpec, closed_loop, eigen_summary
    from tddob.model import inertia

    robot = runs.paper_robot()
    Mh = inertia.constant_part(robot)
    Ms = runs.paper_mhat(robot, "tde_safe")
    plant = LinearPlant.from_robot(robot, runs.Q_GOAL, viscous=runs.FV, gravity="linearised")
    specs = {"tddob_accel": LoopSpec("tddob", Ms, T, Kp=runs.KP, Kd=runs.KD, accel="sensor"),
             "tddob_encoder": LoopSpec("tddob", Ms, T, Kp=runs.KP, Kd=runs.KD,
                                       accel="estimated", estimator="position",
                                       accel_cutoff=LPF_CUTOFF),
             "stddob_k1": LoopSpec("stddob", Mh, T, Kp=runs.KP, Kd=runs.KD, K=1.0),
             "stddob_damped": LoopSpec("stddob", Mh, T, Kp=runs.KP, Kd=runs.KD, K=1.0,
                                       D=STD_DAMPING)}
    out = {}
    for law, spec in specs.items():
        _, _, growth, freq = eigen_summary(closed_loop(spec, plant)[0], T)
        out[law] = {"growth_per_s": float(growth), "freq_Hz": float(freq)}
    return out


# ------------------------------------------------------------------------------ claim
def _both_below(study: NoiseStudy, std_law: str, d: float, step: str) -> bool | None:
    """STD DOB (base encoder) below TD DOB (accelerometer density d) in mean steady error
    AND mean chatter at ``step``; None where the study has no such runs."""
    td = {"law": "tddob_accel", "sweep": "accel", "level": d, "step": step}
    st = {"law": std_law, "sweep": "encoder", "level": BASE_COUNTS, "step": step}
    if not (study.has(**td) and study.has(**st)):
        return None
    return bool(study.mean("error", **st) < study.mean("error", **td)
                and study.mean("chatter", **st) < study.mean("chatter", **td))


def _overtake(study: NoiseStudy, std_law: str, step: str = "h") -> float | None:
    """Smallest density where ``std_law`` has lower mean steady error AND chatter than TD DOB."""
    for d in study.densities:
        if _both_below(study, std_law, d, step):
            return d
    return None


def _overtake_encoder(study: NoiseStudy, std_law: str) -> int | None:
    """Largest encoder counts where ``std_law`` beats TD DOB (q̈ from the encoder) on both
    mean error and mean chatter (reported; not part of the verdict)."""
    for c in sorted(study.counts, reverse=True):
        kw = {"sweep": "encoder", "level": c}
        if not study.has(law=std_law, **kw):
            continue
        if (study.mean("error", law=std_law, **kw) < study.mean("error", law="tddob_encoder", **kw)
                and study.mean("chatter", law=std_law, **kw)
                < study.mean("chatter", law="tddob_encoder", **kw)):
            return c
    return None


def _stationarity(study: NoiseStudy, step: str = "h", **kw: Any) -> float:
    """The largest ratio (either way) between the window's halves of the seed-mean error and
    chatter of the selected runs (1 = stationary; inf when diverged; nan without runs)."""
    sel = study.select(step=step, **kw)
    if not sel:
        return math.nan
    worst = 1.0
    for m in ("error", "chatter"):
        a = float(np.mean([r[f"{m}_first"] for r in sel]))
        b = float(np.mean([r[f"{m}_second"] for r in sel]))
        if not (math.isfinite(a) and math.isfinite(b)):
            return math.inf
        if a <= 0.0 or b <= 0.0:
            continue
        worst = max(worst, a / b, b / a)
    return worst


def _judge(study: NoiseStudy, step: str = "h") -> dict[str, Any]:
    """The criterion at one plant step (see :func:`evaluate_noise_claim`)."""
    d0, dtop = study.densities[0], study.densities[-1]
    c0 = study.mean("chatter", law="tddob_accel", sweep="accel", level=d0, step=step)
    ctop = study.mean("chatter", law="tddob_accel", sweep="accel", level=dtop, step=step)
    degraded = bool(math.isfinite(c0) and ctop >= 2.0 * c0) or math.isinf(ctop)
    td_settled = all(_stationarity(study, step, law="tddob_accel", sweep="accel", level=d)
                     <= STATIONARY_RATIO for d in study.densities)
    out: dict[str, Any] = {"degraded": degraded, "tddob_settled": td_settled,
                           "tddob_chatter_at_rho0_Nm": c0, "tddob_chatter_at_top_Nm": ctop}
    readings: dict[str, dict[str, Any]] = {}
    for name, law in (("paper", "stddob_k1"), ("damped", "stddob_damped")):
        over = _overtake(study, law, step)
        settled = (_stationarity(study, step, law=law, sweep="encoder", level=BASE_COUNTS)
                   <= STATIONARY_RATIO)
        # the negative control: without any noise, does this STD DOB already beat TD DOB?
        ex_t = {"law": "tddob_accel", "sweep": "exact", "step": step}
        ex_s = {"law": law, "sweep": "exact", "step": step}
        without = (bool(study.mean("error", **ex_s) < study.mean("error", **ex_t)
                        and study.mean("chatter", **ex_s) < study.mean("chatter", **ex_t))
                   if study.has(**ex_t) and study.has(**ex_s) else None)
        holds = degraded and td_settled and settled and over is not None and without is False
        readings[name] = {"overtake_density": over, "settled": settled,
                          "beats_tddob_without_noise": without, "holds": holds}
    p, dmp = readings["paper"], readings["damped"]
    from tddob.paper.claims import NOT_REPRODUCED, REPRODUCED

    if p["holds"] and p["overtake_density"] <= REALISTIC_DENSITY:
        verdict = REPRODUCED
    elif p["holds"]:
        verdict = ONLY_UNREALISTIC
    elif dmp["holds"] and dmp["overtake_density"] <= REALISTIC_DENSITY:
        verdict = DAMPED_ONLY
    else:
        verdict = NOT_REPRODUCED
    out.update(readings=readings, verdict=verdict)
    return out


def noise_free_control(study: NoiseStudy) -> NoiseStudy:
    """The study as it would be without noise: every run replaced by its law's run with exact
    sensors (the negative control: the criterion must fail on it)."""
    rows = []
    for r in study.rows:
        if r["sweep"] in ("accel", "encoder"):
            ex = study.select(law=r["law"], sweep="exact", step=r.get("step", "h"))
            if ex:
                rows.append({**ex[0], "sweep": r["sweep"], "level": r["level"],
                             "seed": r["seed"]})
        elif r["sweep"] == "exact":
            rows.append(dict(r))
    return NoiseStudy(T=study.T, rows=rows, densities=study.densities, counts=study.counts,
                      seeds=study.seeds, window=study.window, substeps=study.substeps)


def _pair(study: NoiseStudy, measure: str, **kw: Any) -> list[float] | float:
    """The seed-mean of ``measure`` at h, and at h / 2 where the study has it."""
    at = [study.mean(measure, step=s, **kw) for s in STEPS if study.has(step=s, **kw)]
    return at[0] if len(at) == 1 else at


def evaluate_noise_claim(study: NoiseStudy, *, mhat_safe: np.ndarray | None = None,
                         mechanism: str = "",
                         modes: dict[str, dict[str, float]] | None = None) -> dict[str, Any]:
    """Claim C7 with its computed verdict (criterion in the returned dict)."""
    from tddob.paper.claims import NOT_REPRODUCED, rounded

    t0, t1 = study.window
    at_h = _judge(study, "h")
    half = study.has(step="h/2", law="tddob_accel", sweep="accel")
    at_half = _judge(study, "h/2") if half else None
    control = _judge(noise_free_control(study), "h")
    control_fails = control["verdict"] == NOT_REPRODUCED
    converged = at_half is None or at_half["verdict"] == at_h["verdict"]
    verdict = at_h["verdict"] if converged else UNCONVERGED
    if not control_fails:  # the criterion would find a noise effect without noise: no teeth
        verdict = NOT_REPRODUCED
    numbers: dict[str, Any] = {
        "T_ms": study.T * 1e3, "seeds": len(study.seeds), "window_s": [t0, t1],
        "plant_substeps": study.substeps,
        "tddob_chatter_at_rho0_Nm": at_h["tddob_chatter_at_rho0_Nm"],
        "tddob_chatter_at_top_Nm": at_h["tddob_chatter_at_top_Nm"],
        "tddob_degraded": at_h["degraded"], "tddob_settled": at_h["tddob_settled"],
        "overtake_density_paper_stddob": at_h["readings"]["paper"]["overtake_density"],
        "overtake_density_damped_stddob": at_h["readings"]["damped"]["overtake_density"],
        "paper_stddob_settled": at_h["readings"]["paper"]["settled"],
        "damped_stddob_settled": at_h["readings"]["damped"]["settled"],
        "paper_stddob_beats_tddob_without_noise":
            at_h["readings"]["paper"]["beats_tddob_without_noise"],
        "damped_stddob_beats_tddob_without_noise":
            at_h["readings"]["damped"]["beats_tddob_without_noise"],
        "verdict_at_h": at_h["verdict"],
        "verdict_at_half_step": None if at_half is None else at_half["verdict"],
        "overtake_density_damped_stddob_at_half_step":
            None if at_half is None else at_half["readings"]["damped"]["overtake_density"],
        "negative_control_verdict": control["verdict"],
        "negative_control_fails": control_fails,
        "encoder_overtake_counts_paper_stddob": _overtake_encoder(study, "stddob_k1"),
        "encoder_overtake_counts_damped_stddob": _overtake_encoder(study, "stddob_damped")}
    if modes:
        numbers["slowest_mode_at_goal"] = modes
    for d in study.densities:
        kw: dict[str, Any] = {"law": "tddob_accel", "sweep": "accel", "level": d}
        numbers[f"tddob_accel_rho{d:g}"] = {
            "error_rad": _pair(study, "error", **kw), "chatter_Nm": _pair(study, "chatter", **kw),
            "stationarity": _stationarity(study, **kw),
            "transient_error_rad": study.mean("transient_error", **kw),
            "transient_peak_chatter_Nm": study.mean("transient_peak_chatter", **kw)}
    for law in ("stddob_k1", "stddob_damped", "tddob_encoder"):
        for c in study.counts:
            kw = {"law": law, "sweep": "encoder", "level": c}
            if not study.has(**kw):
                continue
            numbers[f"{law}_counts{c}"] = {
                "error_rad": _pair(study, "error", **kw),
                "chatter_Nm": _pair(study, "chatter", **kw),
                "stationarity": _stationarity(study, **kw),
                "transient_error_rad": study.mean("transient_error", **kw),
                "transient_peak_chatter_Nm": study.mean("transient_peak_chatter", **kw)}
    for law in LAWS:
        r = study.select(law=law, sweep="difference")
        if r:
            numbers[f"{law}_velocity_by_difference"] = {
                "error_rad": r[0]["error"], "chatter_Nm": r[0]["chatter"],
                "diverged_at_s": r[0]["diverged_at"]}
        kw = {"law": law, "sweep": "exact"}
        if study.has(**kw):
            numbers[f"{law}_noise_free"] = {"error_rad": _pair(study, "error", **kw),
                                            "chatter_Nm": _pair(study, "chatter", **kw)}
    if mhat_safe is not None:  # the accelerometer's direct path: tau noise = M̂ sigma
        sig = accel_sigma(study.densities[-1], study.T)
        numbers["predicted_tddob_chatter_at_top_Nm"] = float(
            np.max(np.linalg.norm(np.asarray(mhat_safe), axis=1)) * sig)
    return {
        "id": "C7", "claim": "the acceleration feedback of TD DOB is noisy enough to degrade "
        "it; STD DOB, which does not use it, overtakes TD DOB", "figure": "Sec. III-IV, abstract",
        "criterion": (
            f"on the paper's arm and step, {len(study.seeds)} seeds, in steady state: the "
            f"window [{t0:g}, {t1:g}] s of {t1:g} s runs, each run settled (its measures over "
            f"the window's two halves within a factor {STATIONARY_RATIO:g}; the transient "
            f"[0, {t0:g}] s is reported apart). TD DOB (accelerometer, TDE-safe M̂) is "
            "degraded if its mean chatter at the highest accelerometer noise is >= 2x that at "
            "none; an STD DOB overtakes at the smallest noise density where its mean steady "
            "RMS error AND mean chatter are both below TD DOB's, and the difference counts "
            "only if it is attributable to noise: with exact sensors (the negative control) "
            "that STD DOB must not beat TD DOB. Reproduced if all this holds for the paper's "
            f"STD DOB (k = 1) overtaking at <= {REALISTIC_DENSITY:g} rad/s^2/sqrt(Hz) (a MEMS "
            f"accelerometer); '{ONLY_UNREALISTIC}' if only above; '{DAMPED_ONLY}' if it holds "
            "only for the damped STD DOB (D = 10 N m s/rad); otherwise not reproduced. The "
            "verdict must be the same at half the plant step (else "
            f"'{UNCONVERGED}'), and the same criterion applied to the noise-free runs must "
            "fail (else not reproduced). Sweep B (q̈ from the encoder) is reported, not part "
            "of the verdict"),
        "numbers": rounded(numbers), "verdict": verdict, "mechanism": mechanism}


# ------------------------------------------------------------------------------ figure
def figure_noise(study: NoiseStudy, path: Any = None) -> Any:
    """Steady-state error and chatter against accelerometer density and encoder counts, with
    each law's noise-free value (the negative control) as a thin line."""
    from tddob.plotting import save, subplots

    fig, axes = subplots(2, 2, size=(11, 7))
    styles = {"tddob_accel": ("C0", "o", "-"), "tddob_encoder": ("C1", "s", "--"),
              "stddob_k1": ("C3", "^", "-."), "stddob_damped": ("C2", "v", ":")}
    x0 = study.densities[1] / 10 if len(study.densities) > 1 else 1e-4  # where rho = 0 sits
    t0, t1 = study.window
    for row, measure, unit in ((0, "error", f"steady RMS error, {t0:g}-{t1:g} s [rad]"),
                               (1, "chatter", f"steady chatter, {t0:g}-{t1:g} s [N m]")):
        ax = axes[row, 0]
        for law in ("tddob_accel", "stddob_k1", "stddob_damped"):
            col, mk, ls = styles[law]
            free = study.mean(measure, law=law, sweep="exact")
            if math.isfinite(free) and free > 0:
                ax.axhline(free, color=col, lw=0.8, ls=(0, (1, 3)), alpha=0.8)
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
    axes[1, 0].legend(fontsize=7, loc="lower right", bbox_to_anchor=(1.0, 0.1))  # empty there
    axes[0, 1].legend(fontsize=7)
    fig.suptitle(f"Noise claim C7 in steady state: the paper's arm and step, T = "
                 f"{study.T * 1e3:g} ms, {len(study.seeds)} seeds (diverged runs not drawn; "
                 "thin dotted lines: the same law without any noise)", fontsize=10)
    return save(fig, path)


def _finite(ys: Sequence[float]) -> list[float]:
    return [y if math.isfinite(y) else math.nan for y in ys]
