"""Robot names: the project's own URDFs and the ones the example-robot-data wheel ships.

example-robot-data has no Python loader; its URDFs live under
``share/example-robot-data/robots`` inside the installed distribution, which is found
through the distribution's file list (``importlib.metadata``), never a fixed path.
"""

from __future__ import annotations

import functools
import importlib.metadata as md
from dataclasses import dataclass, field
from pathlib import Path

from tddob.errors import DependencyMissingError, UnknownNameError, closest_first

__all__ = ["CatalogEntry", "CATALOG", "robot_names", "entry", "project_robots_dir",
           "erd_robots_dir", "erd_package_dir"]


@dataclass(frozen=True)
class CatalogEntry:
    """One named robot.

    Attributes:
        name: the catalog name.
        origin: ``"project"`` (tddob's ``robots/``) or ``"example-robot-data"``.
        relpath: the URDF path relative to the origin's robots folder.
        locked_joints: joints locked (at their neutral value) by default, e.g. fingers.
        description: one line for ``tddob robots``.
    """

    name: str
    origin: str
    relpath: str
    locked_joints: tuple[str, ...] = field(default=())
    description: str = ""

    def path(self) -> Path:
        base = project_robots_dir() if self.origin == "project" else erd_robots_dir()
        return base / self.relpath

    def package_dirs(self) -> list[str]:
        return [str(project_robots_dir())] if self.origin == "project" else [str(erd_package_dir())]


_ERD = "example-robot-data"
CATALOG: dict[str, CatalogEntry] = {e.name: e for e in [
    CatalogEntry("two_link", "project", "two_link.urdf", (),
                 "the paper's arm: point masses 5 kg, links 0.4 m, vertical plane"),
    CatalogEntry("desktop_two_link", "project", "desktop_two_link.urdf", (),
                 "geared desktop arm, the paper's Section VI (horizontal, M ≈ diag(0.3, 0.5))"),
    CatalogEntry("panda", _ERD, "panda_description/urdf/panda.urdf",
                 ("panda_finger_joint1", "panda_finger_joint2"),
                 "Franka Emika Panda, fingers locked"),
    CatalogEntry("ur3", _ERD, "ur_description/urdf/ur3_robot.urdf", (), "Universal Robots UR3"),
    CatalogEntry("ur5", _ERD, "ur_description/urdf/ur5_robot.urdf", (), "Universal Robots UR5"),
    CatalogEntry("ur10", _ERD, "ur_description/urdf/ur10_robot.urdf", (), "Universal Robots UR10"),
    CatalogEntry("kinova", _ERD, "kinova_description/robots/kinova.urdf", (),
                 "Kinova Jaco2 j2s6s200 (3 continuous joints: nq = 9, nv = 6)"),
    CatalogEntry("z1", _ERD, "z1_description/urdf/z1.urdf", ("jointGripper",),
                 "Unitree Z1, gripper locked"),
    CatalogEntry("xarm7", _ERD, "xarm_description/urdf/xarm7.urdf", (), "UFACTORY xArm 7"),
    CatalogEntry("so101", _ERD, "so_arm_description/urdf/so101.urdf", ("gripper",),
                 "SO-101 arm, gripper locked"),
    CatalogEntry("talos_left_arm", _ERD, "talos_data/robots/talos_left_arm.urdf",
                 ("gripper_left_joint",), "TALOS left arm, gripper locked"),
    CatalogEntry("finger_edu", _ERD, "finger_edu_description/robots/finger_edu.urdf", (),
                 "TriFinger-edu single finger"),
    CatalogEntry("double_pendulum", _ERD, "double_pendulum_description/urdf/double_pendulum.urdf",
                 (), "double pendulum"),
    CatalogEntry("double_pendulum_continuous", _ERD,
                 "double_pendulum_description/urdf/double_pendulum_continuous.urdf", (),
                 "double pendulum with continuous joints (nq = 4, nv = 2)"),
    CatalogEntry("asr_twodof", _ERD, "asr_twodof_description/urdf/TwoDofs.urdf", (),
                 "planar two-DOF arm"),
]}


def robot_names() -> list[str]:
    """The catalog's names, in catalog order."""
    return list(CATALOG)


def entry(name: str) -> CatalogEntry:
    """The catalog entry of ``name``; an unknown name lists the names, closest first."""
    try:
        return CATALOG[name]
    except KeyError:
        names = closest_first(str(name), CATALOG)
        raise UnknownNameError(
            f"robot: unknown name {name!r}; known names (closest first): {', '.join(names)}"
        ) from None


def project_robots_dir() -> Path:
    """tddob's own robots folder (inside a wheel, or the source tree's ``robots/``)."""
    package = Path(__file__).resolve().parents[1]  # src/tddob (or the installed tddob)
    packaged = package / "_robots"
    if packaged.is_dir():
        return packaged
    return package.parents[1] / "robots"


@functools.lru_cache(maxsize=1)
def erd_robots_dir() -> Path:
    """``share/example-robot-data/robots`` of the installed example-robot-data wheel."""
    try:
        dist = md.distribution("example-robot-data")
    except md.PackageNotFoundError:
        raise DependencyMissingError(
            "example-robot-data is not installed (pip install example-robot-data)") from None
    marker = "share/example-robot-data/robots/"
    for f in dist.files or ():
        posix = f.as_posix()
        i = posix.find(marker)
        if i >= 0:
            return Path(str(dist.locate_file(posix[: i + len(marker) - 1])))
    raise DependencyMissingError(
        "example-robot-data is installed but ships no share/example-robot-data/robots folder")


def erd_package_dir() -> Path:
    """The folder that ``package://example-robot-data/...`` resolves against (``share/``)."""
    return erd_robots_dir().parents[1]
