"""The exported C against the Python law, both closing the same loop.

:func:`compare_sil` runs a scenario twice on the reference loop: with the Python controller
of the exported law (:func:`tddob.export.law.exported_law`, the saturation it will see
included) and with the compiled ``NAME.c`` (:func:`tddob.export.sil.compile_law`), and
gives the largest differences of the trajectories and torques.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["compare_sil", "loop_kwargs", "plot_sil"]


def loop_kwargs(built: Any, steps: int | None = None) -> dict[str, Any]:
    """The scenario's :func:`tddob.simulate` arguments on the reference loop, logging every
    instant, with ``substeps="auto"`` resolved once for the scenario's own controller (the
    compiled law has no ``law`` for the step analysis to read, so both runs take this
    step), and the duration cut to ``steps`` instants when given."""
    from tddob.loop.step import auto_substeps

    kw = {**built.sim_kwargs, "loop": "reference", "log_every": 1}
    T = float(kw["T"])
    if steps is not None:
        kw["duration"] = min(float(kw["duration"]), steps * T)
    if kw.get("substeps") == "auto":
        kw["substeps"] = auto_substeps(built.plant, built.controller, built.reference, T=T,
                                       duration=float(kw["duration"]),
                                       integrator=kw.get("integrator", "euler"),
                                       q0=kw.get("q0"))
    return kw


def compare_sil(scenario: Any, folder: str | Path, name: str = "tddob_law", *,
                steps: int | None = None, compiled: Any = None,
                plot: str | Path | None = None) -> dict[str, Any]:
    """Max |difference| of q, v, tau_applied and d_hat between the Python law and the C law.

    Args:
        scenario: what :func:`tddob.export.export_law` exported (a Scenario, dict or file).
        folder, name: the export.
        steps: sampling instants to run (default: the scenario's duration).
        compiled: a :class:`~tddob.export.sil.CompiledController` to reuse.
        plot: a PNG path: both trajectories and their difference (:func:`plot_sil`).

    Returns:
        ``{"rows", "max_abs_q" [rad], "max_abs_v" [rad/s], "max_abs_tau" [N m],
        "max_abs_d_hat" [N m], "saturated_rows", "compile_s", "python_s", "c_s"}``.
    """
    from tddob.export import scenario_of
    from tddob.export.law import exported_law
    from tddob.export.sil import compile_law
    from tddob.loop import simulate

    s = scenario_of(scenario)
    b = s.build()
    ex = exported_law(b.controller, joint_names=b.robot.joint_names,
                      plant_tau_limit=b.plant.tau_limit,
                      plant_tau_rate_limit=b.plant.tau_rate_limit, robot=b.robot.name)
    c = compiled if compiled is not None else compile_law(folder, name, spec=b.controller.spec)
    kw = loop_kwargs(b, steps)
    rp = simulate(b.plant, ex.controller, b.reference, **kw)
    rc = simulate(b.plant, c, b.reference, **kw)
    n = min(len(rp), len(rc))

    def diff(a: Any, b_: Any) -> float:
        if a is None or b_ is None:
            return 0.0 if a is None and b_ is None else float("nan")
        return float(np.max(np.abs(np.asarray(a)[:n] - np.asarray(b_)[:n]))) if n else 0.0

    if plot is not None:
        plot_sil(rp, rc, plot)
    lim = ex.law.tau_limit
    sat = 0 if lim is None else int(np.sum(np.any(np.abs(rp.tau_applied[:n]) >= lim, axis=1)))
    return {"rows": n, "rows_python": len(rp), "rows_c": len(rc),
            "max_abs_q": diff(rp.q, rc.q), "max_abs_v": diff(rp.v, rc.v),
            "max_abs_tau": diff(rp.tau_applied, rc.tau_applied),
            "max_abs_d_hat": diff(getattr(rp, "d_hat", None), getattr(rc, "d_hat", None)),
            "saturated_rows": sat,
            "drive_rate_limited": {"python": _rate_limited(rp), "c": _rate_limited(rc)},
            "substeps": kw["substeps"], "compile_s": c.compile_s,
            "python_s": rp.metadata.get("wall_time_s"), "c_s": rc.metadata.get("wall_time_s")}


def _rate_limited(res: Any) -> int:
    """Instants at which the plant's drive clipped the torque rate (0 without a limit)."""
    return int((res.metadata.get("interface") or {}).get("rate_limited_instants", 0))


def plot_sil(python: Any, c: Any, path: str | Path | None = None) -> Any:
    """(a) q per joint, the Python law solid and the C law dashed; (b) |q_C - q_py| [rad]
    and |tau_C - tau_py| [N m] per instant (largest over the joints, log scale; exact
    zeros drawn at 1e-18). Written atomically to ``path``; without one, the Figure."""
    from tddob.plotting import save, subplots

    n = min(len(python), len(c))
    fig, ax = subplots(1, 2)
    t = python.t[:n]
    names = python.metadata.get("joint_names") or [str(j) for j in range(python.q.shape[1])]
    for j, name in enumerate(names):
        line, = ax[0, 0].plot(t, python.q[:n, j], label=f"{name} (Python)")
        ax[0, 0].plot(t, c.q[:n, j], "--", color=line.get_color(), label=f"{name} (C)")
    ax[0, 0].set(xlabel="t [s]", ylabel="q [rad]", title="(a) the Python law and the C law")
    ax[0, 0].legend(fontsize=7)
    floor = 1e-18
    dq = np.max(np.abs(c.q[:n] - python.q[:n]), axis=1)
    dt = np.max(np.abs(c.tau_applied[:n] - python.tau_applied[:n]), axis=1)
    ax[0, 1].semilogy(t, np.maximum(dq, floor), label="|q_C - q_py| [rad]")
    ax[0, 1].semilogy(t, np.maximum(dt, floor), label="|tau_C - tau_py| [N m]")
    ax[0, 1].axhline(1e-12, color="k", lw=0.8, ls=":", label="1e-12 rad (the bound on q)")
    ax[0, 1].set(xlabel="t [s]", ylabel="largest over the joints",
                 title="(b) C minus Python, same loop")
    ax[0, 1].legend(fontsize=7)
    return save(fig, None if path is None else Path(path))
