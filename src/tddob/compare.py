"""The tracking benchmark per arm: PD, TD DOB and STD DOB on the same moves (docs/larger_arms.md).

``compare(robot_name)`` builds, for one arm (all of it reproducible from ``seed``):

* **moves** inside the joint limits: start = the middle of each joint's range, goal =
  start +- ``reach`` (25 %) of the range (signs drawn from a Generator seeded by
  ``seed`` and the robot's name; unlimited joints use [-pi, pi], ranges capped at 2 pi);
  a ``quintic`` (minimum-jerk) move and a ``trapezoidal`` (1/3 accelerate, 1/3 cruise,
  1/3 brake) move over the same ``move_time``, which by default is the shortest >= 1 s
  keeping the quintic's peak speed 1.875 |dq| / t_move <= 80 % of each velocity limit;
  then a hold, to ``duration`` (default move_time + 2 s);
* the **plant**: the arm with a ``payload`` (1 kg) at its last frame (model mismatch:
  M̂ comes from the nominal arm), the URDF effort limits as torque saturation, and
  friction scaled to the arm (``friction="scaled"``): per joint Fc = 2 % of the effort
  scale and Fv such that Fv v_scale = 2 % of it. The effort scale is the URDF limit,
  capped at 10x a nominal torque (max(2 max_q |G_i(q)|, 10 rad/s^2 M̂_ii)) so placeholder
  limits (1000 N m on a finger) do not produce absurd friction; the velocity scale is the
  URDF limit (pi rad/s where none); the plant takes ``plant_substeps`` Euler sub-steps
  per period so that the friction itself integrates stably. ``friction="urdf"`` takes
  <dynamics friction damping> where the URDF gives them (scaled values elsewhere);
* the **controllers** (``CONTROLLER_KEYS``): PD with M̂ = ``inertia.extract(extractor)``;
  TD DOB (``sensor`` and ``estimated`` acceleration) with alpha M̂, alpha =
  ``inertia.tde_safe`` (side "both" where it exists, else "upper"; recorded); STD DOB
  k = 1, 2, 3 with M̂;
* **gains** from :func:`tddob.gains.gain_rule` (``gains="rule"``: each family its law --
  "pd", "tddob", "stddob" with the plant's viscous friction as the designer's estimate);
  ``gains="pd"``: the PD rule's gains for every controller (the paper's practice: one
  Kp, Kd for all); ``"paper"``: Kp = 80, Kd = 40; or a :class:`~tddob.gains.Gains`.

A run counts as **diverged** when the simulator stops it (state beyond q_bound/v_bound)
or when the tracking error first exceeds ``error_bound`` (1 rad); ``diverged_at`` is the
earlier. Each row also carries the exact discrete closed loop's spectral radius at the
start and goal (``rho_lin``, ``tddob.analysis``: the payload plant, viscous friction,
gravity linearised), so a run that stays bounded only through torque saturation or
Coulomb friction shows ``rho_lin >= 1``.
"""

from __future__ import annotations

import math
import time
import warnings
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.errors import ConfigError, UnknownNameError, closest_first
from tddob.model.inertia import _seed  # the seed check inertia's samplers use

__all__ = ["CONTROLLER_KEYS", "MOVES", "CompareResult", "compare", "compare_many",
           "benchmark_moves",
           "scaled_friction", "effort_scale", "plant_substeps", "controller_key", "OLD_KEYS"]

#: key -> (registry name, parameters, gain law, M̂ kind); a key is the controller's
#: spelling on every surface (``name:key=value``: tddob.scenario.parse_controller)
_CONTROLLERS: dict[str, tuple[str, dict[str, Any], str, str]] = {
    "pd": ("pd", {}, "pd", "nominal"),
    "tddob:accel=sensor": ("tddob", {"accel": "sensor"}, "tddob", "tde_safe"),
    "tddob:accel=estimated": ("tddob", {"accel": "estimated"}, "tddob", "tde_safe"),
    "stddob:K=1": ("stddob", {"K": 1.0}, "stddob", "nominal"),
    "stddob:K=2": ("stddob", {"K": 2.0}, "stddob", "nominal"),
    "stddob:K=3": ("stddob", {"K": 3.0}, "stddob", "nominal"),
}
#: the keys before the one vocabulary: still accepted, with a DeprecationWarning
OLD_KEYS: dict[str, str] = {"tddob_sensor": "tddob:accel=sensor",
                            "tddob_estimated": "tddob:accel=estimated",
                            "stddob_k1": "stddob:K=1", "stddob_k2": "stddob:K=2",
                            "stddob_k3": "stddob:K=3"}
CONTROLLER_KEYS: tuple[str, ...] = tuple(_CONTROLLERS)
MOVES: tuple[str, ...] = ("quintic", "trapezoidal")
_GAIN_MODES = ("rule", "pd", "paper")


@dataclass
class CompareResult:
    """The benchmark of one arm.

    Attributes:
        robot: the catalog name or the URDF path it was given.
        rows: one dict per (controller, move): rms_error, max_error, ss_error [rad] (over
            joints: RMS of the per-joint RMS, max, max |.|), worst_joint, diverged,
            diverged_at [s] (None), why, saturated (fraction of samples with a joint at
            its torque limit), rho_lin (worst linearised spectral radius at start/goal),
            growth_lin = ln(rho_lin) / T [1/s] (> 0: linearly unstable), law, Kp, Kd.
        results: (controller, move) -> :class:`~tddob.result.Result`.
        setup: JSON-ready: moves, friction, payload, M̂, alpha and side, gains per law.
        wall_time: [s].
        label: how figures and the table name the arm (:func:`robot_label`; default
            ``robot``).
    """

    robot: str
    rows: list[dict[str, Any]]
    results: dict[tuple[str, str], Any] = field(repr=False)
    setup: dict[str, Any] = field(default_factory=dict, repr=False)
    wall_time: float = 0.0
    label: str = ""

    @property
    def title(self) -> str:
        """The arm's name in figures (never a whole path)."""
        return self.label or robot_label(self.robot, Path(self.robot).stem)

    def to_dataframe(self) -> Any:
        """The rows as a pandas DataFrame."""
        from tddob.metrics import to_dataframe

        return to_dataframe(self.rows)

    def table(self) -> str:
        """A markdown table: controller x move with RMS, max, ss error, diverged, the run's
        stability verdict, ``FRAGILE`` where the verdict flags the margins at the goal
        (:mod:`tddob.judgment.fragility`; the row's ``fragile`` says which) and whether the
        gain rule could verify the gains (``UNVERIFIED``: the rule's back-off did not find
        gains its check accepts)."""
        from tddob.metrics import to_markdown

        cols = ("controller", "move", "rms_error", "max_error", "ss_error", "diverged",
                "diverged_at", "saturated", "growth_lin")
        return to_markdown([{**{c: r[c] for c in cols}, "verdict": r.get("verdict", ""),
                             "margins": "FRAGILE" if r.get("fragile") else "",
                             "gains": _gains_word(r.get("gains_verified"))}
                            for r in self.rows])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (rows, setup, wall time; not the time series)."""
        return {"robot": self.robot, "rows": self.rows, "setup": self.setup,
                "wall_time_s": self.wall_time}

    def plot(self, directory: str | Path) -> list[Path]:
        """Write error-vs-time figures (one per move) and an RMS bar chart, atomically.

        Returns the paths written: ``error_<move>.png`` and ``rms.png``.
        """
        from tddob.io import atomic_path
        from tddob.result import subplots

        d = Path(directory)
        paths: list[Path] = []
        ctrls = list(dict.fromkeys(r["controller"] for r in self.rows))
        moves = list(dict.fromkeys(r["move"] for r in self.rows))
        by = {(r["controller"], r["move"]): r for r in self.rows}
        for move in moves:
            fig, axes = subplots(len(ctrls), 1, figsize=(9, 1.9 * len(ctrls) + 0.6),
                                     sharex=True, squeeze=False)
            for ax, c in zip(axes[:, 0], ctrls, strict=True):
                res = self.results[(c, move)]
                e = res.error
                for j, name in enumerate(res.joint_names):
                    ax.plot(res.t, e[:, j], lw=0.8, label=name)
                row = by[(c, move)]
                tag = (f"DIVERGED at {row['diverged_at']:.3g} s" if row["diverged"]
                       else f"rms {row['rms_error']:.3g} rad")
                ax.set_title(f"{c}: {tag}", fontsize=9, loc="left")
                ax.set_ylabel("e [rad]")
                ax.grid(alpha=0.3)
                if row["diverged"]:
                    ax.set_ylim(-2, 2)
            axes[0, 0].legend(fontsize=6, ncol=min(7, len(res.joint_names)), loc="upper right")
            axes[-1, 0].set_xlabel("t [s]")
            fig.suptitle(f"{self.title}: tracking error, {move} move (payload plant)")
            fig.tight_layout()
            p = d / f"error_{move}.png"
            with atomic_path(p) as tmp:
                fig.savefig(tmp, dpi=110)
            paths.append(p)
        # a dot chart on a log axis: the errors span decades, and a bar's length on a log
        # axis means nothing (it depends on where the axis starts); a dot's height does
        fig, ax = subplots(figsize=(1.2 * len(ctrls) + 2.5, 3.6))
        step = 0.5 / max(1, len(moves))
        x = np.arange(len(ctrls), dtype=float)
        for i, move in enumerate(moves):
            xi = x + (i - (len(moves) - 1) / 2) * step
            vals = np.array([by[(c, move)]["rms_error"] for c in ctrls], dtype=float)
            div = np.array([bool(by[(c, move)]["diverged"]) for c in ctrls])
            color = f"C{i}"
            ax.plot(xi[~div], vals[~div], "o", color=color, ms=6, label=move)
            if div.any():
                ax.plot(xi[div], vals[div], "x", color=color, ms=8, mew=2,
                        label=f"{move}, diverged")
        ax.set_xticks(x, ctrls, rotation=30, ha="right", fontsize=8)
        ax.set_xlim(-0.6, len(ctrls) - 0.4)
        ax.set_yscale("log")
        ax.margins(y=0.12)
        ax.set_ylabel("RMS error [rad]")
        ax.set_title(f"{self.title}: RMS tracking error (x: diverged)", fontsize=10)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, axis="y", which="both")
        fig.tight_layout()
        p = d / "rms.png"
        with atomic_path(p) as tmp:
            fig.savefig(tmp, dpi=110)
        paths.append(p)
        return paths

    def save(self, directory: str | Path, *, plots: bool = True) -> list[Path]:
        """Write ``compare.json``, ``table.md``, ``rows.csv`` (and the plots), atomically."""
        from tddob.io import json_ready, write_json, write_text
        from tddob.metrics import to_csv

        d = Path(directory)
        out = [write_json(d / "compare.json", json_ready(self.to_dict())),
               write_text(d / "table.md", f"# {self.title}\n\n{self.table()}"),
               write_text(d / "rows.csv", to_csv(self.rows))]
        if plots:
            out += self.plot(d)
        return out


# ----------------------------------------------------------------------------- the setup
def effort_scale(robot: Any, Mhat: np.ndarray, *, n: int = 64, seed: int = 0) -> np.ndarray:
    """(nv,) the torque scale of each joint [N m] (see the module docstring).

    The URDF effort limit, capped at 10x a nominal torque max(2 max_q |G_i(q)|,
    10 rad/s^2 M̂_ii) (max over the neutral and ``n`` uniform configurations).
    """
    rng = np.random.default_rng(seed)
    g = np.abs(robot.gravity(robot.neutral()))
    for _ in range(n):
        g = np.maximum(g, np.abs(robot.gravity(robot.random_configuration(rng))))
    nominal = np.maximum(2.0 * g, 10.0 * np.diag(Mhat))
    return np.minimum(robot.effort_limits, 10.0 * nominal)


def scaled_friction(robot: Any, Mhat: np.ndarray, *, fraction: float = 0.02,
                    source: str = "scaled") -> Any:
    """The benchmark's Friction: Fc = fraction tau_s, Fv v_s = fraction tau_s per joint.

    ``source="urdf"`` uses the URDF's <dynamics friction damping> per joint where
    nonzero (the scaled values elsewhere).
    """
    from tddob.plant import Friction

    fraction = val.positive_scalar("fraction", fraction)
    source = val.choice("friction", source, ("scaled", "urdf"))
    tau = effort_scale(robot, Mhat)
    vs = robot.velocity_limits
    vs = np.where(np.isfinite(vs), vs, math.pi)
    Fc = fraction * tau
    Fv = fraction * tau / vs
    if source == "urdf":
        fr = np.asarray(robot.model.friction, dtype=float)
        dm = np.asarray(robot.model.damping, dtype=float)
        Fc = np.where(fr > 0, fr, Fc)
        Fv = np.where(dm > 0, dm, Fv)
    return Friction(Fc=tuple(Fc.tolist()), Fv=tuple(Fv.tolist()))


def plant_substeps(robot: Any, viscous: Any, T: float, *, n: int = 64, seed: int = 0) -> int:
    """Plant sub-steps per period so that explicit Euler stays stable on the viscous friction.

    The friction's own decay rate is at most lambda_max(M(q)^-1 diag(Fv)) (max over the
    neutral and ``n`` uniform configurations); sub-steps h = T / s keep h lambda_max <= 0.5
    (Euler's bound is 2). Small wrist links with scaled friction need it (kinova).
    """
    from tddob.model.inertia import pencil_eigenvalues

    B = np.diag(np.asarray(viscous, dtype=float))
    rng = np.random.default_rng(seed)
    qs = [robot.neutral()] + [robot.random_configuration(rng) for _ in range(n)]
    lam = max(float(pencil_eigenvalues(robot.mass_matrix(q), B)[-1]) for q in qs)
    return max(1, math.ceil(T * lam / 0.5))


def benchmark_moves(robot: Any, *, seed: int = 0, reach: float = 0.25,
                    move_time: float | None = None) -> dict[str, Any]:
    """The start, goal and move time of the benchmark (see the module docstring).

    Returns ``{"start", "goal", "move_time", "references": {move: Reference}, "tables":
    {move: the same reference as a Scenario's reference table}}``.

    Raises:
        ConfigError: ``seed`` is not an integer >= 0, or ``reach`` / ``move_time`` invalid.
    """
    from tddob.references import Quintic, Trapezoidal

    seed = _seed(seed)
    reach = val.positive_scalar("reach", reach)
    if reach > 0.5:
        raise ConfigError(f"reach: expected <= 0.5 (the goal must stay inside the limits), "
                          f"got {reach}")
    lo, hi = robot.position_limits
    lo = np.where(np.isfinite(lo), lo, -math.pi)
    hi = np.where(np.isfinite(hi), hi, math.pi)
    mid = 0.5 * (lo + hi)
    span = np.minimum(hi - lo, 2 * math.pi)
    rng = np.random.default_rng([int(seed), zlib.crc32(robot.name.encode())])
    signs = rng.choice([-1.0, 1.0], size=robot.nv)
    start, goal = mid, mid + signs * reach * span
    dq = np.abs(goal - start)
    vl = robot.velocity_limits
    vl = np.where(np.isfinite(vl), vl, np.inf)
    if move_time is None:
        need = float(np.max(1.875 * dq / (0.8 * vl)))
        move_time = max(1.0, math.ceil(10.0 * need) / 10.0)
    move_time = val.positive_scalar("move_time", move_time)
    safe = np.where(dq > 0, dq, 1.0)
    v_max, a_max = 1.5 * safe / move_time, 4.5 * safe / move_time ** 2
    refs = {"quintic": Quintic(start, goal, move_time),
            "trapezoidal": Trapezoidal(start, goal, v_max=v_max, a_max=a_max)}
    s, g = start.tolist(), goal.tolist()
    tables = {"quintic": {"kind": "quintic", "q_start": s, "q_goal": g,
                          "move_time": move_time, "t0": 0.0},
              "trapezoidal": {"kind": "trapezoidal", "q_start": s, "q_goal": g,
                              "v_max": v_max.tolist(), "a_max": a_max.tolist(), "t0": 0.0}}
    return {"start": start, "goal": goal, "move_time": move_time, "references": refs,
            "tables": tables}


def _aggregate(res: Any, error_bound: float, tau_limit: np.ndarray | None) -> dict[str, Any]:
    from tddob.metrics import joint_metrics

    m = joint_metrics(res, ss_window=0.5)
    rms = [r["rms_error"] for r in m]
    mx = [r["max_abs_error"] for r in m]
    ss = [abs(r["ss_error"]) for r in m]
    j = int(np.nanargmax(mx)) if len(mx) and not np.all(np.isnan(mx)) else 0
    diverged_at = res.diverged_at
    why = "" if res.success else res.message
    big = np.flatnonzero(np.any(~(np.abs(res.error) <= error_bound), axis=1))
    if big.size and (diverged_at is None or res.t[big[0]] < diverged_at):
        diverged_at = float(res.t[big[0]])
        why = f"|e| > {error_bound:g} rad at t = {diverged_at:.4g} s"
    sat = 0.0
    if tau_limit is not None and len(res.t):
        sat = float(np.mean(np.any(np.abs(res.tau_applied) >= tau_limit * (1 - 1e-9), axis=1)))
    return {"rms_error": float(np.sqrt(np.nanmean(np.square(rms)))) if rms else math.nan,
            "max_error": float(np.nanmax(mx)) if mx else math.nan,
            "ss_error": float(np.nanmax(ss)) if ss else math.nan,
            "worst_joint": res.joint_names[j] if m else "",
            "diverged": diverged_at is not None, "diverged_at": diverged_at, "why": why,
            "saturated": sat}


def _gains_word(verified: Any) -> str:
    return {True: "verified", False: "UNVERIFIED"}.get(verified, "given")


def controller_key(key: str) -> str:
    """A key of ``CONTROLLER_KEYS`` from any spelling of it: the key itself, the same
    controller written otherwise (``"stddob:K=2.0"``), or an old key (``"stddob_k2"``,
    deprecated).

    Raises:
        UnknownNameError: none of them (the keys listed, closest first).
    """
    from tddob.scenario import controller_label, parse_controller

    if key in _CONTROLLERS:
        return key
    if key in OLD_KEYS:
        warnings.warn(f"compare: controller key {key!r} is deprecated; use "
                      f"{OLD_KEYS[key]!r}", DeprecationWarning, stacklevel=3)
        return OLD_KEYS[key]
    try:
        name, params = parse_controller(str(key))
        params = {k: float(v) if isinstance(v, int) and not isinstance(v, bool) else v
                  for k, v in params.items()}
        label = controller_label(name, params)
    except ConfigError:
        label = ""
    if label in _CONTROLLERS:
        return label
    raise UnknownNameError(f"controllers: unknown key {key!r}; keys (closest first): "
                           f"{', '.join(closest_first(str(key), _CONTROLLERS))}")


def _resolve_gains(mode: Any, laws: dict[str, Any], law: str, nv: int) -> Any:
    from tddob.gains import Gains, paper_gains

    if isinstance(mode, Gains):
        return mode
    if mode == "paper":
        return paper_gains(nv)
    if mode == "pd":
        return laws["pd"]
    return laws[law]


def compare(robot_name: str, *, T: float = 1e-3, duration: float | None = None,
            move_time: float | None = None, controllers: Sequence[str] | None = None,
            moves: Sequence[str] = MOVES, gains: Any = "rule", extractor: str = "constant_part",
            payload: float = 1.0, friction: str = "scaled", seed: int = 0, reach: float = 0.25,
            error_bound: float = 1.0, hold: float = 2.0, linear_check: bool = True,
            check: int = 8, check_reference: str = "error",
            package_dirs: Sequence[str] | None = None,
            locked_joints: Sequence[str] | None = None,
            progress: bool = False) -> CompareResult:
    """Run the tracking benchmark on one arm (see the module docstring).

    Args:
        robot_name: a catalog name (``tddob robots``) or a URDF path
            (:func:`tddob.model.load.load_robot`).
        package_dirs, locked_joints: of the loader (locks add to a catalog arm's own).
        T: sampling time [s].
        duration: simulated time per run [s]; default move_time + ``hold``.
        move_time: the moves' duration [s]; default from the velocity limits (>= 1 s).
        controllers: keys of ``CONTROLLER_KEYS`` (default all).
        moves: of ``MOVES``.
        gains: "rule" (per-family law), "pd" (the PD rule for all), "paper" (80 / 40),
            or a :class:`~tddob.gains.Gains` for all.
        extractor: the M̂ extractor (``tddob.model.inertia.EXTRACTORS``).
        payload: [kg] at the last frame of the plant's arm (0: none).
        friction: "scaled" or "urdf" (see :func:`scaled_friction`).
        seed: the moves' signs and the simulations' seed.
        reach: the goal's distance from the middle, as a fraction of the range.
        error_bound: |e| [rad] past which a run counts as diverged.
        linear_check: also compute ``rho_lin`` (cheap).
        check: configurations (nominal arm) at which the gain rule verifies its gains
            and backs off (``gain_rule(check=...)``); 0: the analytic rule alone.
        check_reference: a move outside the joint limits (possible with a ``move_time``
            shorter than the default's): ``"error"`` refuses it (the one policy of
            :mod:`tddob.scenario`), ``"warn"`` / ``"ignore"`` run it.
        progress: a tqdm bar over the runs.

    Returns:
        A :class:`CompareResult`.
    """
    from tddob.gains import Gains, gain_rule
    from tddob.io import progress_bar
    from tddob.model import inertia
    from tddob.model.load import load_robot
    from tddob.plant import Plant

    wall = time.perf_counter()
    T = val.positive_scalar("T", T)
    error_bound = val.positive_scalar("error_bound", error_bound)
    hold = val.nonnegative_scalar("hold", hold)
    payload = val.nonnegative_scalar("payload", payload)
    seed = _seed(seed)
    keys = [controller_key(k) for k in (CONTROLLER_KEYS if controllers is None
                                          else controllers)]
    if not keys:
        raise ConfigError("controllers: expected at least one key")
    check_reference = val.choice("check_reference", check_reference,
                                 ("error", "warn", "ignore"))
    moves = [val.choice("moves", m, MOVES) for m in moves]
    if not moves:
        raise ConfigError("moves: expected at least one of " + ", ".join(MOVES))
    if not isinstance(gains, Gains):
        val.choice("gains", gains, _GAIN_MODES)

    robot = load_robot(robot_name, package_dirs=package_dirs, locked_joints=locked_joints)
    nv = robot.nv
    Mh = inertia.extract(extractor, robot)
    rep = inertia.tde_condition(robot, Mh, n=500, seed=seed)
    try:
        alpha, side = inertia.tde_safe(rep, side="both"), "both"
    except ConfigError:
        alpha, side = inertia.tde_safe(rep, side="upper"), "upper"
    fr = scaled_friction(robot, Mh, source=friction)
    Fv = np.asarray(fr.Fv, dtype=float)
    tau_s = effort_scale(robot, Mh)
    plant_robot = robot.with_payload(payload) if payload > 0 else robot
    plant = Plant(plant_robot, friction=fr, tau_limit="urdf")  # its limits, for the table
    friction_table = {"Fc": np.broadcast_to(np.asarray(fr.Fc, float), (nv,)).tolist(),
                      "Fv": Fv.tolist() if Fv.ndim else [float(Fv)] * nv,
                      "smooth_velocity": fr.smooth_velocity}
    substeps = plant_substeps(plant_robot, Fv, T, seed=seed)
    mv = benchmark_moves(robot, seed=seed, reach=reach, move_time=move_time)
    dur = mv["move_time"] + hold if duration is None else val.positive_scalar("duration",
                                                                              duration)
    # the STD DOB gains serve every k of the registry (3), whichever subset runs, so a
    # row does not depend on which other controllers were asked for
    k_max = max(p.get("K", 1.0) for _, p, law, _ in _CONTROLLERS.values() if law == "stddob")
    lam = (rep.lambda_min, rep.lambda_max)
    ck: dict[str, Any] = {"check": check, "viscous": Fv, "effort": tau_s, "seed": seed}
    laws: dict[str, Any] = {"pd": gain_rule(robot, T, Mhat=Mh, **ck)}
    if any(_CONTROLLERS[k][2] == "tddob" for k in keys):
        laws["tddob"] = gain_rule(robot, T, law="tddob", Mhat=alpha * Mh,
                                  pencil=(alpha * lam[0], alpha * lam[1]), **ck)
    if any(_CONTROLLERS[k][2] == "stddob" for k in keys):
        laws["stddob"] = gain_rule(robot, T, law="stddob", Mhat=Mh, pencil=lam, K=k_max,
                                   **ck)
    Mhats = {"nominal": Mh, "tde_safe": alpha * Mh}

    runs = [(k, m) for k in keys for m in moves]
    bar = progress_bar(len(runs), progress, f"compare {robot_name}")
    rows: list[dict[str, Any]] = []
    results: dict[tuple[str, str], Any] = {}
    lin_cache: dict[str, float] = {}
    ctx = {"robot_name": robot_name, "package_dirs": list(package_dirs or []),
           "locked_joints": list(locked_joints or []), "gains": gains, "laws": laws, "nv": nv,
           "Mhats": Mhats, "payload": payload, "friction_table": friction_table, "mv": mv,
           "T": T, "duration": dur, "substeps": substeps, "seed": seed,
           "check_reference": check_reference, "error_bound": error_bound,
           "tau_limit": plant.tau_limit, "linear_check": linear_check,
           "plant_robot": plant_robot, "Fv": Fv}
    for key, move in runs:
        row, results[(key, move)] = _run_one(key, move, ctx, lin_cache)
        rows.append(row)
        bar.update(1)
    bar.close()
    setup = {
        "robot": robot_name, "nv": nv, "T": T, "duration": dur, "move_time": mv["move_time"],
        "substeps": substeps,
        "start": mv["start"].tolist(), "goal": mv["goal"].tolist(), "reach": reach,
        "seed": seed, "payload_kg": payload, "payload_frame": plant_robot.variant,
        "friction": fr.to_dict(), "friction_source": friction,
        "effort_scale": [x if math.isfinite(x) else None for x in tau_s.tolist()],
        "extractor": extractor, "Mhat": Mh.tolist(),
        "tde": {"alpha": alpha, "side": side, "lambda_min": rep.lambda_min,
                "lambda_max": rep.lambda_max, "margin": 0.1},
        "gains_mode": gains.to_dict() if isinstance(gains, Gains) else gains,
        "gains": {k: v.to_dict() for k, v in laws.items()},
        "error_bound": error_bound,
    }
    return CompareResult(robot=robot_name, rows=rows, results=results, setup=setup,
                         wall_time=time.perf_counter() - wall, label=robot_label(robot_name,
                                                                                 robot.name))


def robot_label(spec: str, name: str) -> str:
    """How figures name an arm: its catalog name, or for a URDF path the robot's name and
    the file's name (``panda (panda.urdf)``), never the whole path."""
    from tddob.model import catalog

    if spec in catalog.CATALOG:
        return spec
    base = Path(spec).name
    return name if base in (name, "") else f"{name} ({base})"


def _run_one(key: str, move: str, ctx: dict[str, Any], lin_cache: dict[str, float]
             ) -> tuple[dict[str, Any], Any]:
    """One (controller key, move) run of :func:`compare` as a Scenario, and its table row."""
    from tddob.gains import verify
    from tddob.scenario import Scenario

    name, params, law, mkind = _CONTROLLERS[key]
    g = _resolve_gains(ctx["gains"], ctx["laws"], law, ctx["nv"])
    mv, T = ctx["mv"], ctx["T"]
    res = Scenario.from_dict({
        "robot": ctx["robot_name"], "package_dirs": ctx["package_dirs"],
        "locked_joints": ctx["locked_joints"], "controller": name, "params": params,
        "Kp": g.Kp.tolist(), "Kd": g.Kd.tolist(), "mhat": ctx["Mhats"][mkind].tolist(),
        "payload": ctx["payload"] or None, "friction": ctx["friction_table"],
        "tau_limit": "urdf", "reference": mv["tables"][move], "T": T,
        "duration": ctx["duration"], "substeps": ctx["substeps"], "seed": ctx["seed"],
        "q_bound": 100.0, "v_bound": 1e3,
        "check_reference": ctx["check_reference"]}).run(cache=True)
    row: dict[str, Any] = {"robot": ctx["robot_name"], "controller": key, "move": move}
    row.update(_aggregate(res, ctx["error_bound"], ctx["tau_limit"]))
    if ctx["linear_check"]:
        if key not in lin_cache:
            lin_cache[key] = verify(ctx["plant_robot"], name, ctx["Mhats"][mkind], g, T,
                                    configurations=[mv["start"], mv["goal"]],
                                    viscous=ctx["Fv"], **params)["rho_max"]
        row["rho_lin"] = lin_cache[key]
    else:
        row["rho_lin"] = math.nan
    row["growth_lin"] = math.log(row["rho_lin"]) / T if row["rho_lin"] > 0 else math.nan
    row["law"] = g.law
    row["gains_verified"] = g.info.get("verified")
    row["verdict"] = res.verdict.kind
    pred = res.verdict.predicted or {}
    row["fragile"] = "; ".join(pred.get("fragile_why") or []) if pred.get("fragile") else ""
    if row["diverged"] and row["gains_verified"] is False:
        row["why"] += "; the gain rule could not verify these gains (see setup['gains'])"
    row["Kp"] = g.Kp.tolist()
    row["Kd"] = g.Kd.tolist()
    return row, res


def compare_many(names: Sequence[str], *, out: str | Path, per_arm_folders: bool = True,
                 plots: bool = True, progress: bool = False,
                 log: Any = None, **kwargs: Any) -> dict[str, Any]:
    """:func:`compare` on each arm of ``names``, each saved (:meth:`CompareResult.save`) in
    ``out``/NAME (or ``out`` itself for one arm with ``per_arm_folders=False``); with more
    than one arm also ``out``/all.json.

    Args:
        log: called with each arm's markdown table (e.g. ``print``); None: quiet.
        progress: a tqdm bar over the arms (the tables then go through ``bar.write``).
        **kwargs: :func:`compare`'s arguments.

    Returns:
        ``{"rows": every arm's rows, "arms": [{robot, wall_time_s, out, tde_side,
        tde_alpha}]}`` (what all.json holds).
    """
    from tddob.io import progress_bar
    from tddob.model.load import looks_like_path

    base = Path(out)
    bar = progress_bar(len(names), progress, "compare")
    say = log
    if progress and log is not None and hasattr(bar, "write"):
        say = bar.write
    rows: list[dict[str, Any]] = []
    arms: list[dict[str, Any]] = []
    for name in names:
        res = compare(name, **kwargs)
        d = base / (Path(name).stem if looks_like_path(name) else name) if per_arm_folders \
            else base
        res.save(d, plots=plots)
        rows.extend(res.rows)
        arms.append({"robot": name, "wall_time_s": res.wall_time, "out": str(d),
                     "tde_side": res.setup["tde"]["side"], "tde_alpha": res.setup["tde"]["alpha"]})
        if say is not None:
            say(f"## {name} ({res.wall_time:.1f} s, out: {d})\n\n{res.table()}")
        bar.update(1)
    bar.close()
    result = {"rows": rows, "arms": arms}
    if len(names) > 1:
        from tddob.io import json_ready, write_json

        write_json(base / "all.json", json_ready(result))
    return result
