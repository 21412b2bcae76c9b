"""Validation of a robot description before (and right after) Pinocchio sees it.

Pinocchio's URDF parser (urdfdom) accepts much that it should not, and silently: an
unparsable ``<mass value="5 ">`` drops the whole ``<inertial>`` (the link becomes
massless), a negative mass gives a garbage M(q), a zero axis gives NaNs, a mimic whose
primary lies below it fails deep in the parser, a floating root gives a 7-DOF free
flyer. The rest it reports as a bare ``ValueError``. This module therefore

1. reads the bytes itself (size-capped, regular files only, UTF-8 only, no DOCTYPE or
   ENTITY declarations: a URDF needs neither, and refusing them closes the
   external-entity and billion-laughs holes),
2. parses them with lxml with entity resolution, DTD loading and network access off,
3. walks the elements with the same grammar urdfdom uses (strict C-style numbers, the
   same required attributes), checks the kinematic tree in O(n), the inertials, the
   joint axes and limits, and the mesh/texture paths (as strings: no file is opened),
4. after Pinocchio has built its model, :func:`check_model` compares it with what was
   checked (same movable joints, same total mass, everything finite), which catches
   any remaining disagreement between the two parsers.

Each problem raises its own subclass of :class:`~tddob.errors.URDFError`; the message is
one line and names the file and the element.

Mesh references are resolved by :func:`resolve_mesh_path`, which the drawing code
reuses: it refuses any path that leaves the URDF's folder and the package dirs.
"""

from __future__ import annotations

import math
import os
import posixpath
import re
import sys
import tempfile
import threading
import warnings
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tddob._input import PATH_CHARS, decode_utf8, label_of, read_bytes
from tddob.errors import (
    ConfigError,
    FloatingBaseError,
    InertialError,
    MeshNotFoundError,
    MeshPathError,
    MimicJointError,
    NoMovableJointError,
    SingularMassMatrixError,
    URDFNotFoundError,
    URDFParseError,
    URDFStructureError,
)

__all__ = [
    "UrdfSource",
    "UrdfSummary",
    "read_urdf",
    "check_urdf",
    "check_model",
    "resolve_mesh_path",
    "resolve_meshes",
    "mesh_roots",
    "MAX_URDF_BYTES",
    "MAX_LINKS",
    "MAX_DOF",
    "MAX_DEPTH",
    "MAX_MASS",
    "pinocchio_call",
    "console_summary",
    "ParserFailure",
    "MOVABLE_TYPES",
    "JOINT_TYPES",
    "UnphysicalInertiaWarning",
    "PATH_CHARS",
    "tip_locks",
    "package_search_dirs",
]


class UnphysicalInertiaWarning(UserWarning):
    """A link fixed to the root has a non-physical inertia (e.g. a dummy ``1e-6`` tensor):
    it never enters M(q), so it is only warned of."""

#: a larger file is refused before it is read (the largest URDF example-robot-data
#: ships is ~210 kB)
MAX_URDF_BYTES = 10 * 1024 * 1024
#: more links (or joints) than this are refused before any tree walk
MAX_LINKS = 5000
#: more movable joints than this are refused (M(q) is nv x nv)
MAX_DOF = 200
#: a kinematic chain deeper than this (links from the root) is refused. Pinocchio's URDF
#: parser recurses once per level: measured in child processes (tests/test_urdf_limits.py
#: re-measures it), ``pin.buildModelFromXML`` of a fixed-joint chain dies with SIGSEGV
#: from 3773 links deep on an 8 MiB stack (about 2.2 KiB of stack per level) and from
#: under 1500 on a 2 MiB one. The parse runs on a thread with :data:`PARSE_STACK_BYTES`
#: of stack (about 29000 levels), so the limit has a margin of 29x there and of 3.7x
#: even on an 8 MiB main-thread stack.
MAX_DEPTH = 1000
#: a mass [kg] (or an inertia entry [kg m^2]) above this is refused: M(q) of such a body
#: overflows or is numerically singular next to a normal link
MAX_MASS = 1e9
#: the stack of the thread Pinocchio's parsers run on (see :func:`pinocchio_call`)
PARSE_STACK_BYTES = 64 * 1024 * 1024
MOVABLE_TYPES = ("revolute", "continuous", "prismatic")
JOINT_TYPES = MOVABLE_TYPES + ("fixed", "floating", "planar")

_DTD = re.compile(r"<!\s*(DOCTYPE|ENTITY)", re.IGNORECASE)
_XML_DECL_ENCODING = re.compile(r"^\s*<\?xml\s[^>]*?\bencoding\s*=\s*[\"']([^\"']*)[\"']")
_OK_ENCODINGS = {"utf-8", "utf8", "ascii", "us-ascii"}
#: the numbers urdfdom's strToDouble reads completely (C locale, no nan/inf/hex/_)
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
#: what separates the numbers of a vector for urdfdom: the space only (str.split()
#: would also split at a tab written as &#9; or a no-break space; urdfdom does not)
_XML_WS = re.compile(r" +")
#: a start tag, and an attribute value in it holding a raw tab/CR/LF: lxml normalises
#: those to spaces (XML 1.0, 3.3.3), urdfdom's TinyXML keeps them and then fails on them
_TAG = re.compile(r"<[A-Za-z_][^<>]*>")
_RAW_WS_ATTR = re.compile(  # the lookbehind keeps it linear on a 100k-character name
    r"""(?<![-\w:.])([A-Za-z_:][-\w:.]*)\s*=\s*(?:"[^"]*[\t\r\n][^"]*"|'[^']*[\t\r\n][^']*')""")
_COMMENT = re.compile(r"<!--.*?-->", re.DOTALL)


@dataclass(frozen=True)
class UrdfSource:
    """The text of a URDF and where it came from.

    Attributes:
        xml: the URDF text.
        path: the file it was read from, or None when given as text.
        label: how messages name it (the file path, or ``<string>``).
    """

    xml: str
    path: Path | None
    label: str


@dataclass(frozen=True)
class UrdfSummary:
    """What :func:`check_urdf` found (used by :func:`check_model` to cross-check).

    Attributes:
        name: the ``<robot name>``.
        links: link names, in file order.
        movable_joints: names of the revolute/continuous/prismatic joints, file order.
        total_mass: sum of the links' masses [kg].
        meshes: the mesh and texture filenames, as written.
        mimics: follower -> primary of every free mimic joint.
        locked: the movable joints to lock (the ones asked for, and the followers of
            a locked primary).
        parents: child link -> (its parent joint, that joint's parent link).
    """

    name: str
    links: tuple[str, ...]
    movable_joints: tuple[str, ...]
    total_mass: float
    meshes: tuple[str, ...]
    mimics: dict[str, str] = field(default_factory=dict)
    locked: tuple[str, ...] = ()
    parents: dict[str, tuple[str, str]] = field(default_factory=dict)


# --------------------------------------------------------------------------- helpers
def _short(text: Any, n: int = 60) -> str:
    """A bounded one-line repr of untrusted text for messages."""
    s = str(text)
    s = s if len(s) <= n else s[: n - 3] + "..."
    return repr(s)


def read_urdf(path_or_xml: str | bytes | os.PathLike[str]) -> UrdfSource:
    """Read a URDF from a path, or take it as text (a string or bytes starting with ``<``).

    Only a regular file is read (never a FIFO or a device), at most
    :data:`MAX_URDF_BYTES` of it, and it must be UTF-8 without DOCTYPE/ENTITY
    declarations.

    Raises:
        URDFNotFoundError: no such file, or not a regular readable file.
        URDFParseError: too large, empty, not UTF-8, a DTD, or another encoding declared.
        ConfigError: ``path_or_xml`` is neither a path nor text.
    """
    if isinstance(path_or_xml, bytes):
        if not path_or_xml.lstrip().startswith(b"<"):
            raise ConfigError("path_or_xml: bytes must hold URDF text starting with '<'")
        raw, path, label = path_or_xml, None, "<string>"
    elif isinstance(path_or_xml, str) and path_or_xml.lstrip().startswith("<"):
        raw, path, label = path_or_xml.encode("utf-8", "surrogatepass"), None, "<string>"
    elif isinstance(path_or_xml, (str, os.PathLike)):
        path = Path(path_or_xml)
        label = label_of(path)
        raw = _read_file(path, label)
    else:
        raise ConfigError(f"path_or_xml: expected a URDF path or its XML text, got "
                          f"{type(path_or_xml).__name__}")
    return _decode(raw, path, label)


def _read_file(path: Path, label: str) -> bytes:
    """The one bounded reader of every input file (:mod:`tddob._input`), with URDF errors."""
    return read_bytes(path, what="URDF", max_bytes=MAX_URDF_BYTES, label=label,
                      missing=URDFNotFoundError, invalid=URDFParseError)


def _decode(raw: bytes, path: Path | None, label: str) -> UrdfSource:
    if len(raw) > MAX_URDF_BYTES:
        raise URDFParseError(f"{label}: text is {len(raw)} bytes, over the {MAX_URDF_BYTES} limit")
    if not raw.strip():
        raise URDFParseError(f"{label}: empty file")
    text = decode_utf8(raw, label, what="URDF", error=URDFParseError)
    if _DTD.search(text):
        raise URDFParseError(
            f"{label}: <!DOCTYPE>/<!ENTITY> declarations are refused (a URDF needs none)")
    m = _XML_DECL_ENCODING.match(text)
    if m and m.group(1).strip().lower() not in _OK_ENCODINGS:
        raise URDFParseError(
            f"{label}: <?xml encoding={_short(m.group(1))}?> is refused: only UTF-8 is read")
    if "\x00" in text:
        raise URDFParseError(f"{label}: NUL character in the text")
    for tag in _TAG.finditer(_COMMENT.sub("", text)):
        bad = _RAW_WS_ATTR.search(tag.group(0))
        if bad:
            raise URDFParseError(
                f"{label}: {_short(tag.group(0).split()[0], 40)[1:-1]}>: attribute "
                f"{_short(bad.group(1), 40)} holds a raw tab or line break (Pinocchio's "
                "parser does not read it as a space; use spaces)")
    return UrdfSource(xml=text, path=path, label=label)


# --------------------------------------------------------------------------- parsing
def _parse_xml(source: UrdfSource) -> Any:  # -> lxml.etree._Element
    try:
        import lxml.etree as etree  # yourdfpy's XML library
    except ImportError:  # pragma: no cover - lxml comes with yourdfpy
        from tddob.errors import DependencyMissingError

        raise DependencyMissingError("lxml is needed to check URDFs (pip install lxml)") from None
    parser = etree.XMLParser(resolve_entities=False, load_dtd=False, dtd_validation=False,
                             no_network=True, huge_tree=False, remove_comments=True,
                             remove_pis=True, collect_ids=False)
    try:
        root = etree.fromstring(source.xml.encode("utf-8", "surrogatepass"), parser=parser)
    except etree.XMLSyntaxError as e:
        raise URDFParseError(f"{source.label}: malformed XML ({_short(e, 120)[1:-1]})") from None
    except (ValueError, TypeError) as e:
        raise URDFParseError(f"{source.label}: not XML ({_short(e, 120)[1:-1]})") from None
    if root is None:
        raise URDFParseError(f"{source.label}: no XML element")
    if root.tag != "robot":
        raise URDFParseError(
            f"{source.label}: root element must be <robot>, got <{_short(root.tag)[1:-1]}>")
    return root


class _Ctx:
    """Message prefix (file and element) for one check."""

    def __init__(self, label: str) -> None:
        self.label = label

    def at(self, where: str, what: str) -> str:
        return f"{self.label}: {where}: {what}"


def _attr(el: Any, name: str) -> str | None:
    v = el.get(name)
    return None if v is None else str(v)


def _number(ctx: _Ctx, where: str, attr: str, text: str | None, err: type[Exception],
            default: float | None = None) -> float:
    if text is None:
        if default is None:
            raise err(ctx.at(where, f"attribute '{attr}' is missing"))
        return default
    if not _NUMBER.fullmatch(text):
        try:
            value = float(text)
        except ValueError:
            raise err(ctx.at(where, f"{attr}={_short(text)} is not a number")) from None
        if math.isfinite(value):  # e.g. ' 5 ' or '1_0': Python reads it, urdfdom does not
            raise err(ctx.at(where, f"{attr}={_short(text)} is not a plain decimal number"))
        raise err(ctx.at(where, f"{attr}={_short(text)} is not finite"))
    value = float(text)
    if not math.isfinite(value):
        raise err(ctx.at(where, f"{attr}={_short(text)} is not finite"))
    return value


def _vector(ctx: _Ctx, where: str, attr: str, text: str | None, err: type[Exception],
            default: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=float)
    parts = [p for p in _XML_WS.split(text) if p]
    if len(parts) != 3:
        raise err(ctx.at(where, f"{attr}={_short(text)} needs 3 numbers, got {len(parts)}"))
    for p in parts:
        if not _NUMBER.fullmatch(p):
            try:
                ok = not math.isfinite(float(p))
            except ValueError:
                ok = False
            why = "is not finite" if ok else "is not a vector of numbers"
            raise err(ctx.at(where, f"{attr}={_short(text)} {why}"))
    value = np.array([float(p) for p in parts])
    if not np.all(np.isfinite(value)):
        raise err(ctx.at(where, f"{attr}={_short(text)} is not finite"))
    return value


@dataclass
class _Link:
    name: str
    mass: float
    inertia: np.ndarray | None  # (3, 3) about the COM


@dataclass
class _Joint:
    name: str
    type: str
    parent: str
    child: str
    mimic: str | None
    locked: bool


def _parse_inertial(ctx: _Ctx, lname: str, el: Any) -> tuple[float, np.ndarray, str | None]:
    """(mass, inertia about the COM, the message of a non-physical inertia or None).

    A malformed or implausible inertial raises at once; a rotational inertia that is
    not PSD or violates the triangle inequality is returned as a message, because it is
    an error only on a link that moves (a fixed root's dummy inertia is only warned of).
    """
    where = f"link {_short(lname)} <inertial>"
    origin = el.find("origin")
    if origin is not None:
        _vector(ctx, where + " <origin>", "xyz", _attr(origin, "xyz"), InertialError)
        _vector(ctx, where + " <origin>", "rpy", _attr(origin, "rpy"), InertialError)
    mass_el = el.find("mass")
    if mass_el is None:
        raise InertialError(ctx.at(where, "no <mass> element"))
    mass = _number(ctx, where + " <mass>", "value", _attr(mass_el, "value"), InertialError)
    if mass < 0:
        raise InertialError(ctx.at(where + " <mass>", f"mass {mass!r} is negative"))
    if mass > MAX_MASS:
        raise InertialError(ctx.at(where + " <mass>", f"mass {mass!r} is over the {MAX_MASS:g} "
                                   "kg plausibility limit (M(q) would overflow or be singular)"))
    iel = el.find("inertia")
    if iel is None:
        raise InertialError(ctx.at(where, "no <inertia> element"))
    names = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    v = {n: _number(ctx, where + " <inertia>", n, _attr(iel, n), InertialError) for n in names}
    big = [n for n in names if abs(v[n]) > MAX_MASS]
    if big:
        raise InertialError(ctx.at(where + " <inertia>", f"{big[0]}={v[big[0]]!r} is over the "
                                   f"{MAX_MASS:g} kg m^2 plausibility limit"))
    inertia = np.array([[v["ixx"], v["ixy"], v["ixz"]],
                        [v["ixy"], v["iyy"], v["iyz"]],
                        [v["ixz"], v["iyz"], v["izz"]]])
    eig = np.linalg.eigvalsh(inertia)
    scale = max(float(np.max(np.abs(eig))), 1e-300)
    if eig[0] < -1e-12 * max(1.0, scale):
        return mass, inertia, ctx.at(
            where + " <inertia>", "not positive semi-definite (eigenvalues "
            f"{np.round(eig, 9).tolist()})")
    # the principal moments of a physical rigid body satisfy the triangle inequality
    if eig[0] + eig[1] < eig[2] - 1e-9 * max(1.0, scale):
        return mass, inertia, ctx.at(
            where + " <inertia>", "principal moments violate the triangle inequality "
            f"{np.round(eig, 9).tolist()}")
    return mass, inertia, None


def _parse_joint(ctx: _Ctx, el: Any, locked: set[str]) -> _Joint:
    name = _attr(el, "name")
    if not name:
        raise URDFStructureError(ctx.at("<joint>", "a <joint> has no name"))
    where = f"joint {_short(name)}"
    jtype = _attr(el, "type")
    if jtype is None:
        raise URDFStructureError(ctx.at(where, "no type attribute"))
    if jtype not in JOINT_TYPES:
        raise URDFStructureError(ctx.at(
            where, f"unknown type {_short(jtype)} (expected one of {', '.join(JOINT_TYPES)})"))
    if jtype in ("floating", "planar"):
        raise FloatingBaseError(ctx.at(
            where, f"type '{jtype}': tddob handles fixed-base arms only"))
    ends = {}
    for role in ("parent", "child"):
        e = el.find(role)
        link = None if e is None else _attr(e, "link")
        if not link:
            raise URDFStructureError(ctx.at(where, f"no <{role} link=...>"))
        ends[role] = link
    origin = el.find("origin")
    if origin is not None:
        _vector(ctx, where + " <origin>", "xyz", _attr(origin, "xyz"), URDFStructureError)
        _vector(ctx, where + " <origin>", "rpy", _attr(origin, "rpy"), URDFStructureError)
    _parse_joint_extras(ctx, where, el)
    mimic_el = el.find("mimic")
    mimic = None if mimic_el is None else (_attr(mimic_el, "joint") or "")
    movable = jtype in MOVABLE_TYPES
    if movable:
        axis_el = el.find("axis")
        axis = _vector(ctx, where + " <axis>", "xyz",
                       None if axis_el is None else _attr(axis_el, "xyz"),
                       URDFStructureError, default=(1.0, 0.0, 0.0))
        with np.errstate(all="ignore"):  # a huge axis overflows its own norm: say so
            norm = float(np.linalg.norm(axis))
        if not math.isfinite(norm):
            raise URDFStructureError(ctx.at(where + " <axis>", f"axis {axis.tolist()} "
                                            "overflows when normalised (write a unit vector)"))
        if norm < 1e-9:
            raise URDFStructureError(ctx.at(where + " <axis>", f"zero axis {axis.tolist()}"))
        lim = el.find("limit")
        if lim is None and jtype != "continuous":
            raise URDFStructureError(ctx.at(where, f"a {jtype} joint needs a <limit>"))
        if lim is not None:
            lw = where + " <limit>"
            for attr in ("effort", "velocity"):
                x = _number(ctx, lw, attr, _attr(lim, attr), URDFStructureError)
                if x < 0:
                    raise URDFStructureError(ctx.at(lw, f"{attr}={x!r} is negative"))
            lo = _number(ctx, lw, "lower", _attr(lim, "lower"), URDFStructureError, 0.0)
            hi = _number(ctx, lw, "upper", _attr(lim, "upper"), URDFStructureError, 0.0)
            if jtype != "continuous" and lo > hi:
                raise URDFStructureError(ctx.at(lw, f"lower={lo!r} > upper={hi!r}"))
    return _Joint(name, jtype, ends["parent"], ends["child"], mimic if movable else None,
                  name in locked)


_GEOMETRY_ATTRS = {  # what urdfdom's parseGeometry requires of each shape
    "box": ("size",), "cylinder": ("radius", "length"), "sphere": ("radius",),
    "mesh": ("filename",),
}


def _parse_material(ctx: _Ctx, where: str, el: Any) -> None:
    color = el.find("color")
    if color is None:
        return
    rgba = _attr(color, "rgba")
    if rgba is None:
        raise URDFStructureError(ctx.at(where + " <color>", "attribute 'rgba' is missing"))
    parts = [p for p in _XML_WS.split(rgba) if p]
    if len(parts) != 4 or not all(_NUMBER.fullmatch(p) for p in parts):
        raise URDFStructureError(ctx.at(where + " <color>",
                                        f"rgba={_short(rgba)} needs 4 plain numbers"))
    if not all(0.0 <= float(p) <= 1.0 for p in parts):
        raise URDFStructureError(ctx.at(where + " <color>",
                                        f"rgba={_short(rgba)}: each value must lie in [0, 1]"))


def _parse_shapes(ctx: _Ctx, lname: str, link_el: Any) -> None:
    """The <visual>/<collision> elements as urdfdom reads them (it drops a bad one, loudly)."""
    for kind in ("visual", "collision"):
        for k, el in enumerate(link_el.findall(kind)):
            where = f"link {_short(lname)} <{kind}> #{k + 1}"
            origin = el.find("origin")
            if origin is not None:
                for a in ("xyz", "rpy"):
                    _vector(ctx, where + " <origin>", a, _attr(origin, a), URDFStructureError)
            geom = el.find("geometry")
            shapes = [] if geom is None else [c for c in geom if isinstance(c.tag, str)]
            if not shapes:
                raise URDFStructureError(ctx.at(where, "no <geometry> shape"))
            shape = shapes[0]
            gw = f"{where} <{_short(shape.tag, 30)[1:-1]}>"
            if shape.tag not in _GEOMETRY_ATTRS:
                raise URDFStructureError(ctx.at(gw, "unknown geometry (expected one of "
                                                f"{', '.join(_GEOMETRY_ATTRS)})"))
            for a in _GEOMETRY_ATTRS[shape.tag]:
                if a == "size":
                    if _attr(shape, a) is None:
                        raise URDFStructureError(ctx.at(gw, "attribute 'size' is missing"))
                    _vector(ctx, gw, a, _attr(shape, a), URDFStructureError)
                elif a != "filename":
                    _number(ctx, gw, a, _attr(shape, a), URDFStructureError)
            if shape.tag == "mesh" and _attr(shape, "scale") is not None:
                _vector(ctx, gw, "scale", _attr(shape, "scale"), URDFStructureError)
            mat = el.find("material") if kind == "visual" else None
            if mat is not None:
                if _attr(mat, "name") is None:
                    raise URDFStructureError(ctx.at(where + " <material>", "no name attribute"))
                _parse_material(ctx, where + " <material>", mat)


#: the optional numeric attributes of a joint's other elements (urdfdom refuses bad ones)
_JOINT_NUMBERS = {"dynamics": ("damping", "friction"),
                  "safety_controller": ("k_velocity", "k_position", "soft_lower_limit",
                                        "soft_upper_limit"),
                  "calibration": ("rising", "falling"), "mimic": ("multiplier", "offset")}


def _parse_joint_extras(ctx: _Ctx, where: str, el: Any) -> None:
    for tag, attrs in _JOINT_NUMBERS.items():
        sub = el.find(tag)
        if sub is None:
            continue
        for a in attrs:
            required = tag == "safety_controller" and a == "k_velocity"
            text = _attr(sub, a)
            if text is not None or required:
                _number(ctx, f"{where} <{tag}>", a, text, URDFStructureError)


def check_urdf(source: UrdfSource, locked: Iterable[str] = (), *,
               package_dirs: Sequence[str | os.PathLike[str]] | None = None) -> UrdfSummary:
    """Check the tree, the inertials, joints and mesh paths; raise the matching URDFError.

    Args:
        source: from :func:`read_urdf`.
        locked: joints that will be locked; a mimic tag on one of them (or on a fixed
            joint, where it means nothing) is accepted, and a massless subtree behind a
            locked joint is not an error.
        package_dirs: folders ``package://`` paths resolve against; mesh and texture
            paths must stay inside them or the URDF's folder (checked as strings only).

    Returns:
        A summary that :func:`check_model` compares with Pinocchio's model.

    Raises:
        URDFParseError, URDFStructureError (FloatingBaseError, NoMovableJointError,
        MimicJointError), InertialError, SingularMassMatrixError, MeshPathError.
    """
    locked_set = {str(n) for n in locked}
    ctx = _Ctx(source.label)
    root = _parse_xml(source)
    rname = _attr(root, "name")
    if rname is None:
        raise URDFStructureError(ctx.at("<robot>", "no name attribute"))
    for k, mat in enumerate(root.findall("material")):
        _parse_material(ctx, f"<material> {_short(_attr(mat, 'name') or '#' + str(k + 1))}", mat)
    link_els = root.findall("link")
    joint_els = root.findall("joint")
    if len(link_els) > MAX_LINKS or len(joint_els) > MAX_LINKS:
        raise URDFStructureError(ctx.at(
            "<robot>", f"{len(link_els)} links and {len(joint_els)} joints, over the "
            f"{MAX_LINKS} limit"))
    if not link_els:
        raise URDFStructureError(ctx.at("<robot>", "no <link> element"))

    links: list[_Link] = []
    unphysical: dict[str, str] = {}  # link -> why its inertia is not physical
    for el in link_els:
        name = _attr(el, "name")
        if not name:
            raise URDFStructureError(ctx.at("<link>", "a <link> has no name"))
        _parse_shapes(ctx, name, el)
        inertial = el.find("inertial")
        if inertial is None:
            links.append(_Link(name, 0.0, None))
        else:
            mass_, inertia_, why = _parse_inertial(ctx, name, inertial)
            links.append(_Link(name, mass_, inertia_))
            if why is not None:
                unphysical.setdefault(name, why)
    joints = [_parse_joint(ctx, el, locked_set) for el in joint_els]

    dup = sorted(n for n, c in Counter(lk.name for lk in links).items() if c > 1)
    if dup:
        raise URDFStructureError(ctx.at(f"link {_short(dup[0])}", "duplicate link name"))
    dupj = sorted(n for n, c in Counter(j.name for j in joints).items() if c > 1)
    if dupj:
        raise URDFStructureError(ctx.at(f"joint {_short(dupj[0])}", "duplicate joint name"))

    # ---- the tree: each link has at most one parent joint, one root, all reachable
    link_set = {lk.name for lk in links}
    parent_joint: dict[str, _Joint] = {}
    children: dict[str, list[_Joint]] = {}
    for j in joints:
        for role, lname in (("parent", j.parent), ("child", j.child)):
            if lname not in link_set:
                raise URDFStructureError(ctx.at(
                    f"joint {_short(j.name)} <{role}>", f"link {_short(lname)} does not exist"))
        if j.child in parent_joint:
            raise URDFStructureError(ctx.at(
                f"link {_short(j.child)}", "child of two joints "
                f"({_short(parent_joint[j.child].name)} and {_short(j.name)}): a kinematic loop"))
        parent_joint[j.child] = j
        children.setdefault(j.parent, []).append(j)
    roots = [lk.name for lk in links if lk.name not in parent_joint]
    if len(roots) != 1:
        where = "<robot>" if not roots else f"link {_short(roots[1])}"
        raise URDFStructureError(ctx.at(
            where, f"{len(roots)} root links {[r[:40] for r in roots[:4]]}: the links do "
            "not form one tree"))
    order = [roots[0]]
    depth = {roots[0]: 0}
    for lname in order:  # breadth-first; grows while iterating
        for j in children.get(lname, ()):
            order.append(j.child)
            depth[j.child] = depth[lname] + 1
            if depth[j.child] > MAX_DEPTH:
                raise URDFStructureError(ctx.at(
                    f"link {_short(j.child)}", f"lies more than {MAX_DEPTH} links deep in "
                    "the kinematic tree (the limit keeps Pinocchio's recursive parser safe)"))
    if len(order) != len(links):
        stray = sorted(link_set - set(order))
        raise URDFStructureError(ctx.at(
            f"link {_short(stray[0])}", "lies on a kinematic cycle (not reachable from the "
            f"root {_short(roots[0])})"))

    # ---- a non-physical inertia is refused on a link that moves; on the root and the
    # links welded to it (fixed joints only) it never enters M(q): warned of, not refused
    static = {roots[0]}
    for lname in order[1:]:
        weld = parent_joint[lname]
        if weld.parent in static and weld.type == "fixed":
            static.add(lname)
    for lname, why in unphysical.items():
        if lname not in static:
            raise InertialError(why)
    for why in unphysical.values():
        warnings.warn(f"{why}: ignored, the link is fixed to the root and never moves",
                      UnphysicalInertiaWarning, stacklevel=3)

    movable = [j for j in joints if j.type in MOVABLE_TYPES]
    if not movable:
        raise NoMovableJointError(ctx.at("<robot>", "no revolute, continuous or prismatic joint"))
    if len(movable) > MAX_DOF:
        raise URDFStructureError(ctx.at(
            "<robot>", f"{len(movable)} movable joints, over the {MAX_DOF} limit"))

    # ---- mimic joints: a follower of a locked joint is locked with it
    followers = _check_mimics(ctx, movable, parent_joint, locked_set)
    for j in movable:
        if j.name in followers and not j.locked:
            j.locked = True

    # ---- every free movable joint must move some mass (else M(q) is singular); a
    # joint that others mimic moves their subtrees too, a follower moves nothing itself
    mass = {lk.name: lk.mass for lk in links}
    subtree = dict(mass)
    for lname in reversed(order):
        pj = parent_joint.get(lname)
        if pj is not None:
            subtree[pj.parent] += subtree[lname]
    moved = {j.name: subtree[j.child] for j in movable}
    for j in movable:
        if j.mimic is not None and not j.locked:
            moved[j.mimic] += subtree[j.child]
    for j in movable:
        if not j.locked and j.mimic is None and moved[j.name] <= 0.0:
            raise SingularMassMatrixError(ctx.at(
                f"joint {_short(j.name)}", f"moves no mass (the subtree from link "
                f"{_short(j.child)} has no <inertial> mass): M(q) would be singular"))

    # ---- mesh and texture paths: strings only, never opened
    urdf_dir = source.path.parent if source.path is not None else None
    pdirs: list[Any] = list(package_dirs or ())
    if package_dirs is None and urdf_dir is not None:
        pdirs = [urdf_dir]
    meshes = []
    for el in root.iter("mesh", "texture"):
        fname = _attr(el, "filename")
        if fname is None:
            if el.tag == "mesh":
                raise URDFStructureError(ctx.at("<mesh>", "no filename attribute"))
            continue
        _candidates(fname, urdf_dir, pdirs, label=f"{source.label}: <{el.tag} filename>")
        meshes.append(fname)
    return UrdfSummary(name=rname, links=tuple(lk.name for lk in links),
                       movable_joints=tuple(j.name for j in movable),
                       total_mass=float(sum(mass.values())), meshes=tuple(meshes),
                       mimics={j.name: j.mimic for j in movable
                               if j.mimic is not None and not j.locked},
                       locked=tuple(j.name for j in movable if j.locked),
                       parents={lk: (pj.name, pj.parent) for lk, pj in parent_joint.items()})


def _check_mimics(ctx: _Ctx, movable: list[_Joint], parent_joint: dict[str, _Joint],
                  locked: set[str]) -> set[str]:
    """Check each free movable joint's ``<mimic>``; return the followers of locked joints.

    A follower (the joint that has the tag) takes q = multiplier * q_primary + offset and
    is no control input; Pinocchio (``mimic=True``) needs its primary to be a movable joint
    of the same configuration size that is not itself a follower and not below it.
    """
    by_name = {j.name: j for j in movable}
    followers: set[str] = set()
    for j in movable:
        if j.mimic is None or j.name in locked:
            continue
        where = f"joint {_short(j.name)} <mimic>"
        target = by_name.get(j.mimic)
        if not j.mimic:
            raise MimicJointError(ctx.at(where, "no joint attribute"))
        if target is None:
            raise MimicJointError(ctx.at(where, f"mimics {_short(j.mimic)}, which is not a "
                                         "movable joint of the file"))
        if target.name == j.name:
            raise MimicJointError(ctx.at(where, "mimics itself"))
        if target.mimic is not None and target.name not in locked:
            raise MimicJointError(ctx.at(where, f"mimics {_short(target.name)}, which mimics "
                                         f"{_short(target.mimic)} (a chain of mimics: make "
                                         "both follow the first joint)"))
        if (target.type == "continuous") != (j.type == "continuous"):
            raise MimicJointError(ctx.at(where, f"a {j.type} joint cannot mimic the "
                                         f"{target.type} joint {_short(target.name)} (their "
                                         "configurations differ in size)"))
        link: str | None = target.child
        while link is not None:  # the primary must not lie below the follower
            pj = parent_joint.get(link)
            if pj is None:
                break
            if pj.name == j.name:
                raise MimicJointError(ctx.at(where, f"mimics {_short(target.name)}, which "
                                             "lies below it in the tree"))
            link = pj.parent
        if target.name in locked:
            followers.add(j.name)
    return followers


def check_model(model: Any, source: UrdfSource, summary: UrdfSummary, *,
                console: str = "") -> None:
    """Cross-check Pinocchio's model (built from ``source``) with :func:`check_urdf`'s summary.

    Raises:
        FloatingBaseError: Pinocchio made a free-flyer or planar joint.
        URDFParseError: it read other movable joints, or another total mass, than the
            checks did (its parser dropped or misread an element); the message adds
            urdfdom's first console error (``console``, from :func:`pinocchio_call`).
        InertialError, URDFStructureError: a non-finite value in the built model.
    """
    label = source.label
    said = console_summary(console)
    said = f" (Pinocchio's parser: {said})" if said else ""
    names = []
    for j in range(1, model.njoints):
        jname = model.names[j]
        short = model.joints[j].shortname()
        if "FreeFlyer" in short or "Planar" in short:
            raise FloatingBaseError(f"{label}: joint {_short(jname)}: Pinocchio built a {short}")
        names.append(jname)
        M = model.jointPlacements[j]
        if not (np.all(np.isfinite(M.translation)) and np.all(np.isfinite(M.rotation))):
            raise URDFStructureError(f"{label}: joint {_short(jname)}: non-finite placement")
    if sorted(names) != sorted(summary.movable_joints):
        raise URDFParseError(
            f"{label}: Pinocchio read movable joints {names[:8]}, the checks found "
            f"{list(summary.movable_joints)[:8]}{said}")
    total = 0.0
    for j in range(model.njoints):
        Y = model.inertias[j]
        if not (math.isfinite(Y.mass) and np.all(np.isfinite(Y.lever))
                and np.all(np.isfinite(Y.inertia))):
            raise InertialError(f"{label}: body of joint {_short(model.names[j])}: "
                                "non-finite inertia in the built model")
        total += float(Y.mass)
    if not math.isclose(total, summary.total_mass, rel_tol=1e-9, abs_tol=1e-12):
        raise URDFParseError(
            f"{label}: Pinocchio read a total mass of {total:.9g} kg, the <inertial> "
            f"elements declare {summary.total_mass:.9g} kg: an <inertial> was not understood"
            f"{said}")
    for arr, what in ((model.lowerPositionLimit, "lower"), (model.upperPositionLimit, "upper"),
                      (model.effortLimit, "effort"), (model.velocityLimit, "velocity")):
        if np.any(np.isnan(arr)):
            raise URDFStructureError(f"{label}: NaN in the built model's {what} limits")


# --------------------------------------------------------------------------- the arm
def tip_locks(source: UrdfSource, tip: str) -> list[str]:
    """The movable joints not on the chain from the root link to link ``tip`` (file order).

    Raises:
        UnknownNameError: the URDF has no link ``tip`` (the links, closest first).
        ConfigError: ``tip`` is not a string.
    """
    from tddob.errors import UnknownNameError, closest_first

    if not isinstance(tip, str) or not tip:
        raise ConfigError(f"tip: expected a link name, got {tip!r}"[:200])
    root = _parse_xml(source)
    links = [str(el.get("name")) for el in root.findall("link") if el.get("name")]
    if tip not in links:
        raise UnknownNameError(f"tip: {source.label} has no link {_short(tip)}; links "
                               f"(closest first): {', '.join(closest_first(tip, links)[:12])}")
    parent: dict[str, tuple[str, str]] = {}  # child link -> (joint, parent link)
    movable: list[str] = []
    for el in root.findall("joint"):
        p, c = el.find("parent"), el.find("child")
        name = str(el.get("name") or "")
        if p is not None and c is not None and c.get("link") not in parent:
            parent[str(c.get("link"))] = (name, str(p.get("link")))
        if el.get("type") in MOVABLE_TYPES:
            movable.append(name)
    chain: set[str] = set()
    link = tip
    while link in parent and len(chain) <= len(movable) + len(parent):
        joint, link = parent[link]
        chain.add(joint)
    return [j for j in movable if j not in chain]


_PACKAGE_REF = re.compile(r"""package://([^/"'<>\s]+)/""")


def package_search_dirs(source: UrdfSource,
                        ros_package_path: str | None = None) -> list[str]:
    """Package folders found for the ``package://PKG/...`` references of a URDF.

    For each PKG, in this order: the nearest ancestor of the URDF's folder named PKG (the
    URDF lies inside its package), else a folder PKG holding a ``package.xml`` next to an
    ancestor (a workspace's ``src/``); then each ``ROS_PACKAGE_PATH`` entry that is named
    PKG or holds a folder PKG. Only these folders are added as package dirs (never an
    ancestor itself), so a reference still cannot leave its package.

    Args:
        source: from :func:`read_urdf`.
        ros_package_path: defaults to the ``ROS_PACKAGE_PATH`` environment variable.
    """
    packages = list(dict.fromkeys(_PACKAGE_REF.findall(source.xml)))
    if not packages:
        return []
    env = os.environ.get("ROS_PACKAGE_PATH", "") if ros_package_path is None else \
        ros_package_path
    entries = [e for e in env.split(os.pathsep) if e]
    ancestors = [] if source.path is None else list(Path(_norm(source.path)).parents)
    found: list[str] = []
    for pkg in packages:
        if pkg in (".", "..") or "\\" in pkg:
            continue
        for a in ancestors:
            if a.name == pkg:
                found.append(str(a))
                break
            if (a / pkg / "package.xml").is_file():
                found.append(str(a / pkg))
                break
        for e in entries:
            d = Path(_norm(e))
            if d.name == pkg and d.is_dir():
                found.append(str(d))
            elif (d / pkg).is_dir():
                found.append(str(d / pkg))
    return list(dict.fromkeys(found))


# --------------------------------------------------------------------------- meshes
def _norm(p: str | os.PathLike[str]) -> str:
    return os.path.normpath(os.path.abspath(os.fspath(p)))


def _inside(path: str, root: str) -> bool:
    return path == root or path.startswith(root.rstrip(os.sep) + os.sep)


def _candidates(filename: str, urdf_dir: str | os.PathLike[str] | None,
                package_dirs: Sequence[str | os.PathLike[str]], *,
                label: str) -> list[tuple[str, str]]:
    """(candidate path, the root it must stay in) for a mesh reference; lexical only.

    Raises MeshPathError for a reference that could only resolve outside the allowed
    roots, whatever the file system holds.
    """
    where = f"{label} {_short(filename, PATH_CHARS)}"
    if not filename or "\x00" in filename:
        raise MeshPathError(f"{where}: empty or NUL in the path")
    roots = [_norm(d) for d in ([urdf_dir] if urdf_dir is not None else []) + list(package_dirs)]
    scheme, sep, rest = filename.partition("://")
    if not sep:
        scheme, rest = "", filename
    elif not re.fullmatch(r"[A-Za-z][A-Za-z0-9+.-]*", scheme):
        scheme, rest = "", filename
    scheme = scheme.lower()
    if scheme == "package":
        pkg, _, sub = rest.partition("/")
        if pkg in ("", ".", "..") or "\\" in pkg or not sub:
            raise MeshPathError(f"{where}: malformed package:// reference")
        subn = posixpath.normpath(sub)
        if subn == ".." or subn.startswith("../") or subn.startswith("/"):
            raise MeshPathError(f"{where}: escapes package {_short(pkg)} with '..'")
        out = []
        for d in package_dirs:
            base = _norm(d)
            pkg_root = os.path.join(base, pkg)
            out.append((os.path.normpath(os.path.join(pkg_root, subn)), pkg_root))
            if os.path.basename(base) == pkg:  # the dir given is the package itself
                out.append((os.path.normpath(os.path.join(base, subn)), base))
        return out
    if scheme == "file":
        rest = rest[len("localhost"):] if rest.startswith("localhost/") else rest
        if not rest.startswith("/"):
            raise MeshPathError(f"{where}: file:// needs an absolute path")
        scheme = ""
    if scheme:
        raise MeshPathError(f"{where}: scheme '{scheme}://' is refused (only package:// and "
                            "file:// and plain paths are read)")
    if os.path.isabs(rest):
        cand = os.path.normpath(rest)
        ok = [r for r in roots if _inside(cand, r)]
        if not ok:
            raise MeshPathError(f"{where}: absolute path outside the URDF's folder and the "
                                "package dirs (add its folder to package_dirs to allow it)")
        return [(cand, ok[0])]
    reln = posixpath.normpath(rest)
    if urdf_dir is None:
        if reln == ".." or reln.startswith("../"):
            raise MeshPathError(f"{where}: relative path climbs out with '..'")
        return []
    cand = os.path.normpath(os.path.join(_norm(urdf_dir), reln))
    ok = [r for r in roots if _inside(cand, r)]
    if not ok:
        raise MeshPathError(f"{where}: relative path leaves the URDF's folder and the package "
                            "dirs with '..' (add the package folder to package_dirs to allow it)")
    return [(cand, ok[0])]


def resolve_mesh_path(filename: str, urdf_dir: str | os.PathLike[str] | None,
                      package_dirs: Sequence[str | os.PathLike[str]] = ()) -> Path:
    """The file a URDF mesh/texture reference names, refusing any escape.

    ``package://PKG/REST`` resolves to ``D/PKG/REST`` for each D in ``package_dirs``
    (or ``D/REST`` when D itself is named PKG) and must stay inside that package; a
    plain relative path resolves against ``urdf_dir``; ``file:///abs`` and absolute
    paths are taken as they are. The result must lie inside ``urdf_dir`` or a package
    dir, both before and after symlinks are resolved. Other schemes (http://, ...)
    are refused. Only metadata of paths inside the allowed folders is looked at.

    Args:
        filename: the ``filename`` attribute as written in the URDF.
        urdf_dir: the URDF's folder (None for a URDF given as text).
        package_dirs: folders that ``package://`` resolves against (also allowed roots).

    Returns:
        The resolved (symlink-free) path of an existing regular file.

    Raises:
        MeshPathError: the reference leaves the allowed folders, or has a refused scheme.
        MeshNotFoundError: it is allowed but no candidate file exists.
    """
    label = "mesh"
    cands = _candidates(str(filename), urdf_dir, list(package_dirs), label=label)
    where = f"{label} {_short(filename, PATH_CHARS)}"
    for cand, root in cands:
        real_root = os.path.realpath(root)
        real = os.path.realpath(cand)
        if not _inside(real, real_root):
            raise MeshPathError(f"{where}: a symlink leads outside {_short(root, PATH_CHARS)}")
        if os.path.isfile(real):
            return Path(real)
    tried = (", ".join(_short(c, PATH_CHARS) for c, _ in cands)
             or "nothing (no folder to resolve against)")
    hint = ""
    m = _PACKAGE_REF.match(str(filename))
    if m:
        hint = (f"; package {_short(m.group(1), PATH_CHARS)} is neither an ancestor of the "
                "URDF nor in ROS_PACKAGE_PATH: add the folder that holds it to package_dirs")
    raise MeshNotFoundError(f"{where}: not found (tried {tried}){hint}")


def mesh_roots(urdf_dir: str | os.PathLike[str] | None,
               package_dirs: Sequence[str | os.PathLike[str]] = ()) -> tuple[str, ...]:
    """The folders (symlinks resolved) that a URDF's mesh and texture files must lie in."""
    dirs = ([urdf_dir] if urdf_dir is not None else []) + list(package_dirs)
    return tuple(dict.fromkeys(os.path.realpath(os.fspath(d)) for d in dirs))


def resolve_meshes(source: UrdfSource, package_dirs: Sequence[str | os.PathLike[str]] = (),
                   ) -> tuple[str, frozenset[str]]:
    """The URDF text with every mesh and texture filename replaced by its resolved file.

    Each ``<mesh filename>`` goes through :func:`resolve_mesh_path` once (symlinks
    followed, the file must lie inside the URDF's folder or a package dir), so whoever
    reads the returned text (Pinocchio's geometry builder, coal/assimp) opens only the
    checked, absolute, symlink-free paths. A ``<texture>`` that is allowed but missing
    is dropped (nothing draws textures); one that escapes is refused like a mesh.

    Returns:
        (the rewritten XML, the set of resolved mesh paths as strings).

    Raises:
        MeshPathError: a reference leaves the allowed folders (names the mesh and file).
        MeshNotFoundError: a mesh that is allowed but does not exist.
    """
    root = _parse_xml(source)
    urdf_dir = source.path.parent if source.path is not None else None
    resolved: set[str] = set()
    for el in list(root.iter("mesh", "texture")):
        fname = _attr(el, "filename")
        if fname is None:
            continue
        try:
            real = resolve_mesh_path(fname, urdf_dir, package_dirs)
        except MeshNotFoundError as e:
            if el.tag == "texture":
                el.getparent().remove(el)
                continue
            raise MeshNotFoundError(f"{source.label}: {e}") from None
        except MeshPathError as e:
            raise MeshPathError(f"{source.label}: <{el.tag}> {e}") from None
        el.set("filename", str(real))
        if el.tag == "mesh":
            resolved.add(str(real))
    import lxml.etree as etree

    return etree.tostring(root, encoding="unicode"), frozenset(resolved)


# --------------------------------------------------------------------------- Pinocchio
_PARSE_LOCK = threading.Lock()


def pinocchio_call(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> tuple[Any, str]:
    """Run one of Pinocchio's URDF parsers safely: ``(fn(*args, **kwargs), its console text)``.

    urdfdom prints its own "Error: ... at line ..." lines from C++ straight to the
    process's stdout/stderr file descriptors, and recurses once per tree level. So the
    call runs on a thread with a :data:`PARSE_STACK_BYTES` stack (a deep chain cannot
    overflow the caller's, possibly small, thread stack) while file descriptors 1 and 2
    point at a temporary file; what was printed is returned, never shown. Exceptions
    from ``fn`` are re-raised in the caller.
    """
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = fn(*args, **kwargs)
        except BaseException as e:  # re-raised below, in the caller's thread
            box["error"] = e

    with _PARSE_LOCK, _console_sink() as sink:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError, AttributeError):
                pass
        saved = [os.dup(1), os.dup(2)]
        old_size = threading.stack_size()
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            threading.stack_size(PARSE_STACK_BYTES)  # applies to threads started now
            try:
                th = threading.Thread(target=target, name="tddob-urdf-parse", daemon=True)
                th.start()
            finally:
                threading.stack_size(old_size)
            th.join()
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
        sink.seek(0)
        console = sink.read(64 * 1024).decode("utf-8", "replace")
    if "error" in box:
        raise ParserFailure(box["error"], console) from box["error"]
    return box.get("value"), console


def _console_sink() -> Any:
    """An anonymous file for captured console output (memfd: opens no path; else a tempfile)."""
    if hasattr(os, "memfd_create"):
        try:
            return os.fdopen(os.memfd_create("tddob-urdf-console", os.MFD_CLOEXEC), "w+b")
        except OSError:  # pragma: no cover - a kernel without memfd
            pass
    return tempfile.TemporaryFile()  # pragma: no cover - not Linux


class ParserFailure(Exception):
    """Pinocchio's parser raised ``error`` after printing ``console`` (:func:`pinocchio_call`)."""

    def __init__(self, error: BaseException, console: str) -> None:
        super().__init__(str(error))
        self.error = error
        self.console = console

    def reason(self) -> str:
        """One clause: urdfdom's first "Error:" message, else the exception's text."""
        return console_summary(self.console) or _short(" ".join(str(self.error).split()),
                                                       160)[1:-1]


def console_summary(console: str) -> str:
    """urdfdom's "Error: ..." messages (innermost first, naming the element) as one clause."""
    msgs = [" ".join(line.strip()[len("Error:"):].split()) for line in console.splitlines()
            if line.strip().startswith("Error:")]
    return _short("; ".join(msgs[:3]), 240)[1:-1] if msgs else ""
