"""``tddob inspect NAME|PATH``: DOF, joints, limits, M̂ of each extractor and its TDE check."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np


def register(sub: Any) -> None:
    p = sub.add_parser("inspect", help="DOF, joints, limits, M̂ extractors, TDE condition",
                       description="Load a robot (catalog name or URDF path) and report its "
                       "joints, limits, the constant M̂ of every extractor and the TDE "
                       "condition rho(I - M(q)^-1 M̂) < 1 of each.")
    from tddob.cli import add_robot_arguments

    add_robot_arguments(p)
    p.add_argument("--samples", type=int, default=None,
                   help="configurations sampled for the TDE condition (default 1000, "
                        "fewer past 74 joints: inertia.sample_bound; the output says how many)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def load_robot(spec: str, package_dirs: list[str] | None = None,
               locked: list[str] | None = None) -> Any:
    """Deprecated: :func:`tddob.model.load.load_robot` (the one loader; locks add to a catalog
    arm's own)."""
    import warnings

    from tddob.model.load import load_robot as load

    warnings.warn("tddob.cli.inspect.load_robot is deprecated; use tddob.model.load.load_robot",
                  DeprecationWarning, stacklevel=2)
    return load(spec, package_dirs=package_dirs, locked_joints=locked)


def inspect_robot(robot: Any, *, samples: int | None = None, seed: int = 0) -> dict[str, Any]:
    """Moved: :func:`tddob.model.inertia.inspect_robot` (library code, not CLI code)."""
    from tddob.model.inertia import inspect_robot as inspect

    return inspect(robot, samples=samples, seed=seed)


def run(args: argparse.Namespace) -> int:
    from tddob import _validate as val
    from tddob.cli import emit_json

    if args.samples is not None:
        val.positive_int("--samples", args.samples)
    if args.seed < 0:
        from tddob.errors import ConfigError

        raise ConfigError(f"--seed: expected an integer >= 0, got {args.seed}")
    from tddob.cli import robot_from_args

    robot = robot_from_args(args)
    from tddob.model import inertia

    info = inertia.inspect_robot(robot, samples=args.samples, seed=args.seed)
    if args.json:
        emit_json(info)
        return 0
    print(f"{info['name']}: nq = {info['nq']}, nv = {info['nv']}, total mass "
          f"{info['total_mass']:.3f} kg" + (f" ({info['variant']})" if info["variant"] else ""))
    if info["locked_joints"]:
        print(f"locked: {', '.join(info['locked_joints'])}")
    print(f"{'joint':<28} {'lower':>9} {'upper':>9} {'vel':>8} {'effort':>8}")

    def f(x: float | None, unbounded: str = "inf") -> str:
        return unbounded if x is None else f"{x:.3f}"

    for i, j in enumerate(info["joints"]):
        print(f"{j:<28} {f(info['position_lower'][i], '-inf'):>9} "
              f"{f(info['position_upper'][i]):>9} "
              f"{f(info['velocity_limit'][i]):>8} {f(info['effort_limit'][i]):>8}")
    np.set_printoptions(precision=4, suppress=True, linewidth=110)
    for name, e in info["extractors"].items():
        print(f"\nM̂ ({name}):")
        if "error" in e:
            print(f"  unavailable: {e['error']}")
            continue
        print(np.array(e["Mhat"]))
        t = e["tde"]
        how = "gridded" if t["grid_exact"] else f"{t['n']} samples"
        print(f"  TDE condition ({how}): max rho(I - M^-1 M̂) = {t['max_radius']:.4f} -> "
              f"{'satisfied' if t['satisfied'] else 'VIOLATED'} "
              f"({100 * t['violation_fraction']:.1f} % of configurations violate it); "
              f"eig(M^-1 M̂) in [{t['lambda_min']:.3f}, {t['lambda_max']:.3f}]")
        a_both, a_up = e["tde_safe_alpha_both"], e["tde_safe_alpha_upper"]
        def g(x: float | None) -> str:
            return "none exists" if x is None else f"{x:.3f}"

        print(f"  tde_safe alpha (margin 0.1): both sides {g(a_both)}, upper side {g(a_up)}")
    return 0
