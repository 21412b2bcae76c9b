"""``tddob robust``: Monte Carlo over the uncertain arm (how likely is the law to fail?).

    tddob robust two_link --controller stddob:K=2,D=10 --vary payload=0:2 \\
        --vary inertia=0.8:1.2 --n 500 --json
    tddob robust panda --controller stddob:K=1 --vary Fv=0:4 --vary pose=0.2:0.8 \\
        --n 200 --workers 2 --out out/robust

Parameters (``--vary NAME=LO:HI`` drawn, ``NAME=VALUE`` fixed): payload [kg] (at
``--payload-link``), inertia (a scale per link), Fc [N m], Fv [N m s/rad], pose (start and
goal as fractions of each joint's range), noise [rad], vnoise [rad/s], alpha (M̂ scale).
Prints the predicted (linear, no simulation) and simulated probability of instability
with 95 % intervals, each verdict kind's, the worst draw and the parameters that drive
failure; ``--out`` writes robust.json, draws.csv and robust.png. See docs/robustness.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser("robust", help="Monte Carlo over the uncertain arm (p_unstable)",
                       description=(__doc__ or "").splitlines()[0],
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    from tddob.cli import add_robot_arguments

    add_robot_arguments(p)
    p.add_argument("--controller", default="stddob:K=2,D=10",
                   help="name:K=V,... (default stddob:K=2,D=10)")
    p.add_argument("--vary", action="append", default=[], metavar="NAME=LO:HI",
                   help="an uncertain parameter (repeatable; see above)")
    p.add_argument("--n", type=int, default=100, help="plants drawn (default 100)")
    p.add_argument("--seed", type=int, default=0, help="the draws' seed (default 0)")
    p.add_argument("--method", choices=("lhs", "sobol", "random"), default="lhs",
                   help="the design (default lhs: Latin hypercube)")
    p.add_argument("--T", type=float, default=1e-3, help="sampling time [s]")
    p.add_argument("--duration", type=float, default=4.0, help="each run [s] (default 4)")
    p.add_argument("--Kp", type=float, default=80.0)
    p.add_argument("--Kd", type=float, default=40.0)
    p.add_argument("--mhat", default="constant_part", help="the M̂ extractor")
    p.add_argument("--payload-link", default=None, help="the frame the payload is fixed to")
    p.add_argument("--q-start", type=float, nargs="+", default=None,
                   help="the move's start [rad] (default: the scenario's; --vary pose "
                        "draws it)")
    p.add_argument("--q-goal", type=float, nargs="+", default=None,
                   help="the move's goal [rad] (default: the scenario's)")
    p.add_argument("--tau-limit", default="none",
                   help="'none' (default: the loop's robustness) or 'urdf' (effort limits)")
    p.add_argument("--interval", choices=("wilson", "clopper-pearson"), default="wilson")
    p.add_argument("--no-simulate", action="store_true",
                   help="the linear prediction only (no runs)")
    p.add_argument("--chunk", type=int, default=64, help="plants per batched run (task)")
    g = p.add_argument_group("execution (one of)")
    g.add_argument("--workers", type=int, default=None,
                   help="N > 1: a local process pool of N workers (default: serial)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a Dask scheduler address (tcp://host:8786)")
    g.add_argument("--dask-local", type=int, default=None, metavar="N",
                   help="a Dask LocalCluster of N single-threaded worker processes")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", default=None, help="folder for robust.json, draws.csv, robust.png")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tddob.cli import emit_json, locks_from_args
    from tddob.errors import ConfigError
    from tddob.robust import parse_vary, robust
    from tddob.sweep.runner import executor_for

    vary = [parse_vary(v) for v in args.vary]  # every item checked before any work
    if args.tau_limit not in ("none", "urdf"):
        raise ConfigError(f"--tau-limit: expected 'none' or 'urdf', got {args.tau_limit!r}")
    with executor_for(workers=args.workers, scheduler=args.scheduler,
                      dask_local=args.dask_local) as ex:
        res = robust(args.robot, controller=args.controller, vary=vary, n=args.n,
                     seed=args.seed, method=args.method, T=args.T, duration=args.duration,
                     Kp=args.Kp, Kd=args.Kd, mhat=args.mhat, payload_link=args.payload_link,
                     start=args.q_start, goal=args.q_goal,
                     tau_limit=None if args.tau_limit == "none" else "urdf",
                     package_dirs=args.package_dir or (), locked_joints=locks_from_args(args),
                     simulate=not args.no_simulate, executor=ex, chunk=args.chunk,
                     interval_method=args.interval,
                     progress=not args.no_progress and not args.json)
    out = res.to_dict()
    if args.out:
        from tddob.io import json_ready, write_json, write_text

        d = Path(args.out)
        write_json(d / "robust.json", json_ready(out))
        write_text(d / "draws.csv", res.to_dataframe().to_csv(index=False))
        res.plot(d / "robust.png")
        out["files"] = ["robust.json", "draws.csv", "robust.png"]
    if args.json:
        emit_json(out)
    else:
        print(res.text())
    return 0
