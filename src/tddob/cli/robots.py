"""``tddob robots``: the names ``Robot.from_name`` knows, with their DOF."""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser("robots", help="list the robot names (with DOF)",
                       description="List the robots tddob can load by name.")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tddob.cli import emit_json
    from tddob.model import catalog
    from tddob.model.robot import Robot

    rows: list[dict[str, Any]] = []
    for name in catalog.robot_names():
        e = catalog.entry(name)
        robot = Robot.from_name(name)
        rows.append({"name": name, "nq": robot.nq, "nv": robot.nv, "origin": e.origin,
                     "locked_joints": list(e.locked_joints), "description": e.description})
    if args.json:
        emit_json(rows)
    else:
        w = max(len(r["name"]) for r in rows)
        print(f"{'name':<{w}}  nq  nv  description")
        for r in rows:
            print(f"{r['name']:<{w}}  {r['nq']:>2}  {r['nv']:>2}  {r['description']}")
    return 0
