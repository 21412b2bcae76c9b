"""``tddob controllers``: the controllers ``build`` knows, with parameters and defaults."""

from __future__ import annotations

import argparse
from typing import Any

COMMON = {"Mhat": "required (nv, nv) except for the oracles", "T": "required [s]",
          "Kp": "required [1/s^2]", "Kd": "required [1/s]", "tau_limit": None}


def register(sub: Any) -> None:
    p = sub.add_parser("controllers", help="list the controllers (parameters, defaults)",
                       description="List the controllers with their parameters and defaults.")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tddob.cli import emit_json
    from tddob.controllers import CONTROLLERS

    rows = [info.to_dict() for info in CONTROLLERS.values()]
    if args.json:
        emit_json({"common": COMMON, "controllers": rows})
        return 0
    w = max(len(r["name"]) for r in rows)
    print("common parameters: " + ", ".join(f"{k}" for k in COMMON)
          + " (tau_limit default None)")
    for r in rows:
        oracle = "  [ORACLE: needs the Robot]" if r["needs_robot"] else ""
        print(f"{r['name']:<{w}}  {r['description']}{oracle}")
        print(f"{'':<{w}}  paper: {r['paper_eq']}")
        params = ", ".join(f"{k}={v!r}" for k, v in r["params"].items()) or "(none)"
        print(f"{'':<{w}}  params: {params}")
    return 0
