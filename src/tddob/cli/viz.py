"""``tddob viz``: write a self-contained meshcat page of a Result's playback or of a robot.

    tddob viz RESULT.npz --out anim.html [--robot NAME] [--fps 30] [--json]
    tddob viz ROBOT --out robot.html [--json]          (a catalog name or a .urdf file)

The page opens from disk in any browser and makes no network request. An existing --out
file is refused (exit 2) unless --force is given.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from tddob.errors import ConfigError, TddobError


def register(sub: Any) -> None:
    p = sub.add_parser("viz", help="write a meshcat HTML page (Result playback or robot pose)",
                       description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("target", help="a saved Result (.npz) or a robot (catalog name or .urdf)")
    p.add_argument("--out", required=True,
                   help="the HTML file to write (an existing file is refused unless --force)")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    p.add_argument("--robot", default=None,
                   help="the robot of a Result: a catalog name or a URDF path (default: the "
                        "one its metadata names)")
    from tddob.cli import add_robot_arguments

    add_robot_arguments(p, positional=False)
    p.add_argument("--fps", type=float, default=30.0, help="animation frames per second (30)")
    p.add_argument("--json", action="store_true", help="print what was written as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tddob import viz
    from tddob.cli import emit_json

    out = Path(args.out)
    if (out.exists() or out.is_symlink()) and not args.force:
        raise ConfigError(f"--out: {str(out)!r} exists; pass --force to overwrite it")
    if out.is_dir():
        raise ConfigError(f"--out: {str(out)!r} is a folder; expected an HTML file path")
    target = Path(args.target)
    if target.suffix != ".npz" and _not_a_urdf(target):
        raise ConfigError(f"target: {str(target)!r} is neither a Result (.npz) nor a URDF "
                          "(.urdf, or a file with a <robot> element) nor a catalog name")
    try:
        if target.suffix == ".npz":
            if not target.is_file():
                raise ConfigError(f"target: no such Result file {str(target)!r}")
            result = _load_result(target)
            robot = _result_robot(args, _metadata(result))
            pb = viz.animate(robot, result, fps=args.fps)
            kind = "animation"
        else:
            from tddob.cli import robot_from_args

            robot = robot_from_args(args, args.target)
            pb = viz.pose(robot)
            kind = "pose"
    except TddobError as e:  # a mesh the URDF's packages lack: name --package-dir
        from tddob.cli import loader_flags

        raise loader_flags(e) from e
    path = pb.save_html(args.out)
    info = {"kind": kind, "out": str(path), "bytes": path.stat().st_size, **pb.summary()}
    if args.json:
        emit_json(info)
    else:
        print(f"wrote {path} ({info['bytes'] / 1e6:.1f} MB): {kind} of {pb.robot_name}, "
              f"{pb.n_frames} frame(s), {info['n_triangles']} triangles")
    return 0


def _not_a_urdf(target: Path) -> bool:
    """True for an existing file that is no URDF: not .urdf/.xml and no ``<robot`` in its
    first 64 kB (an HTML page, a CSV, ...)."""
    from tddob.model import catalog

    if str(target) in catalog.CATALOG or target.suffix.lower() in (".urdf", ".xml"):
        return False
    try:
        if not target.is_file():
            return False
        with open(target, "rb") as f:
            head = f.read(64 * 1024)
    except OSError:
        return False
    return b"<robot" not in head


def _result_robot(args: argparse.Namespace, meta: dict[str, Any]) -> Any:
    """The Result's robot: ``--robot``, else its scenario's (name or URDF path, package
    folders, locks), else its catalog name; a robot it cannot find asks for --robot."""
    from tddob.cli import robot_from_args
    from tddob.errors import UnknownNameError
    from tddob.model import catalog
    from tddob.model.load import load_robot

    if args.robot:
        return robot_from_args(args, args.robot)
    scenario = meta.get("scenario")
    if not isinstance(scenario, dict):  # a run from simulate(): where its robot came from
        scenario = meta.get("robot_source")
    if isinstance(scenario, dict) and isinstance(scenario.get("robot"), str):
        try:
            return load_robot(scenario["robot"],
                              package_dirs=[*scenario.get("package_dirs", []),
                                            *(args.package_dir or [])],
                              locked_joints=[*scenario.get("locked_joints", []),
                                             *(args.lock or [])])
        except (UnknownNameError, FileNotFoundError) as e:
            raise ConfigError(f"--robot: the Result's robot {scenario['robot']!r} cannot be "
                              f"loaded here ({e}); pass --robot NAME|PATH") from e
    name = meta.get("robot")
    if not name:
        raise ConfigError("--robot: the Result names no robot; pass --robot NAME|PATH")
    if str(name) not in catalog.CATALOG:
        raise ConfigError(f"--robot: the Result's robot {name!r} is not a catalog name (a "
                          "Result made from a URDF path); pass --robot PATH/TO/ROBOT.urdf")
    return robot_from_args(args, str(name))


def _load_result(path: Path) -> Any:
    """A Result via ``tddob.result.Result.load``; else the ``t``/``q`` arrays of a plain npz."""
    import numpy as np

    first: ConfigError | None = None
    try:
        from tddob.result import Result
    except ImportError:
        pass
    else:
        try:
            return Result.load(path)
        except ConfigError as e:  # not a saved Result: try a plain npz of t and q
            first = e
    from tddob import _input as inp
    from tddob.result import MAX_METADATA_DEPTH, archive_errors, open_npz

    try:
        with open_npz(path, "result (.npz)") as z:  # the bounds hold for plain archives too
            is_result = hasattr(z, "files") and "__metadata_json__" in z.files
            if is_result and first is not None:  # a Result that Result.load refused
                raise first
            if not hasattr(z, "files") or "t" not in z.files or "q" not in z.files:
                if first is not None:
                    raise first
                raise ConfigError(f"target: {path} holds no 't' and 'q' arrays")
            meta: dict[str, Any] = {}
            if "metadata" in z.files:
                try:
                    meta = inp.json_loads(str(z["metadata"]), "metadata",
                                          max_depth=MAX_METADATA_DEPTH)
                except ConfigError:
                    meta = {}
                meta = meta if isinstance(meta, dict) else {}
            return _NpzResult(np.asarray(z["t"]), np.asarray(z["q"]), meta)
    except archive_errors() as e:
        if isinstance(e, ConfigError):
            raise
        if first is not None:
            raise first from e
        raise ConfigError(f"target: {path} is not a readable .npz ({type(e).__name__})") from e


class _NpzResult:
    def __init__(self, t: Any, q: Any, metadata: dict[str, Any]) -> None:
        self.t, self.q, self.metadata = t, q, metadata


def _metadata(result: Any) -> dict[str, Any]:
    meta = getattr(result, "metadata", None)
    return meta if isinstance(meta, dict) else {}
