"""``tddob bench``: per-step cost of the dynamics, the controllers, simulate and batches.

Every figure is a median over repeats (each repeat times a loop of calls) and is also
given as a ratio to the raw ``pin.aba`` call on the same robot in the same run, which
is what to compare across machines (the absolute times move with the load). Robots:
two_link, ur5, panda and a generated serial chain of N = 2 .. 64 revolute links
(:func:`chain_urdf`). The targets of the issue are reported as met / not met; nothing
here fails (the test suite runs ``--quick`` and checks only the keys).

Output: a table on stdout (or ``--json``), ``bench.json`` and ``bench.png`` (cost vs DOF,
log-log) in ``--out`` (default ``benchmarks/out``), written atomically.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["register", "run", "run_benchmark", "chain_urdf", "TARGETS"]

#: (key, description, limit): the issue's targets, each a ratio that must stay <= limit
TARGETS = (
    ("simulate_panda", "simulate per step / pin.aba (panda, STD DOB, 1 sub-step, full "
     "logging, friction on)", 2.0),
    ("controller_7dof", "STD DOB step alone / pin.aba (panda, 7 joints)", 1.0),
    ("batch_B64", "batched per env-step / abaInParallel per env (panda, B = 64)", 1.5),
    ("slope_8_64", "log-log slope of simulate per step vs links, chain N = 8..64", 1.2),
    ("import", "import tddob / import pinocchio (fresh interpreters)", 1.5),
)
CHAIN_N = (2, 4, 8, 16, 32, 64)
BATCH_B = (1, 16, 64, 256)


def register(sub: Any) -> None:
    p = sub.add_parser("bench", help="per-step cost benchmark (ratios to pin.aba)",
                       description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--quick", action="store_true",
                   help="tiny repeats and fewer robots (a smoke run, numbers meaningless)")
    p.add_argument("--json", action="store_true", help="print the JSON instead of the table")
    p.add_argument("--out", default="benchmarks/out", help="directory for bench.json/png")
    p.add_argument("--no-plot", action="store_true", help="skip the PNG")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tddob.cli import emit_json

    report = run_benchmark(quick=args.quick, out=args.out, plot=not args.no_plot,
                           log=None if args.json else print)
    if args.json:
        emit_json(report)
    else:
        print(format_table(report))
    return 0


# ----------------------------------------------------------------------- timing
def per_call(fn: Callable[[], Any], *, number: int, repeats: int,
             budget: float = 0.02) -> float:
    """Median over ``repeats`` of the mean time of ``number`` calls of fn [s] (fewer
    calls per repeat for slow functions: about ``budget`` seconds a repeat, >= 5)."""
    t = time.perf_counter()
    fn()
    first = time.perf_counter() - t
    number = max(5, min(number, int(budget / max(first, 1e-9))))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t) / number)
    times.sort()
    return times[len(times) // 2]


def chain_urdf(n: int) -> str:
    """A planar serial chain of n revolute links in the horizontal plane (z axes, links
    0.1 m along x, 1 kg each): gravity does no work, so the benchmark's small step is a
    stable, well-conditioned motion for every n."""
    parts = ['<?xml version="1.0"?>', f'<robot name="chain{n}">', '<link name="base"/>']
    parent = "base"
    for i in range(n):
        parts.append(
            f'<joint name="j{i}" type="revolute"><parent link="{parent}"/>'
            f'<child link="l{i}"/><origin xyz="{0.0 if i == 0 else 0.1} 0 0"/>'
            f'<axis xyz="0 0 1"/><limit lower="-3.14" upper="3.14" effort="1000" '
            f'velocity="100"/></joint>'
            f'<link name="l{i}"><inertial><origin xyz="0.05 0 0"/><mass value="1.0"/>'
            f'<inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/>'
            f'</inertial></link>')
        parent = f"l{i}"
    parts.append("</robot>")
    return "\n".join(parts)


def _setup(robot: Any) -> dict[str, Any]:
    """A stable STD DOB scenario near a configuration q0 (M̂ = 0.5 M(q0): the TDE
    condition holds near q0), a small step, paper-like friction scaled to the arm."""
    import numpy as np

    lo, hi = robot.position_limits
    q0 = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
    Mhat = 0.5 * robot.mass_matrix(robot.configuration(q0))
    return {"q0": q0, "Mhat": Mhat, "qf": q0 + 0.05}


def _robot_costs(robot: Any, *, quick: bool, T: float = 1e-3, Fc: float = 0.5,
                 Fv: float = 0.3) -> dict[str, Any]:
    import numpy as np
    import pinocchio as pin

    from tddob.controllers import build, controller_names
    from tddob.controllers.base import Measurement
    from tddob.plant import Friction, Plant
    from tddob.references import Quintic, new_sample
    from tddob.simulation import simulate

    number, repeats = (200, 3) if quick else (3000, 9)
    m = robot.model
    d = m.createData()
    rng = np.random.default_rng(0)
    nv = robot.nv
    q = robot.configuration(robot.random_coordinates(rng))
    v = rng.standard_normal(nv)
    tau = rng.standard_normal(nv)
    a = rng.standard_normal(nv)
    row: dict[str, Any] = {"nv": nv, "nq": robot.nq}
    t_aba = per_call(lambda: pin.aba(m, d, q, v, tau), number=number, repeats=repeats)
    row["aba_us"] = t_aba * 1e6
    row["crba_us"] = per_call(lambda: pin.crba(m, d, q), number=number,
                              repeats=repeats) * 1e6
    row["rnea_us"] = per_call(lambda: pin.rnea(m, d, q, v, a), number=number,
                              repeats=repeats) * 1e6
    # ----------------------------------------------------------- controllers
    s = _setup(robot)
    ctrl_us: dict[str, float] = {}
    step_us: dict[str, float] = {}
    ref = new_sample(nv)
    ref.q[:] = s["qf"]
    meas = Measurement(0.0, robot.coordinates(q), v.copy(), a.copy())
    for name in controller_names():
        kw: dict[str, Any] = {"robot": robot} if name in ("ct", "stddob_exact") else \
            {"Mhat": s["Mhat"]}
        c = build(name, nv=nv, T=T, Kp=100.0, Kd=20.0, **kw)
        c.reset(s["q0"], np.zeros(nv))
        if c.acceleration is None:
            meas.a = None
        else:
            meas.a = a.copy()
        step, commit = c.step, c.commit

        def once(step: Any = step, commit: Any = commit) -> None:
            commit(step(meas, ref))

        pair = per_call(once, number=number, repeats=repeats)
        tau_c = np.zeros(nv)
        def commit_only(commit: Any = commit, tau_c: Any = tau_c) -> None:
            commit(tau_c)

        alone = per_call(commit_only, number=number, repeats=repeats)
        ctrl_us[name] = pair * 1e6
        step_us[name] = max(pair - alone, 0.0) * 1e6
    row["controller_us"] = ctrl_us  # step + commit: the controller's work per period
    row["controller_step_us"] = step_us  # step alone (pair minus a commit alone)
    # ----------------------------------------------------------- simulate
    plant = Plant(robot, friction=Friction(Fc=Fc, Fv=Fv))
    c = build("stddob", nv=nv, Mhat=s["Mhat"], T=T, Kp=100.0, Kd=20.0)
    n_steps = 300 if quick else 1000
    move = Quintic(s["q0"], s["qf"], n_steps * T)
    sims = []
    for _ in range(3 if quick else 7):
        res = simulate(plant, c, move, T=T, duration=n_steps * T, q0=s["q0"], seed=0)
        sims.append(res.metadata["wall_time_s"] / (res.metadata["steps_done"] + 1))
    sims.sort()
    row["simulate_us"] = sims[len(sims) // 2] * 1e6
    row["simulate_loop"] = res.metadata["loop"]
    row["simulate_success"] = res.success
    row["ratio"] = {"crba": row["crba_us"] / row["aba_us"], "rnea": row["rnea_us"] / row["aba_us"],
                    "simulate": row["simulate_us"] / row["aba_us"],
                    **{f"ctrl_{k}": val / row["aba_us"] for k, val in ctrl_us.items()},
                    **{f"step_{k}": val / row["aba_us"] for k, val in step_us.items()}}
    return row


def _batch_costs(robot: Any, *, quick: bool, T: float = 1e-3, threads: int = 1
                 ) -> dict[str, Any]:
    import numpy as np
    import pinocchio as pin

    from tddob.batch import simulate_batch
    from tddob.controllers import build
    from tddob.plant import Friction, Plant
    from tddob.references import Step

    s = _setup(robot)
    nv = robot.nv
    m = robot.model
    rng = np.random.default_rng(1)
    plant = Plant(robot, friction=Friction(Fc=0.5, Fv=0.3))
    out: dict[str, Any] = {}
    for B in (BATCH_B[:2] if quick else BATCH_B):
        pool = pin.ModelPool(m, max(threads, 1))
        Q = np.stack([robot.configuration(robot.random_coordinates(rng)) for _ in range(B)])
        V, U = rng.standard_normal((B, nv)), rng.standard_normal((B, nv))
        A = np.zeros((B, nv))
        number = max(5, (50 if quick else 2000) // B)
        def par(pool: Any = pool, Q: Any = Q, V: Any = V, U: Any = U, A: Any = A) -> None:
            pin.abaInParallel(threads, pool, Q.T, V.T, U.T, A.T)

        t_par = per_call(par, number=number, repeats=3 if quick else 7) / B
        ctrl = build("stddob", nv=nv, Mhat=s["Mhat"], T=T, Kp=100.0, Kd=20.0)
        n_steps = 50 if quick else max(200, 4000 // B)
        walls = []
        for _ in range(3 if quick else 5):
            br = simulate_batch(plant, ctrl, Step(s["qf"]), T=T, duration=n_steps * T,
                                q0=s["q0"], B=B, seeds=0, threads=threads)
            done = max(r.metadata["steps_done"] for r in br) + 1
            walls.append(br.wall_time_s / done / B)
        walls.sort()
        t_env = walls[len(walls) // 2]
        out[str(B)] = {"abaInParallel_per_env_us": t_par * 1e6, "batch_per_env_us": t_env * 1e6,
                       "ratio_to_abaInParallel": t_env / t_par,
                       "success": int(br.success.sum())}
    return out


def _import_times(*, quick: bool) -> dict[str, Any]:
    """Median wall time of ``import X`` in fresh interpreters (python -X importtime's
    total would exclude the interpreter start; this includes it for both)."""
    code = "import time, sys; t = time.perf_counter(); import {m}; " \
           "sys.stdout.write(str(time.perf_counter() - t))"
    res: dict[str, Any] = {}
    for mod in ("pinocchio", "tddob"):
        ts = []
        for _ in range(3 if quick else 7):
            p = subprocess.run([sys.executable, "-c", code.format(m=mod)], capture_output=True,
                               text=True, check=True)
            ts.append(float(p.stdout))
        ts.sort()
        res[f"{mod}_s"] = ts[len(ts) // 2]
    res["ratio"] = res["tddob_s"] / res["pinocchio_s"]
    return res


_LONG_RUN = r"""
import json, resource, sys, time
import numpy as np
from tddob.robot import Robot
from tddob.plant import Friction, Plant
from tddob.references import Step
from tddob.controllers import build
from tddob.simulation import simulate
r = Robot.from_name("panda")
lo, hi = r.position_limits
q0 = 0.5 * (lo + hi)
Mhat = 0.5 * r.mass_matrix(r.configuration(q0))
T = 1e-4
c = build("stddob", nv=r.nv, Mhat=Mhat, T=T, Kp=100.0, Kd=20.0)
res = simulate(Plant(r, friction=Friction(Fc=0.5, Fv=0.3)), c, Step(q0 + 0.05), T=T,
               duration=float(sys.argv[1]), q0=q0, seed=0, log_every=100)
print(json.dumps({"duration": float(sys.argv[1]), "wall_s": res.metadata["wall_time_s"],
                  "rows": len(res), "success": res.success,
                  "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def _long_run() -> dict[str, Any]:
    """60 s at T = 0.1 ms on panda (decimated logging) and 30 s: RSS and linear time."""
    runs = []
    for dur in (30.0, 60.0):
        p = subprocess.run([sys.executable, "-c", _LONG_RUN, str(dur)], capture_output=True,
                           text=True, check=True)
        runs.append(json.loads(p.stdout.strip().splitlines()[-1]))
    r30, r60 = runs
    return {"runs": runs, "time_ratio_60_30": r60["wall_s"] / r30["wall_s"],
            "linear": abs(r60["wall_s"] / r30["wall_s"] - 2.0) < 0.3,
            "rss_ok": r60["max_rss_mb"] < 500.0}


def _slope(xs: list[float], ys: list[float]) -> float:
    import numpy as np

    return float(np.polyfit(np.log(xs), np.log(ys), 1)[0])


# ------------------------------------------------------------------------ driver
def run_benchmark(*, quick: bool = False, out: str | Path | None = "benchmarks/out",
                  plot: bool = True, log: Callable[[str], Any] | None = None) -> dict[str, Any]:
    """Run the benchmark; returns the report (also written to ``out``/bench.json)."""
    import numpy as np
    import pinocchio as pin

    from tddob import __version__
    from tddob.robot import Robot

    say = log or (lambda _msg: None)
    names = ["two_link", "panda"] if quick else ["two_link", "ur5", "panda"]
    chain_n = CHAIN_N[:3] if quick else CHAIN_N
    robots: dict[str, Any] = {}
    for name in names:
        say(f"bench: {name}")
        robots[name] = _robot_costs(Robot.from_name(name), quick=quick)
    for n in chain_n:
        say(f"bench: chain{n}")
        # light links: the named robots' friction would dominate them (Fc = Fv = 0.01)
        robots[f"chain{n}"] = _robot_costs(Robot.from_urdf(chain_urdf(n)), quick=quick,
                                           Fc=0.01, Fv=0.01)
    say("bench: batched (panda)")
    panda = Robot.from_name("panda")
    batch = _batch_costs(panda, quick=quick)
    say("bench: import times")
    imports = _import_times(quick=quick)
    long_run = None
    if not quick:
        say("bench: 60 s long run")
        long_run = _long_run()

    xs = [n for n in chain_n if n >= 8]
    slope = (_slope([float(n) for n in xs], [robots[f"chain{n}"]["simulate_us"] for n in xs])
             if len(xs) >= 2 else None)
    slope_aba = (_slope([float(n) for n in xs], [robots[f"chain{n}"]["aba_us"] for n in xs])
                 if len(xs) >= 2 else None)
    values = {
        "simulate_panda": robots["panda"]["ratio"]["simulate"],
        "controller_7dof": robots["panda"]["ratio"]["step_stddob"],
        "batch_B64": batch.get("64", {}).get("ratio_to_abaInParallel"),
        "slope_8_64": slope,
        "import": imports["ratio"],
    }
    targets = {}
    for key, desc, limit in TARGETS:
        val = values[key]
        targets[key] = {"description": desc, "value": val, "limit": limit,
                        "met": None if val is None else bool(val <= limit)}
    report = {
        "quick": quick, "tddob": __version__, "pinocchio": str(pin.__version__),
        "numpy": np.__version__, "python": platform.python_version(),
        "machine": platform.machine(), "note": "medians; ratios to pin.aba of the same "
        "robot in the same run are the figures to compare (absolute times move with load)",
        "robots": robots, "batch_panda": batch, "import": imports, "long_run": long_run,
        "targets": targets,
        "context": {"slope_8_64_of_pin_aba": slope_aba},
    }
    if out is not None:
        from tddob.io import json_ready, write_json

        outdir = Path(out)
        outdir.mkdir(parents=True, exist_ok=True)
        write_json(outdir / "bench.json", json_ready(report))
        if plot:
            plot_report(report, outdir / "bench.png")
    return report


def plot_report(report: dict[str, Any], path: str | Path) -> Path:
    """Cost per call vs DOF (log-log) for the chain, the named robots as markers."""
    import matplotlib

    matplotlib.use("Agg")
    import io as _io

    import matplotlib.pyplot as plt

    from tddob.io import write_bytes

    robots = report["robots"]
    chain = sorted((r["nv"], r) for k, r in robots.items() if k.startswith("chain"))
    fig, ax = plt.subplots(figsize=(7, 4.5))
    series = [("aba_us", "pin.aba"), ("crba_us", "pin.crba"), ("rnea_us", "pin.rnea"),
              ("simulate_us", "simulate / step (STD DOB)")]
    for key, label in series:
        ax.plot([n for n, _ in chain], [r[key] for _, r in chain], "o-", label=label)
    ax.plot([n for n, _ in chain], [r["controller_us"]["stddob"] for _, r in chain], "s--",
            label="STD DOB step+commit")
    for name, r in robots.items():
        if not name.startswith("chain"):
            ax.plot(r["nv"], r["simulate_us"], "k^")
            ax.annotate(name, (r["nv"], r["simulate_us"]), fontsize=7)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("degrees of freedom (serial chain; ^ named robots, simulate)")
    ax.set_ylabel("time per call [us]")
    ax.set_title("tddob per-step cost (medians)" + (" [quick: not meaningful]"
                                                    if report["quick"] else ""))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    return write_bytes(path, buf.getvalue())


def format_table(report: dict[str, Any]) -> str:
    """The report as text tables (ratios to pin.aba; aba itself in us)."""
    robots = report["robots"]
    ctrls = list(next(iter(robots.values()))["controller_us"])
    head = ["robot", "nv", "aba[us]", "crba", "rnea", "simulate"] + ctrls
    lines = ["per call, as a ratio to pin.aba on the same robot (controllers: step alone; "
             "step+commit in the JSON)",
             " ".join(f"{h:>12}" for h in head)]
    for name, r in robots.items():
        cells = [name, str(r["nv"]), f"{r['aba_us']:.2f}", f"{r['ratio']['crba']:.2f}",
                 f"{r['ratio']['rnea']:.2f}", f"{r['ratio']['simulate']:.2f}"]
        cells += [f"{r['ratio'][f'step_{c}']:.2f}" for c in ctrls]
        lines.append(" ".join(f"{c:>12}" for c in cells))
    lines.append("")
    lines.append("batched (panda, STD DOB, friction, full logging), per env-step:")
    lines.append(f"{'B':>6} {'abaInPar[us]':>13} {'batch[us]':>10} {'ratio':>7}")
    for B, r in report["batch_panda"].items():
        lines.append(f"{B:>6} {r['abaInParallel_per_env_us']:>13.2f} "
                     f"{r['batch_per_env_us']:>10.2f} {r['ratio_to_abaInParallel']:>7.2f}")
    imp = report["import"]
    lines.append("")
    lines.append(f"import pinocchio {imp['pinocchio_s'] * 1e3:.0f} ms, import tddob "
                 f"{imp['tddob_s'] * 1e3:.0f} ms (ratio {imp['ratio']:.2f})")
    if report.get("long_run"):
        lr = report["long_run"]
        lines.append(f"long run (panda, T = 0.1 ms, log_every=100): 60 s / 30 s wall = "
                     f"{lr['time_ratio_60_30']:.2f}, max RSS "
                     f"{lr['runs'][1]['max_rss_mb']:.0f} MB")
    ctx = report.get("context", {}).get("slope_8_64_of_pin_aba")
    if ctx is not None:
        lines.append(f"log-log slope 8..64 links of pin.aba itself: {ctx:.2f}")
    lines.append("")
    lines.append("targets:")
    for t in report["targets"].values():
        v = "n/a" if t["value"] is None else f"{t['value']:.2f}"
        met = {True: "MET", False: "NOT MET", None: "n/a"}[t["met"]]
        lines.append(f"  {met:>8}  {v:>6} <= {t['limit']:<4}  {t['description']}")
    if report["quick"]:
        lines.append("(--quick: tiny repeats, the numbers are not meaningful)")
    return "\n".join(lines)
