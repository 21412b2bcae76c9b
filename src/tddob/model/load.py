"""The one robot loader: a catalog name or a URDF path, package folders, locked joints.

Every surface that takes a robot from a user (the CLI's commands, a sweep case, a
:class:`~tddob.scenario.Scenario`, ``compare``, the benchmark) loads it here, so a name,
a path and a lock mean the same thing everywhere:

* ``spec`` is a catalog name (``tddob robots``) when the catalog has it, else a URDF
  path when it looks like one (a path separator, a ``.urdf`` / ``.xml`` suffix, or an
  existing file), else an unknown name (refused with the closest names first);
* ``package_dirs``: the folders ``package://`` mesh paths resolve against (a catalog
  arm brings its own; these are searched first, then the URDF's ancestors and
  ``ROS_PACKAGE_PATH``);
* ``locked_joints`` are *added* to a catalog arm's own locks (the Panda's fingers stay
  locked when you lock one more joint; :meth:`Robot.from_name` does the same); a name
  the URDF does not have is refused in one line naming it, before anything else is
  checked. A lock is a name (held at neutral) or "name=position";
* ``tip``: a link; every movable joint off the chain from the root to it is locked too
  (Baxter's right arm is ``tip="right_hand_link"``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

from tddob import _validate as val
from tddob.errors import ConfigError, UnknownNameError, closest_first

__all__ = ["load_robot", "looks_like_path", "robot_source"]

_cache: dict[tuple[Any, ...], Any] = {}


def looks_like_path(spec: str) -> bool:
    """True when ``spec`` is read as a URDF path rather than a catalog name."""
    from tddob.model import catalog

    if spec in catalog.CATALOG:
        return False
    return (os.path.sep in spec or "/" in spec or spec.endswith((".urdf", ".xml"))
            or os.path.exists(spec))


def _joint_names(source: Any) -> list[str] | None:
    """The URDF's joint names (None when it cannot be parsed: the loader will say why)."""
    import xml.etree.ElementTree as ET

    from tddob.model.urdf_check import read_urdf

    try:
        root = ET.fromstring(read_urdf(source).xml)
    except Exception:
        return None
    return [j.get("name", "") for j in root.iter("joint")]


def _check_locks(spec: str, source: Any, locks: Sequence[str]) -> None:
    from tddob.model.robot import lock_spec

    locks = lock_spec(list(locks))[0]
    if not locks:
        return
    joints = _joint_names(source)
    if joints is None:
        return
    for name in locks:
        if name not in joints:
            movable = [j for j in joints if j]
            known = (f"joints (closest first): {', '.join(closest_first(name, movable))}"
                     if movable else "it has no <joint> element")
            raise UnknownNameError(f"locked_joints: {spec} has no joint {name!r}; {known}")


def load_robot(spec: Any, *, package_dirs: Sequence[str] | None = None,
               locked_joints: Sequence[str] | None = None, tip: str | None = None,
               cache: bool = False) -> Any:
    """A :class:`~tddob.model.robot.Robot` from a catalog name or a URDF path.

    Args:
        spec: a catalog name or a URDF file path.
        package_dirs: extra folders ``package://`` resolves against.
        locked_joints: joints locked at their neutral value ("name=position": there),
            added to a catalog arm's own locks.
        tip: a link; every movable joint not on the chain from the root to it is locked
            (at neutral, or at its position in ``locked_joints``).
        cache: reuse a Robot loaded earlier in this process with the same arguments
            (sweeps load one arm for many cases; a Robot is never modified in place).

    Raises:
        UnknownNameError: an unknown catalog name, locked joint or tip link (closest names
            first).
        URDFError: a URDF that cannot be loaded (a subclass names the element).
        ConfigError: malformed arguments.
    """
    from tddob.model import catalog
    from tddob.model.robot import Robot, lock_spec

    if not isinstance(spec, str) or not spec:
        raise ConfigError(f"robot: expected a catalog name or a URDF path, got {spec!r}")
    dirs = val.names("package_dirs", package_dirs)
    locks = val.names("locked_joints", locked_joints)
    if tip is not None and (not isinstance(tip, str) or not tip):
        raise ConfigError(f"tip: expected a link name, got {tip!r}"[:200])
    key = (spec, dirs, locks, tip)
    if cache and key in _cache:
        return _cache[key]
    if spec in catalog.CATALOG:
        e = catalog.entry(spec)
        _check_locks(spec, e.path(), locks)
        names = lock_spec(locks)[0]
        all_locks = tuple(j for j in e.locked_joints if j not in names) + locks
        robot = Robot.from_urdf(e.path(), package_dirs=[*e.package_dirs(), *dirs],
                                locked_joints=all_locks, tip=tip, name=e.name)
    elif looks_like_path(spec):
        if os.path.exists(spec):
            _check_locks(spec, spec, locks)
        robot = Robot.from_urdf(spec, package_dirs=list(dirs) if dirs else None,
                                locked_joints=locks, tip=tip)
    else:
        robot = Robot.from_name(spec)  # raises UnknownNameError with the closest names
    if cache:
        _cache[key] = robot
    return robot


def robot_source(robot: Any) -> dict[str, Any]:
    """What :func:`load_robot` needs to load ``robot`` again: ``{"robot": its catalog name,
    or its URDF file path (absolute), or None for a URDF given as text, "package_dirs",
    "locked_joints"}`` (a Result's ``metadata["robot_source"]``: ``tddob viz`` reads it)."""
    from tddob.model import catalog

    path = getattr(getattr(robot, "source", None), "path", None)
    spec: str | None
    if robot.name in catalog.CATALOG and (path is None or str(path) == str(
            catalog.entry(robot.name).path())):
        spec = robot.name
    else:
        spec = None if path is None else str(os.path.abspath(path))
    own_locks: tuple[str, ...] = ()
    own_dirs: list[str] = []
    if spec in catalog.CATALOG:
        e = catalog.entry(spec)
        own_locks, own_dirs = tuple(e.locked_joints), [str(d) for d in e.package_dirs()]
    at = getattr(robot, "lock_positions", {})
    return {"robot": spec,
            "package_dirs": [str(d) for d in robot.package_dirs if str(d) not in own_dirs],
            "locked_joints": [j if j not in at else f"{j}={at[j]!r}"
                              for j in robot.locked_joints if j not in own_locks or j in at]}
