"""``tddob edit-urdf``: write a payload / scaled-inertia variant of a URDF (only the edited
<inertial> elements change; mimic, transmissions, comments and the rest are kept)."""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser("edit-urdf", help="write a URDF with a payload or scaled inertias",
                       description="Merge a rigid payload into a link's inertial, or scale "
                       "every link's mass and inertia, and write the URDF (model mismatch "
                       "for other tools; the same variants as Robot.with_payload / "
                       "with_scaled_inertia).")
    from tddob.cli import add_robot_arguments

    add_robot_arguments(p)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--payload", type=float, metavar="MASS", help="payload mass [kg]")
    g.add_argument("--scale", type=float, help="factor for every link's mass and inertia")
    p.add_argument("--link", help="the link carrying the payload (required with --payload)")
    p.add_argument("--com", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "Z"),
                   help="payload COM in the link frame [m] (default 0 0 0)")
    p.add_argument("--out", required=True, help="the URDF file to write")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tddob.cli import emit_json, robot_from_args
    from tddob.errors import ConfigError
    from tddob.io import write_text
    from tddob.model import catalog, urdf_edit

    robot = robot_from_args(args)
    src = catalog.entry(args.robot).path() if args.robot in catalog.CATALOG else args.robot
    if args.payload is not None:
        if not args.link:
            raise ConfigError("link: --payload needs --link LINK (the link that carries it)")
        xml = urdf_edit.add_payload(src, link=args.link, mass=args.payload, com=args.com)
    else:
        xml = urdf_edit.scale_inertia(src, args.scale)
    from tddob.model.robot import Robot

    edited = Robot.from_urdf(xml, package_dirs=list(robot.package_dirs),
                             locked_joints=list(robot.locked_joints))
    write_text(args.out, xml)
    info = {"out": str(args.out), "total_mass_before": robot.describe()["total_mass"],
            "total_mass_after": edited.describe()["total_mass"]}
    if args.json:
        emit_json(info)
    else:
        print(f"wrote {info['out']}: total mass {info['total_mass_before']:.3f} kg -> "
              f"{info['total_mass_after']:.3f} kg")
    return 0
