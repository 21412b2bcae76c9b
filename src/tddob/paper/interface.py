"""The paper's STD DOB behind a real interface: what a torque-rate limit does to it.

Section V's STD DOB k = 1 (Fig. 10: the two-link arm, eq. (22)'s friction, eq. (24)'s M̂,
Kp = 80, Kd = 40, the step from q(0) to q_d, no effort limit) runs at T = 1 ms for the
paper's 5 s behind :class:`tddob.plant.Interface`:

* ``ideal``: the paper's interface (the torque applied at once, whatever its rate);
* ``rate_1e5``, ``rate_1e4``, ``rate_1e3``: a torque-rate limit of 1e5, 1e4 and 1e3 N m/s
  (1000 N m/s is libfranka's ``kMaxTorqueRate`` on a Panda), the accumulator reading the
  applied torque (``anti_windup="applied"``, the law as the paper states it);
* ``rate_1e3_no_aw``: 1000 N m/s with ``anti_windup="none"`` (a port whose accumulator sums
  its own commands, never reading the drive's torque);
* ``panda_like``: 1000 N m/s, a drive that adds gravity itself, commands late by up to
  0.3 ms and 1 % of them lost.

Per case: the first command and its rate against the limit, the peak commanded and applied
torques, how often the rate limit acted, the error after the move and at the end, the
verdict. The linear analysis (:func:`tddob.analysis.interface_growth`) at the goal gives
the loop's growth as it is, with a one-period delay (jitter's worst case) and missing every
m-th command, with and without the anti-windup; the rate limit itself is a saturation and
has no linearisation (said in the report).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from tddob.paper import runs

__all__ = ["CASES", "scenarios", "run_study", "numbers", "analysis", "figure", "markdown",
           "write"]

#: key -> (label, interface keys of the Scenario, controller parameters)
CASES: dict[str, tuple[str, dict[str, Any], dict[str, Any]]] = {
    "ideal": ("no rate limit (the paper)", {}, {}),
    "rate_1e5": ("1e5 N m/s", {"tau_rate_limit": 1e5}, {}),
    "rate_1e4": ("1e4 N m/s", {"tau_rate_limit": 1e4}, {}),
    "rate_1e3": ("1000 N m/s (libfranka)", {"tau_rate_limit": 1e3}, {}),
    "rate_1e3_no_aw": ("1000 N m/s, no anti-windup", {"tau_rate_limit": 1e3},
                       {"anti_windup": "none"}),
    "panda_like": ("1000 N m/s + drive gravity + 0.3 ms jitter + 1 % missed",
                   {"tau_rate_limit": 1e3, "drive_gravity": True, "jitter": 3e-4,
                    "missed_cycles": 0.01}, {}),
}
SETTLED_AFTER = 1.0  # s: "after the move" (the ideal run's error is below 0.25 rad by then)


def _run() -> Any:
    return next(r for r in runs.RUNS if r.key == "stddob_k1")


def scenarios(T: float = 1e-3, duration: float = runs.HORIZON,
              substeps: int | None = None) -> dict[str, Any]:
    """key -> the :class:`~tddob.scenario.Scenario` of each case (``substeps`` None: the
    reproduction's h <= 0.1 ms)."""
    out = {}
    for key, (_, iface, params) in CASES.items():
        out[key] = runs.scenario(_run(), T, duration=duration, substeps=substeps,
                                 **params).replace(**iface)
    return out


def run_study(T: float = 1e-3, duration: float = runs.HORIZON, *, substeps: int | None = None,
              progress: bool = False) -> dict[str, Any]:
    """key -> Result of each case."""
    from tddob.io import progress_bar

    sc = scenarios(T, duration, substeps)
    out = {}
    bar = progress_bar(len(sc), progress, "interface study")
    for key, s in sc.items():
        out[key] = s.run()
        bar.update(1)
    bar.close()
    return out


def _case_numbers(r: Any, T: float) -> dict[str, Any]:
    e = np.max(np.abs(r.error), axis=1)
    after = r.t >= SETTLED_AFTER
    last = r.t >= r.t[-1] - 1.0
    rate0 = np.abs(r.tau_cmd[0]) / T  # tau_applied_{-1} = 0
    iface = r.metadata.get("interface") or {}
    lim = (r.metadata["plant"].get("interface") or {}).get("tau_rate_limit")
    return {
        "success": r.success, "verdict": r.verdict.kind,
        "first_command_Nm": r.tau_cmd[0].tolist(),
        "first_command_rate_Nm_s": rate0.tolist(),
        "first_rate_over_limit": None if lim is None else (rate0 / np.asarray(lim)).tolist(),
        "peak_tau_cmd_Nm": np.max(np.abs(r.tau_cmd), axis=0).tolist(),
        "peak_tau_applied_Nm": np.max(np.abs(r.tau_applied), axis=0).tolist(),
        "rate_limited_fraction": (iface.get("rate_limited_instants", 0)
                                  / max(1, iface.get("instants", len(r)))),
        "missed_instants": iface.get("missed_instants", 0),
        "max_error_after_1s_rad": float(e[after].max()) if after.any() else None,
        "rms_error_last_1s_rad": float(np.sqrt(np.mean(np.square(r.error[last])))),
        "error_at_end_rad": float(e[-1]),
    }


def numbers(results: dict[str, Any], T: float) -> dict[str, Any]:
    """key -> the case's numbers (JSON-ready), plus ``label`` each."""
    return {key: {"label": CASES[key][0], **_case_numbers(r, T)} for key, r in results.items()}


def analysis(T: float = 1e-3) -> dict[str, Any]:
    """The linear analysis at the goal (gravity linearised, viscous friction 3 N m s/rad):
    :func:`tddob.analysis.interface_growth` of STD DOB k = 1 with and without anti-windup."""
    from tddob.analysis import LinearPlant, LoopSpec, interface_growth

    robot = runs.paper_robot()
    plant = LinearPlant.from_robot(robot, runs.Q_GOAL, viscous=runs.FV, gravity="linearised")
    Mh = runs.paper_mhat(robot)
    out = {}
    for key, params in (("applied", {}), ("no_anti_windup", {"anti_windup": "none"})):
        spec = LoopSpec("stddob", Mh, T, Kp=runs.KP, Kd=runs.KD, K=1.0, params=params)
        out[key] = interface_growth(spec, plant)
    return out


def figure(results: dict[str, Any], path: Any = None, *, t_torque: float = 0.3) -> Any:
    """(a) joint 1's commanded and applied torque over the first ``t_torque`` s; (b) the
    error envelope max |e| per 0.05 s over the run, log scale."""
    from tddob.plotting import bin_max, save, subplots

    fig, axes = subplots()
    ax = axes[0, 0]
    styles = {"ideal": "0.6", "rate_1e5": "C0-", "rate_1e4": "C2-", "rate_1e3": "C3-",
              "rate_1e3_no_aw": "C1--", "panda_like": "C4:"}
    for key in ("ideal", "rate_1e4", "rate_1e3", "rate_1e3_no_aw"):
        r = results[key]
        m = r.t <= t_torque
        ax.plot(r.t[m], r.tau_applied[m, 0], styles[key], lw=0.7 if key == "ideal" else 1.4,
                label=f"{CASES[key][0]}: applied")
        if key != "ideal":
            ax.plot(r.t[m], r.tau_cmd[m, 0], styles[key], lw=0.6, alpha=0.5)
    ax.set_ylim(-700, 700)
    ax.set_title("(a) joint 1 torque: applied (thick), commanded (thin)", fontsize=9)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tau [N m]")
    ax = axes[0, 1]
    for key, r in results.items():
        t, env = bin_max(r.t, np.max(np.abs(r.error), axis=1), 0.05)
        ax.semilogy(t, env, styles.get(key, "-"), lw=1.2, label=CASES[key][0])
    ax.set_title("(b) error envelope (max |e| per 0.05 s)", fontsize=9)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("max |e| over joints [rad]")
    for ax in axes[0]:
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6)
    T = float(next(iter(results.values())).metadata["T"])
    fig.suptitle(f"STD DOB k = 1 (Fig. 10's run) behind a torque-rate limit, "
                 f"T = {T * 1e3:g} ms")
    return save(fig, path)


def _v(x: Any) -> str:
    return ", ".join(f"{v:.3g}" for v in x)


def markdown(nums: dict[str, Any], lin: dict[str, Any]) -> list[str]:
    """The REPORT.md section (every number computed by this module)."""
    r3, ideal, no_aw = nums["rate_1e3"], nums["ideal"], nums["rate_1e3_no_aw"]
    lines = [
        "## The real interface: what a torque-rate limit does to STD DOB",
        "",
        "Fig. 10's STD DOB k = 1 behind `tddob.plant.Interface` (`tddob.paper.interface`, "
        "`fig_interface.png`). Its first command is "
        f"[{_v(ideal['first_command_Nm'])}] N m, a rate of "
        f"[{_v(ideal['first_command_rate_Nm_s'])}] N m/s from rest: "
        f"[{_v(r3['first_rate_over_limit'])}] times libfranka's 1000 N m/s, which libfranka's "
        "`controller_torque_discontinuity` reflex rejects. Limiting the rate instead "
        "(the drive clips the torque's change per period, as `franka::limitRate` does):",
        "",
        "| case | verdict | peak tau_cmd [N m] | peak tau_applied [N m] | rate limit acted "
        "| max e after 1 s [rad] | e at the end [rad] |",
        "|---|---|---|---|---|---|---|",
    ]
    for n in nums.values():
        lines.append(f"| {n['label']} | {n['verdict']} | {_v(n['peak_tau_cmd_Nm'])} | "
                     f"{_v(n['peak_tau_applied_Nm'])} | "
                     f"{100 * n['rate_limited_fraction']:.0f} % | "
                     f"{n['max_error_after_1s_rad']:.3g} | {n['error_at_end_rad']:.3g} |")
    la, ln = lin["applied"], lin["no_anti_windup"]
    lines += [
        "",
        f"At 1000 N m/s the rate limit acts at {100 * r3['rate_limited_fraction']:.0f} % of "
        f"the instants: the loop becomes a rate-limited relay, its error at the end is "
        f"{r3['error_at_end_rad']:.3g} rad against {ideal['error_at_end_rad']:.3g} rad "
        "without the limit. Because the accumulator reads the applied torque it does not "
        f"wind up (commanded peak {_v(r3['peak_tau_cmd_Nm'])} N m); an accumulator that sums "
        f"its own commands does (peak {_v(no_aw['peak_tau_cmd_Nm'])} N m, error "
        f"{no_aw['error_at_end_rad']:.3g} rad at the end). The rate limit is a saturation: the "
        "linear analysis has no linearisation of it and leaves it out.",
        "",
        f"The linear analysis at the goal (`tddob.analysis.interface_growth`): growth "
        f"{la['nominal']:+.3g} 1/s as the paper states the loop; "
        f"{la['one_period_delay']:+.3g} 1/s with a one-period actuator delay (jitter's worst "
        "case); missing every 2nd / 5th / 10th command (torque held) "
        f"{la['missed_every'][2]:+.3g} / {la['missed_every'][5]:+.3g} / "
        f"{la['missed_every'][10]:+.3g} 1/s with the accumulator reading the applied torque, "
        f"{ln['missed_every'][2]:+.3g} / {ln['missed_every'][5]:+.3g} / "
        f"{ln['missed_every'][10]:+.3g} 1/s without anti-windup.",
    ]
    return lines


def run_and_write(out: str | Path, T: float = 1e-3, *, substeps: int | None = None,
                  progress: bool = False,
                  duration: float = runs.HORIZON) -> tuple[dict[str, str], Any, Any]:
    """Run the study and write ``interface.json`` and ``fig_interface.png`` into ``out``:
    (the files written, the numbers, the analysis), for :func:`markdown` (the reproduction
    puts the section and its numbers into claims.json)."""
    from tddob.io import write_json

    out = Path(out)
    results = run_study(T, duration, substeps=substeps, progress=progress)
    nums, lin = numbers(results, T), analysis(T)
    files = {"interface.json": str(write_json(out / "interface.json",
                                              {"T": T, "cases": nums, "analysis": lin}))}
    figure(results, out / "fig_interface.png")
    files["fig_interface.png"] = str(out / "fig_interface.png")
    return files, nums, lin


def write(out: str | Path, T: float = 1e-3, *, substeps: int | None = None,
          progress: bool = False, report: str | Path | None = None,
          duration: float = runs.HORIZON) -> dict[str, str]:
    """Run the study, write ``interface.json`` and ``fig_interface.png`` into ``out``, and
    append the section to ``report`` (REPORT.md) when given; returns the files written."""
    from tddob.io import write_text

    files, nums, lin = run_and_write(out, T, substeps=substeps, progress=progress,
                                     duration=duration)
    if report is not None:
        text = Path(report).read_text(encoding="utf-8").rstrip("\n")
        write_text(report, text + "\n\n" + "\n".join(markdown(nums, lin)) + "\n")
    return files
