"""``tddob compare``: the tracking benchmark (PD, TD DOB, STD DOB) on one arm or all of them.

Example::

    tddob compare panda --out out/compare/panda
    tddob compare --all --json
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from tddob.errors import ConfigError


def register(sub: Any) -> None:
    from tddob.cli import HelpFormatter, add_robot_arguments
    from tddob.compare import CONTROLLER_KEYS, MOVES

    p = sub.add_parser(
        "compare", help="tracking benchmark: robot x controller table and plots",
        description=(__doc__ or "").splitlines()[0],
        formatter_class=HelpFormatter)
    p.add_argument("robot", nargs="?", default=None,
                   help="a catalog name (tddob robots) or a URDF file path")
    add_robot_arguments(p, positional=False)
    p.add_argument("--all", action="store_true", help="every arm of the catalog")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    p.add_argument("--out", default=None,
                   help="output folder (default out/compare/ROBOT; with --all, one per arm)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--T", type=float, default=1e-3, help="sampling time [s]")
    p.add_argument("--duration", type=float, default=None,
                   help="per run [s] (default move time + 2 s)")
    p.add_argument("--move-time", type=float, default=None,
                   help="[s] (default from the velocity limits, >= 1 s)")
    p.add_argument("--controllers", nargs="+", default=None, metavar="KEY",
                   help=f"subset of: {', '.join(CONTROLLER_KEYS)} (default: all; the "
                        "spelling of simulate --controller)")
    p.add_argument("--moves", nargs="+", default=list(MOVES), choices=MOVES)
    p.add_argument("--gains", default="rule", choices=("rule", "pd", "paper"),
                   help="rule: per-family law; pd: the PD rule for all; paper: 80/40")
    p.add_argument("--mhat", default="constant_part", help="inertia extractor")
    p.add_argument("--payload", type=float, default=1.0, help="[kg] at the last frame")
    p.add_argument("--friction", default="scaled", choices=("scaled", "urdf"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--check-reference", choices=("error", "warn", "ignore"), default="error",
                   help="a move outside the joint limits (a short --move-time): refuse it "
                        "(error), or run it anyway (warn, ignore)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tddob.cli import emit_json, locks_from_args
    from tddob.compare import compare_many
    from tddob.model import catalog

    if args.all == (args.robot is not None):
        raise ConfigError("robot: give one ROBOT or --all (not both, not neither)")
    if args.all and args.tip is not None:
        raise ConfigError("--tip: names a link of one arm, not of --all's")
    names = catalog.robot_names() if args.all else [args.robot]
    base = Path(args.out) if args.out else Path("out") / "compare"
    out = compare_many(names, out=base, per_arm_folders=args.all or not args.out,
                       plots=not args.no_plots, progress=args.all and not args.json,
                       log=None if args.json else print, T=args.T, duration=args.duration,
                       move_time=args.move_time, controllers=args.controllers,
                       moves=args.moves, gains=args.gains, extractor=args.mhat,
                       payload=args.payload, friction=args.friction, seed=args.seed,
                       check_reference=args.check_reference, package_dirs=args.package_dir,
                       locked_joints=locks_from_args(args))
    if args.json:
        emit_json(out)
    return 0
