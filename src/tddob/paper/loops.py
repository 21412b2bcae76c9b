"""The paper's loops (Section V) through the analysis: the "mechanism" rows for the report.

Scenario: two_link, M̂ = eq. (24) (``tddob.model.inertia.constant_part``), Kp = 80, Kd = 40,
plant viscous friction 3 N m s/rad (eq. 22's viscous part; its Coulomb part 5 sgn(q̇) has
no linearisation and is dropped), gravity linearised (the paper's arm has gravity on; the
DOB loops hold the goal by accumulating G, so dG/dq is part of the loop about it).
Configurations: the initial q = [0.7854, -0.7854], the goal [1.355, 0.7854], and the
worst over a grid of q2 in [-pi, pi] with q1 at the goal's 1.355.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.analysis.loops import LinearPlant, LoopSpec, closed_loop, eigen_summary
from tddob.paper import FV, KD, KP, Q0, Q_GOAL

__all__ = ["PAPER_Q0", "PAPER_GOAL", "PAPER_GAINS", "PAPER_ROBOT", "paper_specs", "paper_loops",
           "runs_paper_loops", "default_configuration"]

PAPER_Q0 = Q0  # the scenario's numbers live in tddob.paper (the simulated reproduction)
PAPER_GOAL = Q_GOAL
PAPER_GAINS = {"Kp": KP, "Kd": KD}
#: the catalog name of the paper's arm
PAPER_ROBOT = "two_link"


def runs_paper_loops(robot: str | None, controller: str | None, *, paper: bool = False) -> bool:
    """Whether ``tddob analyze`` reports the paper's loops: asked (``paper``), or the
    paper's arm with no controller named (what else would one analyse on it)."""
    return bool(paper or (robot == PAPER_ROBOT and controller is None))


def default_configuration(robot: Any) -> list[float]:
    """Where ``tddob analyze`` linearises by default: the paper's goal on the paper's arm
    (the configuration its figures settle at), else the neutral configuration."""
    if robot.name == PAPER_ROBOT and robot.nv == len(Q_GOAL):
        return list(Q_GOAL)
    return [float(x) for x in robot.coordinates(robot.neutral())]


def paper_specs(T: float, Mhat: np.ndarray, *, safe_alpha: float | None = None,
                Kp: float = KP, Kd: float = KD) -> list[tuple[str, LoopSpec]]:
    """(figure, LoopSpec) of each of the paper's loops (plus TD DOB with a TDE-safe M̂)."""
    base = LoopSpec("pd", Mhat, T, Kp=Kp, Kd=Kd)
    out = [
        ("Fig. 7", base),
        ("Fig. 8 (idealisation)", replace(base, controller="tddob", accel="ideal")),
        ("Fig. 8", replace(base, controller="tddob", accel="sensor")),
    ]
    if safe_alpha is not None:
        out.append((f"Fig. 8, tde_safe M̂ (alpha={safe_alpha:.3g})",
                    replace(base, controller="tddob", accel="sensor", Mhat=safe_alpha * Mhat)))
    out += [
        ("Fig. 9", replace(base, controller="stddob_exact", K=1.0)),
        ("Fig. 10", replace(base, controller="stddob", K=1.0)),
        ("Fig. 11", replace(base, controller="stddob", K=2.0)),
        ("Sec. V k=3", replace(base, controller="stddob", K=3.0)),
    ]
    return out


def paper_loops(T: float = 1e-3, *, robot: Any = None, Mhat: Any = None,
                viscous: float = FV, gravity: str = "linearised", n_q2: int = 73,
                safe: bool = True, Kp: float = KP, Kd: float = KD) -> list[dict[str, Any]]:
    """Stability of each of the paper's loops at its configurations.

    Args:
        T: sampling time [s] (the paper never states it; 1 ms is the project default).
        robot: default ``Robot.from_name("two_link")``.
        Mhat: default ``tddob.model.inertia.constant_part(robot)`` (eq. 24).
        viscous: plant viscous friction [N m s/rad] (eq. 22: 3).
        gravity: "linearised" (default) or "compensated".
        n_q2: points of the q2 grid over [-pi, pi] for the worst case.
        safe: also the TD DOB ``sensor`` with ``tde_safe`` M̂.

    Returns:
        One dict per (loop, where): controller (label), figure, where ("initial", "goal",
        "worst q2"), q (list), T, rho, growth [1/s], freq [Hz], stable, time_constant [s]
        (1/|growth|).
    """
    from tddob.model import inertia
    from tddob.model.robot import Robot

    T = val.positive_scalar("T", T)
    n_q2 = val.positive_int("n_q2", n_q2)
    if robot is None:
        robot = Robot.from_name("two_link")
    Mh = inertia.constant_part(robot) if Mhat is None else val.spd_matrix("Mhat", Mhat,
                                                                          robot.nv)
    alpha = None
    if safe:
        alpha = inertia.tde_safe(robot, Mh)
    specs = paper_specs(T, Mh, safe_alpha=alpha, Kp=Kp, Kd=Kd)
    q1 = PAPER_GOAL[0]
    grid = [(q1, float(q2)) for q2 in np.linspace(-math.pi, math.pi, n_q2)]
    plants = {q: LinearPlant.from_robot(robot, q, viscous=viscous, gravity=gravity)
              for q in [PAPER_Q0, PAPER_GOAL, *grid]}
    rows: list[dict[str, Any]] = []
    for fig, spec in specs:
        def one(q: tuple[float, float], spec: LoopSpec = spec) -> tuple[float, float, float]:
            A, _ = closed_loop(spec, plants[q])
            _, rho, growth, freq = eigen_summary(A, spec.T)
            return rho, growth, freq

        worst = max(grid, key=lambda q: one(q)[0])
        for where, q in (("initial", PAPER_Q0), ("goal", PAPER_GOAL), ("worst q2", worst)):
            rho, growth, freq = one(q)
            rows.append({"controller": spec.label, "figure": fig, "where": where,
                         "q": list(q), "T": T, "rho": rho, "growth": growth, "freq": freq,
                         "stable": bool(rho < 1.0),
                         "time_constant": 1.0 / abs(growth) if growth != 0 else math.inf,
                         "gravity": gravity, "viscous": viscous})
    return rows
