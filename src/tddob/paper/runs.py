"""The paper's simulation section (Section V) as runnable scenarios.

Scenario, exactly as the paper states it: the two-link arm (``two_link``) with gravity;
plant friction eq. (22), f = 5 sgn(q̇) + 3 q̇, on both joints; M̂ the constant part of
M(q), eq. (24) = [[2.4, 0.8], [0.8, 0.8]]; q(0) = [0.7854, -0.7854], a step to
q_d = [1.355, 0.7854]; Kp = diag(80, 80), Kd = diag(40, 40).

What the paper does not state, and what tddob chooses (all overridable):

* T, the sampling time: 1 ms by default; the report also gives the verdicts at 0.1 and
  5 ms.
* The plant's integration step: h = T / substeps with substeps = ceil(T / 0.1 ms), so the
  plant is always integrated at <= 0.1 ms whatever T is (semi-implicit Euler).
* The acceleration of TD DOB (eq. 14 prints q̇, eq. 16 shows q̈ is meant): three
  readings are run and named: ``ideal`` (the acceleration tau(t) itself produces: the
  paper's continuous-time derivation; an idealisation), ``sensor`` (the accelerometer
  at t_k, caused by tau(t - T): what a digital controller has), and ``sensor`` with a
  TDE-safe M̂ (``tddob.model.inertia.tde_safe``), the toolkit's fix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from tddob import _validate as val
from tddob.io import progress_bar

if TYPE_CHECKING:
    from tddob.model.robot import Robot
    from tddob.result import Result

__all__ = ["Q0", "Q_GOAL", "KP", "KD", "FC", "FV", "HORIZON", "LONG_HORIZON", "PaperRun",
           "RUNS", "run_keys", "default_substeps", "paper_robot", "paper_mhat", "build_run",
           "run_paper", "scenario", "steps", "safe_alpha"]

Q0 = (0.7854, -0.7854)
Q_GOAL = (1.355, 0.7854)
KP = 80.0
KD = 40.0
FC = 5.0  # eq. (22)
FV = 3.0
HORIZON = 5.0  # the paper's figures
LONG_HORIZON = 20.0  # what happens after the paper's window
MAX_PLANT_STEP = 1e-4


@dataclass(frozen=True)
class PaperRun:
    """One run of the reproduction.

    Attributes:
        key: short id (file names, tables).
        label: legend text.
        figure: the paper's figure it reproduces.
        controller: registry name in ``tddob.controllers``.
        params: the controller's extra parameters.
        mhat: "eq24" (constant_part), "tde_safe" (alpha * eq. 24 from tde_safe).
        idealisation: True where the run assumes what a sampled controller cannot have.
    """

    key: str
    label: str
    figure: str
    controller: str
    params: dict[str, Any] = field(default_factory=dict)
    mhat: str = "eq24"
    idealisation: bool = False


RUNS: tuple[PaperRun, ...] = (
    PaperRun("pd", "PD, eq. (4)-(5)", "Fig. 7", "pd"),
    PaperRun("tddob_ideal", "TD DOB, ideal q̈ (idealisation)", "Fig. 8", "tddob",
             {"accel": "ideal"}, idealisation=True),
    PaperRun("tddob_sensor", "TD DOB, sensor q̈, M̂ eq. (24)", "Fig. 8", "tddob",
             {"accel": "sensor"}),
    PaperRun("tddob_safe", "TD DOB, sensor q̈, TDE-safe M̂", "Fig. 8", "tddob",
             {"accel": "sensor"}, mhat="tde_safe"),
    PaperRun("stddob_exact", "STD DOB, exact M(q)", "Fig. 9", "stddob_exact", {"K": 1.0}),
    PaperRun("stddob_k1", "STD DOB, k = 1", "Fig. 10", "stddob", {"K": 1.0}),
    PaperRun("stddob_k2", "STD DOB, k = 2", "Fig. 11", "stddob", {"K": 2.0}),
    PaperRun("stddob_k3", "STD DOB, k = 3", "Sec. V (k = 3)", "stddob", {"K": 3.0}),
)


def run_keys() -> list[str]:
    return [r.key for r in RUNS]


def steps() -> np.ndarray:
    """|q_d - q(0)| per joint [rad]: the size of the move."""
    return np.abs(np.subtract(Q_GOAL, Q0))


def default_substeps(T: float) -> int:
    """Plant steps per period so that h = T / substeps <= 0.1 ms."""
    T = val.positive_scalar("T", T)
    return max(1, math.ceil(T / MAX_PLANT_STEP - 1e-9))


def paper_robot() -> Robot:
    from tddob.model.robot import Robot

    return Robot.from_name("two_link")


_ALPHA_CACHE: dict[tuple[str, str, str], float] = {}


def safe_alpha(robot: Robot) -> float:
    """alpha of the TDE-safe M̂ = alpha x eq. (24) on ``robot`` (``inertia.tde_safe``).

    Computed once per arm (the TDE condition over the workspace costs ~1 s; a
    reproduction asks for it at every TD DOB run), keyed by the arm's URDF and variant.
    """
    from tddob.model import inertia

    key = (robot.source.xml, robot.variant, ",".join(robot.locked_joints))
    if key not in _ALPHA_CACHE:
        _ALPHA_CACHE[key] = float(inertia.tde_safe(robot, inertia.constant_part(robot)))
    return _ALPHA_CACHE[key]


def paper_mhat(robot: Robot, which: str = "eq24") -> np.ndarray:
    """M̂ of a run: eq. (24) (``constant_part``) or its TDE-safe scaling."""
    from tddob.model import inertia

    M = inertia.constant_part(robot)
    if which == "eq24":
        return M
    if which == "tde_safe":
        return safe_alpha(robot) * M
    raise val.ConfigError(f"mhat: expected eq24 or tde_safe, got {which!r}")


def build_run(run: PaperRun, robot: Robot, T: float, **overrides: Any) -> Any:
    """The controller of ``run`` (parameters overridable, e.g. ``D=10``)."""
    from tddob.controllers import CONTROLLERS, build

    params = dict(run.params, **overrides)
    info = CONTROLLERS[run.controller]
    return build(run.controller, nv=robot.nv, Mhat=paper_mhat(robot, run.mhat), T=T,
                 Kp=KP, Kd=KD, robot=robot if info.needs_robot else None, **params)


def run_paper(T: float = 1e-3, duration: float = LONG_HORIZON, *, keys: list[str] | None = None,
              substeps: int | None = None, progress: bool = False, log_every: int = 1,
              overrides: dict[str, dict[str, Any]] | None = None,
              tau_limit: Any = None) -> dict[str, Result]:
    """Run the paper's scenario for each run in ``keys`` (default all): key -> Result.

    The first 5 s of a 20 s run are the paper's window (the dynamics do not depend on the
    horizon), so one run of ``duration`` serves both.

    ``tau_limit`` is passed to the Plant explicitly: None (no actuator limit) is Section V
    as the paper states it, whatever the Plant's own default is; ``"urdf"`` saturates at
    the URDF's effort limits (the recommendation's runs).
    """
    T = val.positive_scalar("T", T)
    duration = val.positive_scalar("duration", duration)
    wanted = run_keys() if keys is None else list(keys)
    unknown = [k for k in wanted if k not in run_keys()]
    if unknown:
        from tddob.errors import UnknownNameError, closest_first

        raise UnknownNameError(f"runs: unknown run {unknown[0]!r}; runs (closest first): "
                               f"{', '.join(closest_first(unknown[0], run_keys()))}")
    n_sub = default_substeps(T) if substeps is None else val.positive_int("substeps", substeps)
    out: dict[str, Result] = {}
    bar = progress_bar(len(wanted), progress, f"paper T={T * 1e3:g} ms")
    for run in RUNS:
        if run.key not in wanted:
            continue
        s = scenario(run, T, duration=duration, substeps=n_sub, log_every=log_every,
                     tau_limit=tau_limit, **(overrides or {}).get(run.key, {}))
        res = s.run(cache=True)
        res.metadata["paper_run"] = {"key": run.key, "label": run.label, "figure": run.figure,
                                     "mhat": run.mhat, "idealisation": run.idealisation}
        out[run.key] = res
        bar.update(1)
    bar.close()
    return out


def scenario(run: PaperRun, T: float, *, duration: float = LONG_HORIZON,
             substeps: int | None = None, log_every: int = 1, tau_limit: Any = None,
             **overrides: Any) -> Any:
    """The :class:`~tddob.scenario.Scenario` of one paper run: ``two_link``, eq. (22)'s
    friction, eq. (24)'s M̂ (or its TDE-safe scaling), Kp = 80, Kd = 40, the step from
    q(0) to q_d, seed 0; ``overrides`` are controller parameters (e.g. ``D=10``).
    ``tau_limit`` None is the paper's unsaturated plant, ``"urdf"`` the URDF's limits."""
    from tddob.scenario import Scenario

    T = val.positive_scalar("T", T)
    return Scenario.from_dict({
        "robot": "two_link", "controller": run.controller,
        "params": dict(run.params, **overrides), "Kp": KP, "Kd": KD, "T": T,
        "duration": duration, "mhat": "constant_part",
        "mhat_scale": safe_alpha(paper_robot()) if run.mhat == "tde_safe" else 1.0,
        "friction": {"Fc": FC, "Fv": FV}, "tau_limit": "none" if tau_limit is None else tau_limit,
        "reference": {"kind": "step", "q_start": list(Q0), "q_goal": list(Q_GOAL), "t0": 0.0},
        "substeps": default_substeps(T) if substeps is None else substeps,
        "log_every": log_every, "seed": 0})
