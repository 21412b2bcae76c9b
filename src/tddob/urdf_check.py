"""Validation of a robot description before Pinocchio sees it.

Pinocchio's URDF parser accepts much that it should not (negative masses, a tree with
a massless movable subtree, ...) and reports the rest as a bare ``ValueError``. This
module reads the text itself (no DTD, no entities: a URDF needs neither, and refusing
them closes the external-entity hole), parses it with yourdfpy, and checks the
kinematic tree and the inertials. Each problem raises its own subclass of
:class:`~tddob.errors.URDFError` whose message names the file and the element.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tddob.errors import (
    FloatingBaseError,
    InertialError,
    MimicJointError,
    NoMovableJointError,
    URDFNotFoundError,
    URDFParseError,
    URDFStructureError,
)

__all__ = ["UrdfSource", "read_urdf", "check_urdf", "MAX_URDF_BYTES", "MOVABLE_TYPES"]

#: a larger file is refused before it is parsed (the largest arm URDFs are ~100 kB)
MAX_URDF_BYTES = 20 * 1024 * 1024
MOVABLE_TYPES = ("revolute", "continuous", "prismatic")
_DTD = re.compile(rb"<!\s*(DOCTYPE|ENTITY)", re.IGNORECASE)


@dataclass(frozen=True)
class UrdfSource:
    """The text of a URDF and where it came from.

    Attributes:
        xml: the URDF text.
        path: the file it was read from, or None when given as a string.
        label: how messages name it (the file name, or ``<string>``).
    """

    xml: str
    path: Path | None
    label: str


def read_urdf(path_or_xml: str | Path) -> UrdfSource:
    """Read a URDF from a path or from its XML text (a string that starts with ``<``)."""
    if isinstance(path_or_xml, str) and path_or_xml.lstrip().startswith("<"):
        raw = path_or_xml.encode("utf-8")
        path, label = None, "<string>"
    else:
        path = Path(path_or_xml)
        label = str(path)
        if not path.is_file():
            raise URDFNotFoundError(f"{label}: no such URDF file")
        size = path.stat().st_size
        if size > MAX_URDF_BYTES:
            raise URDFParseError(f"{label}: file is {size} bytes, over the {MAX_URDF_BYTES} limit")
        raw = path.read_bytes()
    if len(raw) > MAX_URDF_BYTES:
        raise URDFParseError(f"{label}: text is {len(raw)} bytes, over the {MAX_URDF_BYTES} limit")
    if _DTD.search(raw):
        raise URDFParseError(f"{label}: DOCTYPE/ENTITY declarations are refused (a URDF needs none)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise URDFParseError(f"{label}: not UTF-8 text ({e.reason} at byte {e.start})") from None
    return UrdfSource(xml=text, path=path, label=label)


def _parse(source: UrdfSource):  # -> yourdfpy.Robot
    import lxml.etree as etree  # yourdfpy's own parser
    import yourdfpy

    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False,
                             huge_tree=False, remove_comments=True)
    try:
        root = etree.fromstring(source.xml.encode("utf-8"), parser=parser)
    except etree.XMLSyntaxError as e:
        raise URDFParseError(f"{source.label}: malformed XML ({e})") from None
    if root.tag != "robot":
        raise URDFParseError(f"{source.label}: root element must be <robot>, got <{root.tag}>")
    try:
        return yourdfpy.URDF._parse_robot(xml_element=root)
    except Exception as e:  # yourdfpy raises a mix of ValueError/TypeError/AttributeError
        raise URDFParseError(f"{source.label}: not a valid URDF ({type(e).__name__}: {e})") from None


def check_urdf(source: UrdfSource, locked: tuple[str, ...] | list[str] = ()) -> None:
    """Check the tree and the inertials; raise the matching URDFError subclass.

    Args:
        locked: joints that will be locked; a mimic tag on one of them (or on a fixed
            joint, where it means nothing) is accepted.
    """
    robot = _parse(source)
    where = source.label
    links = [link.name for link in robot.links]
    if not links:
        raise URDFStructureError(f"{where}: no <link> element")
    dup = sorted({n for n in links if links.count(n) > 1})
    if dup:
        raise URDFStructureError(f"{where}: duplicate link name(s) {dup}")
    jnames = [j.name for j in robot.joints]
    dupj = sorted({n for n in jnames if jnames.count(n) > 1})
    if dupj:
        raise URDFStructureError(f"{where}: duplicate joint name(s) {dupj}")
    link_set = set(links)
    parent_of: dict[str, str] = {}
    for j in robot.joints:
        if j.type not in MOVABLE_TYPES + ("fixed", "floating", "planar"):
            raise URDFStructureError(f"{where}: joint '{j.name}' has unknown type '{j.type}'")
        for role, name in (("parent", j.parent), ("child", j.child)):
            if name not in link_set:
                raise URDFStructureError(
                    f"{where}: joint '{j.name}' names {role} link '{name}', which does not exist")
        if j.child in parent_of:
            raise URDFStructureError(
                f"{where}: link '{j.child}' is the child of two joints (a kinematic loop)")
        parent_of[j.child] = j.parent
        if j.type in ("floating", "planar"):
            raise FloatingBaseError(
                f"{where}: joint '{j.name}' is {j.type}; tddob handles fixed-base arms only")
        if j.mimic is not None and j.type in MOVABLE_TYPES and j.name not in locked:
            raise MimicJointError(
                f"{where}: joint '{j.name}' mimics '{j.mimic.joint}'; mimic joints are not "
                "supported (lock it or remove the mimic tag)")
        if j.type in MOVABLE_TYPES:
            axis = np.asarray(j.axis if j.axis is not None else [1.0, 0.0, 0.0], dtype=float)
            if not np.all(np.isfinite(axis)) or np.linalg.norm(axis) < 1e-9:
                raise URDFStructureError(f"{where}: joint '{j.name}' has axis {axis.tolist()}")
            if j.limit is not None and j.type != "continuous":
                lo, hi = j.limit.lower, j.limit.upper
                if lo is not None and hi is not None and (
                        not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi):
                    raise URDFStructureError(
                        f"{where}: joint '{j.name}' has limits lower={lo}, upper={hi}")
    roots = [n for n in links if n not in parent_of]
    if len(roots) != 1:
        raise URDFStructureError(
            f"{where}: expected one root link, got {len(roots)} ({roots[:5]}): "
            "the links do not form one tree")
    # every link reaches the root (no cycle among the parent pointers)
    for name in links:
        seen = set()
        node = name
        while node in parent_of:
            if node in seen:
                raise URDFStructureError(f"{where}: link '{name}' lies on a kinematic cycle")
            seen.add(node)
            node = parent_of[node]
    if not any(j.type in MOVABLE_TYPES for j in robot.joints):
        raise NoMovableJointError(f"{where}: no revolute, continuous or prismatic joint")
    for link in robot.links:
        inertial = link.inertial
        if inertial is None:
            continue
        mass = inertial.mass
        if mass is None or not math.isfinite(mass) or mass < 0:
            raise InertialError(f"{where}: link '{link.name}' has mass {mass}")
        inertia = np.asarray(inertial.inertia if inertial.inertia is not None
                             else np.zeros((3, 3)), dtype=float)
        if not np.all(np.isfinite(inertia)):
            raise InertialError(f"{where}: link '{link.name}' has a non-finite inertia")
        eig = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
        tol = 1e-12 * max(1.0, float(np.max(np.abs(eig))))
        if eig[0] < -tol:
            raise InertialError(
                f"{where}: link '{link.name}' inertia is not positive semi-definite "
                f"(eigenvalues {np.round(eig, 9).tolist()})")
        # a physical rigid body's principal moments satisfy the triangle inequality
        if eig[0] + eig[1] < eig[2] - 1e-9 * max(1.0, eig[2]):
            raise InertialError(
                f"{where}: link '{link.name}' inertia violates the triangle inequality "
                f"(principal moments {np.round(eig, 9).tolist()})")
        if inertial.origin is not None and not np.all(np.isfinite(inertial.origin)):
            raise InertialError(f"{where}: link '{link.name}' has a non-finite inertial origin")
