"""The frequency-domain numbers of the paper's loops (the report's table, ``analyze --freq``).

Built on :mod:`tddob.analysis.frequency` with the paper's scenario (:mod:`tddob.paper.runs`,
:mod:`tddob.paper.loops`).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from tddob import _validate as val
from tddob.analysis.frequency import (
    delay_growth,
    disturbance_rejection,
    frequency_response,
    loop_io,
    noise_to_torque_gain,
    plot_bode,
    stability_margins,
)
from tddob.analysis.loops import LinearPlant
from tddob.model import inertia
from tddob.model.robot import Robot
from tddob.paper.loops import PAPER_GOAL, PAPER_Q0, paper_specs
from tddob.paper.runs import FV, KD, KP

__all__ = ["paper_frequency", "paper_frequency_section"]


def paper_frequency(T: float = 1e-3, *, where: str = "goal", figure: bool = False,
                    D: float = 10.0, Kp: Any = None, Kd: Any = None,
                    viscous: float | None = None, gravity: str = "linearised"
                    ) -> dict[str, Any]:
    """Frequency-domain numbers of the paper's loops, for the report.

    Scenario: as :func:`tddob.paper.loops.paper_loops` (two_link, M̂ = eq. 24, Kp = 80,
    Kd = 40, viscous 3 N m s/rad, gravity linearised) at the goal (``where="goal"``) or
    the initial configuration (``"initial"``); the loops of ``paper_specs`` (PD, TD DOB
    ideal, TD DOB sensor with eq. 24's M̂ and with the TDE-safe M̂, STD DOB exact and
    k = 1, 2, 3) plus STD DOB k = 2 with damping ``D`` [N m s/rad] (not in the paper)
    and TD DOB with the estimated acceleration (velocity difference, 200 rad/s low-pass,
    TDE-safe M̂). ``Kp``, ``Kd``, ``viscous`` and ``gravity`` default to the paper's
    (``tddob.paper.runs``: 80, 40, 3 N m s/rad; gravity linearised).

    Returns:
        ``{"T": T, "q": [..], "where": where, "loops": [row, ...], "figure": Figure or
        None}`` with one row per loop: ``figure`` (the paper's figure), ``controller``
        (label), ``stable``, ``noise_to_torque`` (:func:`tddob.analysis.noise_to_torque_gain`),
        ``disturbance_rejection`` (:func:`tddob.analysis.disturbance_rejection`), ``margins``
        (:func:`tddob.analysis.stability_margins`), ``one_sample_delay_growth``
        (:func:`tddob.analysis.delay_growth` with one period of actuator delay on both
        joints [1/s]; None for the ideal TD DOB's algebraic loop). Every number is
        computed; unstable loops keep their transfer-function values (evaluated on the unit
        circle) but their ``rms`` is None and their margins carry
        ``closed_loop_stable: False``. ``figure`` is a Bode-style figure (matplotlib) of all
        loops when ``figure=True``.
    """
    T = val.positive_scalar("T", T)
    Kp = KP if Kp is None else Kp
    Kd = KD if Kd is None else Kd
    viscous = FV if viscous is None else val.nonnegative_scalar("viscous", viscous)
    where = val.choice("where", where, ("goal", "initial"))
    D = val.nonnegative_scalar("D", D)
    robot = Robot.from_name("two_link")
    Mh = inertia.constant_part(robot)
    alpha = inertia.tde_safe(robot, Mh)
    q = PAPER_GOAL if where == "goal" else PAPER_Q0
    plant = LinearPlant.from_robot(robot, q, viscous=viscous, gravity=gravity)
    specs = paper_specs(T, Mh, safe_alpha=alpha, Kp=Kp, Kd=Kd)
    base = specs[0][1]
    specs += [(f"STD DOB k=2 + damping D={D:g} (not in the paper)",
               replace(base, controller="stddob", K=2.0, D=D)),
              (f"TD DOB estimated acceleration, tde_safe M̂ (alpha={alpha:.3g})",
               replace(base, controller="tddob", accel="estimated", Mhat=alpha * Mh))]
    rows, responses = [], []
    for fig, spec in specs:
        io = loop_io(spec, plant)  # built once, read by each summary
        noise = noise_to_torque_gain(io, plant)
        ideal = io.law.acceleration == "ideal"
        rows.append({"figure": fig, "controller": spec.label, "stable": noise["stable"],
                     "noise_to_torque": noise,
                     "disturbance_rejection": disturbance_rejection(io, plant),
                     "margins": stability_margins(io, plant),
                     "one_sample_delay_growth": None if ideal else delay_growth(io, plant)})
        if figure:
            responses.append(frequency_response(io, plant))
    return {"T": T, "q": list(q), "where": where, "loops": rows,
            "figure": plot_bode(responses) if figure else None}


def paper_frequency_section(Ts: list[float], *, out_dir: str | Path | None = None,
                            **kw: Any) -> list[dict[str, Any]]:
    """:func:`paper_frequency` at each T (``tddob analyze two_link --freq``).

    One dict per T as :func:`paper_frequency` returns, with ``figure`` replaced by ``png``
    (``bode_paper_T<ms>ms.png`` in ``out_dir``, or None without one).
    """
    out = []
    for T in Ts:
        d = paper_frequency(T, figure=out_dir is not None, **kw)
        fig = d.pop("figure")
        d["png"] = None
        if fig is not None and out_dir is not None:
            import matplotlib.pyplot as plt

            from tddob.io import atomic_path

            d["png"] = f"bode_paper_T{T * 1e3:g}ms.png"
            with atomic_path(Path(out_dir) / d["png"]) as tmp:
                fig.savefig(tmp, dpi=110)
            plt.close(fig)
        out.append(d)
    return out
