"""Monte Carlo over the uncertain arm: how likely is the controller to fail on *my* arm?

A user states ranges for what they do not know (:data:`PARAMETERS`), each drawn
uniformly (Latin hypercube by default, or Sobol / plain random, from
``scipy.stats.qmc``, seeded: the same seed draws the same plants):

==========  ============================================================================
payload     kg at ``payload_link`` (default: the last frame), added to the true arm
inertia     a scale on each link's mass and inertia (one independent draw per link,
            ``inertia[j]`` the body of joint j)
Fc, Fv      Coulomb [N m] and viscous [N m s/rad] friction, the same on every joint
pose        start and goal, each joint drawn within [lo, hi] *fractions* of its range
            (e.g. ``pose=0.1:0.9``: anywhere in the middle 80 %; ``start[j]``,
            ``goal[j]``); unlimited joints use [-pi, pi]
noise       the position sensors' noise std [rad] (velocity noise: ``vnoise`` [rad/s])
alpha       the M̂ mismatch: the controller's M̂ is alpha times the extractor's
==========  ============================================================================

A range ``LO:HI`` is drawn; a single value is fixed. Everything not given keeps the
nominal value (no payload, inertia x1, no friction, the scenario's default start and
goal, exact sensors, alpha = 1).

For every drawn plant :func:`robust` first predicts (cheap, no simulation): the exact
discrete closed loop (:mod:`tddob.analysis`) of the controller with the drawn arm
linearised at its start and its goal (gravity linearised, viscous friction; Coulomb
friction and noise have no linearisation): unstable if its growth ln(rho)/T at either
exceeds what the run's verdict can see, ln(GROWTH_FACTOR) over the fit window (half the
run): a loop growing at 0.01 1/s is unstable (rho >= 1, reported as ``p_rho_ge_1``) but
looks settled for 3 s, and the verdict says so. Then it
simulates them all on the batched loop (:func:`tddob.loop.simulate_batch`, in chunks
handed to the sweeps' executors: serial, a process pool or Dask, see
:func:`tddob.sweep.executor_for`) and reads each run's verdict
(:mod:`tddob.judgment.verdict`). The report: the probability of each verdict kind with
its confidence interval (:func:`tddob.analysis.uncertain.interval`), ``p_unstable``
(growing or diverged) simulated and predicted with their agreement, the worst draw, and
the parameters that drive failure (rank correlation with the predicted growth rate, and
the best one-parameter threshold).
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tddob.errors import ConfigError, UnknownNameError, closest_first

__all__ = ["PARAMETERS", "METHODS", "UNSTABLE_KINDS", "Vary", "parse_vary", "draw",
           "robust", "RobustResult"]

#: what can be varied, with its unit
PARAMETERS: dict[str, str] = {
    "payload": "kg", "inertia": "x (per link)", "Fc": "N m", "Fv": "N m s/rad",
    "pose": "fraction of each joint's range (start and goal)", "noise": "rad",
    "vnoise": "rad/s", "alpha": "x M̂",
}
#: the sampling designs
METHODS = ("lhs", "sobol", "random")
#: the verdict kinds counted as unstable
UNSTABLE_KINDS = ("growing", "diverged")
from tddob.judgment.verdict import KINDS as _KINDS  # noqa: E402 (every kind, chattering too)


@dataclass(frozen=True)
class Vary:
    """One uncertain parameter: ``name`` in :data:`PARAMETERS`, drawn in [lo, hi]."""

    name: str
    lo: float
    hi: float

    def __post_init__(self) -> None:
        if self.name not in PARAMETERS:
            raise UnknownNameError(
                f"vary: unknown parameter {self.name!r}; choices (closest first): "
                f"{', '.join(closest_first(self.name, list(PARAMETERS)))}")
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and self.lo <= self.hi):
            raise ConfigError(f"vary {self.name}: expected finite LO <= HI, got "
                              f"{self.lo!r}:{self.hi!r}")
        low = {"payload": 0.0, "Fc": 0.0, "Fv": 0.0, "noise": 0.0, "vnoise": 0.0,
               "pose": 0.0}.get(self.name)
        if low is not None and self.lo < low:
            raise ConfigError(f"vary {self.name}: expected values >= {low:g}, got {self.lo:g}")
        if self.name in ("inertia", "alpha") and self.lo <= 0:
            raise ConfigError(f"vary {self.name}: expected a scale > 0, got {self.lo:g}")
        if self.name == "pose" and self.hi > 1:
            raise ConfigError(f"vary pose: expected fractions of the joint range in [0, 1], "
                              f"got {self.lo:g}:{self.hi:g}")


def parse_vary(text: str) -> Vary:
    """``"payload=0:2"`` (drawn) or ``"Fv=3"`` (fixed) -> :class:`Vary`."""
    if not isinstance(text, str) or "=" not in text:
        raise ConfigError(f"--vary: expected NAME=LO:HI or NAME=VALUE, got {text!r}")
    name, rng = (s.strip() for s in text.split("=", 1))
    parts = rng.split(":")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise ConfigError(f"--vary {name}: expected numbers LO:HI or VALUE, got {rng!r}") from None
    if len(vals) not in (1, 2):
        raise ConfigError(f"--vary {name}: expected LO:HI or VALUE, got {rng!r}")
    return Vary(name, vals[0], vals[-1])


def _columns(vary: list[Vary], nv: int) -> list[tuple[str, Vary]]:
    cols: list[tuple[str, Vary]] = []
    for v in vary:
        if v.name == "inertia":
            cols += [(f"inertia[{j}]", v) for j in range(nv)]
        elif v.name == "pose":
            cols += [(f"start[{j}]", v) for j in range(nv)]
            cols += [(f"goal[{j}]", v) for j in range(nv)]
        else:
            cols.append((v.name, v))
    return cols


def draw(vary: list[Vary], nv: int, n: int, *, seed: int = 0,
         method: str = "lhs") -> tuple[list[str], np.ndarray]:
    """(column names, (n, d) draws in the parameters' units; pose columns as fractions)."""
    from scipy.stats import qmc

    from tddob import _validate as val

    n = val.positive_int("n", n)
    method = val.choice("method", method, METHODS)
    names = [v.name for v in vary]
    dup = sorted({x for x in names if names.count(x) > 1})
    if dup:
        raise ConfigError(f"vary: {dup[0]} given twice")
    cols = _columns(vary, nv)
    d = len(cols)
    if d == 0:
        return [], np.zeros((n, 0))
    if method == "lhs":
        U = qmc.LatinHypercube(d=d, seed=seed).random(n)
    elif method == "sobol":
        U = qmc.Sobol(d=d, scramble=True, seed=seed).random(n)
    else:
        U = np.random.default_rng(seed).random((n, d))
    lo = np.array([v.lo for _, v in cols])
    hi = np.array([v.hi for _, v in cols])
    return [c for c, _ in cols], lo + U * (hi - lo)


# ------------------------------------------------------------------------- one draw
def _draw_dict(names: list[str], row: np.ndarray) -> dict[str, float]:
    return {k: float(x) for k, x in zip(names, row, strict=True)}


def _true_robot(robot: Any, d: dict[str, float], payload_link: str | None) -> Any:
    nv = robot.nv
    r = robot
    if any(f"inertia[{j}]" in d for j in range(nv)):
        nb = robot.model.njoints - 1
        s = np.ones(nb)
        s[:nv] = [d.get(f"inertia[{j}]", 1.0) for j in range(nv)]
        r = r.with_scaled_inertia(s)
    if d.get("payload", 0.0) > 0:
        r = r.with_payload(d["payload"], payload_link)
    return r


def _pose(robot: Any, d: dict[str, float], job: dict[str, Any] | None = None
          ) -> tuple[np.ndarray, np.ndarray]:
    from tddob.scenario import default_goal, default_start

    nv = robot.nv
    job = job or {}
    start = (default_start(robot) if job.get("start") is None
             else np.asarray(job["start"], dtype=float))
    goal = (default_goal(robot, start) if job.get("goal") is None
            else np.asarray(job["goal"], dtype=float))
    if "start[0]" in d:
        lo, hi = robot.position_limits
        lo = np.where(np.isfinite(lo), lo, -math.pi)
        hi = np.where(np.isfinite(hi), hi, math.pi)
        start = lo + np.array([d[f"start[{j}]"] for j in range(nv)]) * (hi - lo)
        goal = lo + np.array([d[f"goal[{j}]"] for j in range(nv)]) * (hi - lo)
    return start, goal


def _setup(job: dict[str, Any]) -> tuple[Any, Any, np.ndarray, Any]:
    """(nominal robot, controller name, base M̂, params) of a job (cached robot)."""
    from tddob.model.load import load_robot
    from tddob.scenario import mhat_of

    robot = load_robot(job["robot"], package_dirs=job["package_dirs"],
                       locked_joints=job["locked_joints"], cache=True)
    Mhat0 = mhat_of(robot, job["mhat"], job.get("mhat_scale", 1.0), cache=True)
    return robot, job["controller"], Mhat0, job["params"]


#: configurations on the segment from start to goal the path prediction also checks
PATH_POINTS = 5


def _predict_one(job: dict[str, Any], d: dict[str, float]) -> tuple[float, float, float]:
    """(rho, growth) at the start and the goal, and the largest rho on the straight
    segment between them (``PATH_POINTS`` configurations, ends included)."""
    from tddob.analysis import LinearPlant, LoopSpec
    from tddob.analysis.uncertain import predict_rho

    robot, name, Mhat0, params = _setup(job)
    true = _true_robot(robot, d, job["payload_link"])
    start, goal = _pose(robot, d, job)

    def lin(q: np.ndarray) -> Any:
        return LinearPlant.from_robot(true, q, viscous=d.get("Fv", 0.0), gravity="linearised")

    spec = LoopSpec(name, d.get("alpha", 1.0) * Mhat0, job["T"], Kp=job["Kp"], Kd=job["Kd"],
                    njoints=robot.nv, **params)
    rho, growth = predict_rho(spec, [lin(start), lin(goal)])
    mid = [start + s * (goal - start) for s in np.linspace(0, 1, PATH_POINTS)[1:-1]]
    rho_path = max(rho, predict_rho(spec, [lin(q) for q in mid])[0]) if mid else rho
    return rho, growth, rho_path


def _run_chunk(job: dict[str, Any], draws: list[dict[str, float]], seeds: list[int]
               ) -> list[dict[str, Any]]:
    """Simulate a chunk of draws on the batched loop (what an executor runs; plain data)."""
    import warnings

    from tddob.controllers import build
    from tddob.loop.batched import simulate_batch
    from tddob.plant import Friction, Plant, Sensors
    from tddob.references import Step

    robot, name, Mhat0, params = _setup(job)
    plants, ctrls, refs, q0 = [], [], [], []
    for d in draws:
        true = _true_robot(robot, d, job["payload_link"])
        start, goal = _pose(robot, d, job)
        fr = (Friction(Fc=d.get("Fc", 0.0), Fv=d.get("Fv", 0.0))
              if d.get("Fc", 0.0) or d.get("Fv", 0.0) else None)
        sens = (Sensors(position_noise=d.get("noise", 0.0), velocity_noise=d.get("vnoise", 0.0))
                if d.get("noise", 0.0) or d.get("vnoise", 0.0) else None)
        plants.append(Plant(true, friction=fr, tau_limit=job["tau_limit"], sensors=sens))
        ctrls.append(build(name, nv=robot.nv, Mhat=d.get("alpha", 1.0) * Mhat0, T=job["T"],
                           Kp=job["Kp"], Kd=job["Kd"], **params))
        refs.append(Step(goal))
        q0.append(start)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        br = simulate_batch(plants, ctrls, refs, T=job["T"], duration=job["duration"],
                            q0=np.array(q0), seeds=seeds, substeps=job["substeps"],
                            check_reference="ignore")
    rows = []
    for res in br.results:
        v = res.verdict
        rows.append({"verdict": v.kind, "rate": float(v.rate),
                     "max_error": float(np.nanmax(np.abs(res.error))) if len(res) else math.nan,
                     "diverged_at": res.diverged_at})
    return rows


# ------------------------------------------------------------------------- the result
@dataclass(frozen=True)
class RobustResult:
    """The Monte Carlo's draws, per-draw outcomes and summary (see the module).

    Attributes:
        columns: the drawn parameters' names; X: (n, d) their values (pose as fractions).
        pred_rho, pred_growth: (n,) the analysis' largest rho and its growth [1/s].
        verdicts: (n,) the simulated verdict kinds (empty when not simulated).
        rates: (n,) the verdicts' envelope rates [1/s].
        summary: JSON-ready numbers (:meth:`to_dict`): ``worst`` is the draw of the
            largest predicted rho, ``worst_simulated`` the run that diverged or grew
            fastest.
    """

    columns: list[str]
    X: np.ndarray
    pred_rho: np.ndarray
    pred_growth: np.ndarray
    verdicts: list[str]
    rates: np.ndarray
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def pred_unstable(self) -> np.ndarray:
        """Predicted to grow visibly within the run (``summary["predicted"]``)."""
        seen = self.summary["predicted"]["detectable_growth_per_s"]
        return np.asarray(self.pred_growth > seen)

    @property
    def sim_unstable(self) -> np.ndarray:
        return np.array([k in UNSTABLE_KINDS for k in self.verdicts], dtype=bool)

    def to_dict(self) -> dict[str, Any]:
        return dict(self.summary)

    def to_dataframe(self) -> Any:
        """One row per draw: the parameters, pred_rho, pred_growth, verdict, rate."""
        import pandas as pd

        df = pd.DataFrame(self.X, columns=self.columns)
        df["pred_rho"] = self.pred_rho
        df["pred_growth"] = self.pred_growth
        if self.verdicts:
            df["verdict"] = self.verdicts
            df["rate"] = self.rates
        return df

    def text(self) -> str:
        s = self.summary
        lines = [f"{s['controller']} on {s['robot']}: {s['n']} plants ({s['method']}, seed "
                 f"{s['seed']}), {', '.join(s['vary'])}"]
        pp = s["predicted"]
        lines.append(f"  predicted (linear, no simulation): p_unstable = "
                     f"{pp['p_unstable']:.3g} [{pp['interval'][0]:.3g}, {pp['interval'][1]:.3g}]"
                     f" (growth > {pp['detectable_growth_per_s']:.3g} 1/s, what a "
                     f"{s['duration']:g} s run's verdict sees; rho >= 1: "
                     f"{pp['p_rho_ge_1']:.3g}; rho >= 1 somewhere on the straight path "
                     f"start-goal: {pp['p_unstable_on_path']:.3g})")
        if s.get("simulated"):
            sm = s["simulated"]
            lines.append(f"  simulated: p_unstable = {s['p_unstable']:.3g} "
                         f"[{s['p_unstable_interval'][0]:.3g}, {s['p_unstable_interval'][1]:.3g}]"
                         f"; agreement with the prediction {100 * sm['agreement']:.1f} %")
            lines.append("  verdicts: " + ", ".join(
                f"{k} {v['p']:.3g} [{v['interval'][0]:.3g}, {v['interval'][1]:.3g}]"
                for k, v in sm["kinds"].items() if v["count"]))
        w = s["worst"]
        lines.append(f"  worst draw #{w['index']}: rho = {w['pred_rho']:.6g} "
                     f"(growth {w['pred_growth']:+.3g} 1/s)"
                     + (f", simulated {w['verdict']}" if w.get("verdict") else "")
                     + f"; {_fmt_draw(w['parameters'])}")
        for r in s["sensitivity"][:3]:
            lines.append(f"  drives the growth: {r['parameter']} (Spearman {r['spearman']:+.2f} "
                         "with the predicted growth)")
        for r in s.get("sensitivity_simulated", [])[:3]:
            lines.append(f"  drives failure: {r['parameter']} (Spearman {r['spearman']:+.2f} "
                         "with the runs' rates, diverged runs ranked last)")
        b = s.get("boundary")
        if b:
            side = ">" if b["fails_above"] else "<"
            lines.append(f"  boundary: fails when {b['parameter']} {side} {b['value']:.4g}"
                         f" ({100 * b['accuracy']:.0f} % of the draws "
                         "sorted right)")
        return "\n".join(lines)

    def plot(self, path: str | Path | None = None) -> Any:
        """(a) the probabilities of instability, predicted and simulated, with intervals;
        (b) the draws over the two parameters that drive failure most, coloured by
        outcome (simulated where run, else predicted)."""
        from tddob.plotting import save, subplots

        fig, axes = subplots(1, 2, size=(11, 4.2))
        ax = axes[0, 0]
        s = self.summary
        bars = [("predicted\n(linear)", s["predicted"]["p_unstable"], s["predicted"]["interval"])]
        if s.get("simulated"):
            bars.append(("simulated", s["p_unstable"], s["p_unstable_interval"]))
        for i, (_, p, (lo, hi)) in enumerate(bars):
            ax.bar(i, p, color=f"C{i}", width=0.6)
            ax.errorbar(i, p, yerr=[[max(p - lo, 0.0)], [max(hi - p, 0.0)]], color="k",
                        capsize=6)
            ax.text(i, hi + 0.02, f"{p:.3f}", ha="center", fontsize=9)
        ax.set_xticks(range(len(bars)), [b[0] for b in bars])
        ax.set_ylim(0, 1.08)
        ax.set_ylabel("P(unstable) with 95 % interval")
        ax.set_title(f"(a) {s['controller']} on {s['robot']}, {s['n']} plants", fontsize=9)
        ax = axes[0, 1]
        top = [r["parameter"] for r in (s.get("sensitivity_simulated")
                                        or s["sensitivity"])[:2]]
        if len(top) < 2:
            top = (top + [c for c in self.columns if c not in top])[:2]
        bad = self.sim_unstable if self.verdicts else self.pred_unstable
        if len(top) == 2:
            i, j = self.columns.index(top[0]), self.columns.index(top[1])
            ax.scatter(self.X[~bad, i], self.X[~bad, j], s=10, c="C0", label="stable")
            ax.scatter(self.X[bad, i], self.X[bad, j], s=14, c="C3", marker="x",
                       label="unstable")
            if self.verdicts:
                miss = bad != self.pred_unstable
                ax.scatter(self.X[miss, i], self.X[miss, j], s=40, facecolors="none",
                           edgecolors="k", label="analysis disagrees")
            ax.set_xlabel(top[0])
            ax.set_ylabel(top[1])
            ax.legend(fontsize=7)
        elif len(top) == 1:
            i = self.columns.index(top[0])
            ax.scatter(self.X[:, i], self.pred_growth, c=np.where(bad, "C3", "C0"), s=10)
            ax.axhline(0.0, color="k", lw=0.6)
            ax.set_xlabel(top[0])
            ax.set_ylabel("predicted growth [1/s]")
        ax.set_title("(b) the draws over the parameters that drive failure"
                     + (" (simulated verdict)" if self.verdicts else " (predicted)"), fontsize=9)
        return save(fig, None if path is None else Path(path))


def _fmt_draw(d: dict[str, float]) -> str:
    return ", ".join(f"{k} = {v:.4g}" for k, v in d.items()) or "nominal"


def _kinds(verdicts: list[str], method: str) -> dict[str, Any]:
    from tddob.analysis.uncertain import interval

    n = len(verdicts)
    out = {}
    for k in _KINDS:
        c = sum(v == k for v in verdicts)
        out[k] = {"count": c, "p": c / n if n else math.nan,
                  "interval": list(interval(c, n, method=method))}
    return out


# ------------------------------------------------------------------------- the API
def robust(robot: str, *, controller: str = "stddob:K=2,D=10", vary: Any = (),
           n: int = 100, seed: int = 0, method: str = "lhs", T: float = 1e-3,
           duration: float = 3.0, Kp: float = 80.0, Kd: float = 40.0,
           mhat: str = "constant_part", mhat_scale: Any = 1.0,
           start: Any = None, goal: Any = None, payload_link: str | None = None,
           tau_limit: Any = None, substeps: int = 1, package_dirs: Any = (),
           locked_joints: Any = (), simulate: bool = True,
           executor: cf.Executor | None = None, chunk: int = 64,
           interval_method: str = "wilson", progress: bool = False) -> RobustResult:
    """The Monte Carlo over the uncertain arm (see the module docstring).

    Args:
        robot: a catalog name or a URDF path.
        controller: ``"name:K=V,..."`` (the spelling of every surface).
        vary: :class:`Vary` items or their text ``"payload=0:2"``.
        n: plants drawn; seed, method: the design (``METHODS``).
        T, duration, Kp, Kd, mhat, substeps: the loop (a step from the start to the goal).
        mhat_scale: the nominal M̂'s scale (a number or ``"tde_safe"``; ``alpha`` draws
            multiply it).
        start, goal: (nv,) the move (default: the scenario's default start and goal);
            ``pose`` draws replace them.
        payload_link: the frame that carries the payload (default: the last frame).
        tau_limit: the plant's torque limit (None: off, the loop's own robustness;
            ``"urdf"``: the URDF's effort limits).
        simulate: also simulate (else the prediction only).
        executor: any ``concurrent.futures.Executor`` (``tddob.sweep.executor_for``);
            None runs the chunks here, one after the other.
        chunk: plants per batched run.
        interval_method: ``"wilson"`` or ``"clopper-pearson"``.
    """
    from tddob import _validate as val
    from tddob.analysis.uncertain import best_threshold, interval, sensitivity
    from tddob.io import progress_bar
    from tddob.model.load import load_robot
    from tddob.scenario import parse_controller
    from tddob.sweep.runner import SerialExecutor

    t0 = time.perf_counter()
    items = [v if isinstance(v, Vary) else parse_vary(v) for v in vary]
    name, params = parse_controller(controller)
    chunk = val.positive_int("chunk", chunk)
    nominal = load_robot(robot, package_dirs=list(package_dirs),
                         locked_joints=list(locked_joints), cache=True)
    if payload_link is not None and not nominal.model.existFrame(payload_link):
        near = ", ".join(closest_first(payload_link, nominal.frame_names)[:8])
        raise UnknownNameError(f"payload_link: unknown frame {payload_link!r}; frames "
                               f"(closest first): {near}")
    start = None if start is None else val.finite_array("start", start, (nominal.nv,))
    goal = None if goal is None else val.finite_array("goal", goal, (nominal.nv,))
    cols, X = draw(items, nominal.nv, n, seed=seed, method=method)
    job = {"robot": robot, "package_dirs": list(package_dirs),
           "locked_joints": list(locked_joints), "controller": name, "params": params,
           "mhat": mhat, "mhat_scale": mhat_scale, "T": float(T), "Kp": Kp, "Kd": Kd,
           "payload_link": payload_link,
           "start": None if start is None else np.asarray(start, dtype=float).tolist(),
           "goal": None if goal is None else np.asarray(goal, dtype=float).tolist(),
           "tau_limit": tau_limit, "duration": float(duration), "substeps": int(substeps)}
    draws = [_draw_dict(cols, row) for row in X]
    pred = np.array([_predict_one(job, d) for d in draws]).reshape(-1, 3)
    rho, growth, rho_path = pred[:, 0], pred[:, 1], pred[:, 2]
    verdicts: list[str] = []
    rates = np.full(len(draws), math.nan)
    if simulate:
        seeds = [int(s) for s in np.random.SeedSequence(seed).generate_state(len(draws))]
        ex: cf.Executor = SerialExecutor() if executor is None else executor
        futs = {ex.submit(_run_chunk, job, draws[i:i + chunk], seeds[i:i + chunk]): i
                for i in range(0, len(draws), chunk)}
        out: dict[int, list[dict[str, Any]]] = {}
        bar = progress_bar(len(draws), progress, "robust")
        for f in cf.as_completed(futs):
            out[futs[f]] = f.result()
            bar.update(len(out[futs[f]]))
        bar.close()
        rows = [r for i in sorted(out) for r in out[i]]
        verdicts = [r["verdict"] for r in rows]
        rates = np.array([r["rate"] for r in rows], dtype=float)
    from tddob.judgment.verdict import GROWTH_FACTOR

    # what a run's verdict can see: growth by GROWTH_FACTOR over its fit window (the second
    # half of the run, the step reference resting from t = 0)
    seen = math.log(GROWTH_FACTOR) / (0.5 * float(duration))
    pred_bad = growth > seen
    kp = int(pred_bad.sum())
    k_any = int(np.sum(rho >= 1.0))
    k_path = int(np.sum(rho_path >= 1.0))
    summary: dict[str, Any] = {
        "robot": robot, "controller": controller, "n": len(draws), "seed": seed,
        "method": method, "vary": [f"{v.name}={v.lo:g}:{v.hi:g}" for v in items],
        "T": float(T), "duration": float(duration), "tau_limit": tau_limit,
        "interval_method": interval_method, "unstable_kinds": list(UNSTABLE_KINDS),
        "predicted": {"p_unstable": kp / len(draws),
                      "interval": list(interval(kp, len(draws), method=interval_method)),
                      "count": kp, "detectable_growth_per_s": seen,
                      "p_rho_ge_1": k_any / len(draws),
                      "rho_ge_1_interval": list(interval(k_any, len(draws),
                                                         method=interval_method)),
                      "p_unstable_on_path": k_path / len(draws),
                      "on_path_interval": list(interval(k_path, len(draws),
                                                        method=interval_method))}}
    if simulate:
        bad = np.array([k in UNSTABLE_KINDS for k in verdicts])
        k = int(bad.sum())
        summary["p_unstable"] = k / len(draws)
        summary["p_unstable_interval"] = list(interval(k, len(draws), method=interval_method))
        summary["simulated"] = {
            "kinds": _kinds(verdicts, interval_method), "count": k,
            "agreement": float(np.mean(bad == pred_bad)),
            "confusion": {"both_unstable": int(np.sum(bad & pred_bad)),
                          "both_stable": int(np.sum(~bad & ~pred_bad)),
                          "only_predicted_unstable": int(np.sum(~bad & pred_bad)),
                          "only_simulated_unstable": int(np.sum(bad & ~pred_bad))}}
    w = int(np.argmax(np.where(np.isfinite(rho), rho, -np.inf)))
    summary["worst"] = {"index": w, "pred_rho": float(rho[w]), "pred_growth": float(growth[w]),
                        "parameters": draws[w],
                        **({"verdict": verdicts[w], "rate": float(rates[w])} if simulate else {})}
    if simulate and np.any(np.isfinite(rates)):
        order = [k in ("diverged",) for k in verdicts]  # a diverged run is the worst
        ws = int(np.argmax(np.where(order, np.inf, np.where(np.isfinite(rates), rates,
                                                             -np.inf))))
        summary["worst_simulated"] = {"index": ws, "verdict": verdicts[ws],
                                      "rate": float(rates[ws]), "pred_rho": float(rho[ws]),
                                      "parameters": draws[ws]}
    sens = sensitivity(X, cols, growth) if cols else []
    summary["sensitivity"] = sens
    if simulate and cols:  # what drives the runs' failures: rank with the runs' rates
        r_sim = np.where([k == "diverged" for k in verdicts], np.inf, rates)
        top = np.nanmax(np.where(np.isfinite(r_sim), r_sim, np.nan)) if np.any(
            np.isfinite(r_sim)) else 0.0
        r_sim = np.where(np.isinf(r_sim), top + 1.0, r_sim)
        summary["sensitivity_simulated"] = sensitivity(X, cols, r_sim)
        if summary["sensitivity_simulated"]:
            sens = summary["sensitivity_simulated"]
    fail = (np.array([k in UNSTABLE_KINDS for k in verdicts]) if simulate else pred_bad)
    if sens and 0 < fail.sum() < len(fail):
        top = sens[0]["parameter"]
        summary["boundary"] = {"parameter": top,
                               **best_threshold(X[:, cols.index(top)], fail)}
    summary["wall_s"] = time.perf_counter() - t0
    return RobustResult(columns=cols, X=X, pred_rho=rho, pred_growth=growth,
                        verdicts=verdicts, rates=rates, summary=summary)
