"""Editing a URDF's inertials: payloads and scaled masses written back as URDF.

``Robot.with_payload`` / ``with_scaled_inertia`` edit the Pinocchio model in memory; this
module makes the same variants as URDF text, for other tools (a physics engine, a real
controller's model) and as an independent check of the in-memory variants (the tests
compare M(q) of both). The input is read through :func:`tddob.model.urdf_check.read_urdf`
(no DTD, no entities, size limit).

The edit is surgical: only the ``<inertial>`` elements it changes are rewritten, through
lxml (yourdfpy's XML library), so mimic joints, transmissions, gazebo and safety tags,
comments and everything else survive, and the output is indented. (Writing back through
yourdfpy's model dropped all of those: the Panda's finger ``<mimic>`` went missing and the
file reloaded as a 9-DOF arm, written as one 20 kB line.)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.errors import UnknownNameError, URDFParseError, closest_first

__all__ = ["add_payload", "scale_inertia", "combine_inertials", "rpy_matrix"]

_INERTIA = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def _load(path_or_xml: str | Path) -> Any:
    """The URDF's lxml root (comments kept, blank text dropped so the output re-indents)."""
    import lxml.etree as etree

    from tddob.model.urdf_check import read_urdf

    source = read_urdf(path_or_xml)
    parser = etree.XMLParser(resolve_entities=False, load_dtd=False, no_network=True,
                             huge_tree=False, remove_blank_text=True, collect_ids=False)
    try:
        root = etree.fromstring(source.xml.encode("utf-8", "surrogatepass"), parser=parser)
    except (etree.XMLSyntaxError, ValueError) as e:
        raise URDFParseError(f"{source.label}: malformed XML ({e})") from None
    if root.tag != "robot":
        raise URDFParseError(f"{source.label}: the root element is <{root.tag}>, not <robot>")
    return root


def _dump(root: Any) -> str:
    import lxml.etree as etree

    # the document, not just the root: comments before <robot> are kept too
    return etree.tostring(root.getroottree(), pretty_print=True, xml_declaration=True,
                          encoding="utf-8").decode("utf-8")


def _links(root: Any) -> dict[str, Any]:
    return {lk.get("name"): lk for lk in root.findall("link")}


def _floats(text: str | None, n: int, what: str) -> np.ndarray:
    if text is None:
        return np.zeros(n)
    try:
        out = np.array([float(x) for x in text.split()])
    except ValueError:
        raise URDFParseError(f"{what}: expected {n} numbers, got {text!r}") from None
    if out.shape != (n,) or not np.all(np.isfinite(out)):
        raise URDFParseError(f"{what}: expected {n} finite numbers, got {text!r}")
    return out


def rpy_matrix(rpy: Any) -> np.ndarray:
    """URDF's fixed-axis roll, pitch, yaw -> rotation matrix Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(x) for x in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), \
        math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _read_inertial(link: Any) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, COM, inertia about the COM in link axes) of a <link> (zeros without one)."""
    name = link.get("name")
    el = link.find("inertial")
    if el is None or el.find("mass") is None:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    origin = el.find("origin")
    xyz = _floats(None if origin is None else origin.get("xyz"), 3, f"{name} inertial xyz")
    rpy = _floats(None if origin is None else origin.get("rpy"), 3, f"{name} inertial rpy")
    m = float(_floats(el.find("mass").get("value"), 1, f"{name} mass")[0])
    ie = el.find("inertia")
    v = {k: 0.0 if ie is None or ie.get(k) is None else
         float(_floats(ie.get(k), 1, f"{name} {k}")[0]) for k in _INERTIA}
    I_local = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]],
                        [v["ixz"], v["iyz"], v["izz"]]])
    R = rpy_matrix(rpy)
    return m, xyz, R @ I_local @ R.T


def _num(x: float) -> str:
    return repr(float(x))


def _write_inertial(link: Any, m: float, c: np.ndarray, I: np.ndarray) -> None:
    """Replace (or add, as the first child) ``link``'s <inertial>: origin at c, no rotation."""
    import lxml.etree as etree

    new = etree.Element("inertial")
    etree.SubElement(new, "origin", xyz=" ".join(_num(x) for x in c), rpy="0 0 0")
    etree.SubElement(new, "mass", value=_num(m))
    etree.SubElement(new, "inertia", ixx=_num(I[0, 0]), ixy=_num(I[0, 1]), ixz=_num(I[0, 2]),
                     iyy=_num(I[1, 1]), iyz=_num(I[1, 2]), izz=_num(I[2, 2]))
    old = link.find("inertial")
    if old is None:
        link.insert(0, new)
    else:
        new.tail = old.tail
        link.replace(old, new)


def combine_inertials(m1: float, c1: np.ndarray, I1: np.ndarray, m2: float, c2: np.ndarray,
                      I2: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Two rigid bodies in one frame -> (mass, COM (3,), inertia about the COM (3, 3)).

    Each inertia is about its own COM, in the common frame's axes (parallel-axis theorem).
    """
    m = m1 + m2
    if m <= 0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    c = (m1 * c1 + m2 * c2) / m

    def shift(mass: float, d: np.ndarray) -> np.ndarray:
        return mass * (float(d @ d) * np.eye(3) - np.outer(d, d))

    I = I1 + shift(m1, c1 - c) + I2 + shift(m2, c2 - c)
    return m, c, 0.5 * (I + I.T)


def add_payload(path_or_xml: str | Path, *, link: str, mass: float,
                com: Sequence[float] = (0.0, 0.0, 0.0), inertia: Any = None) -> str:
    """The URDF with a rigid payload merged into ``link``'s inertial.

    Args:
        path_or_xml: a URDF file or its text.
        link: the link that carries it (a link without <inertial> gets one).
        mass: [kg] > 0; com: (3,) its COM in the link frame [m]; inertia: (3, 3) about
            its COM, link axes [kg m^2], PSD (default a point mass).

    Returns:
        The edited URDF text (the link's inertial origin becomes the combined COM, with
        zero rotation; mesh paths and everything else are kept as they were).
    """
    mass = val.positive_scalar("mass", mass)
    c2 = val.finite_array("com", com, (3,))
    I2 = val.psd_inertia("inertia", np.zeros((3, 3)) if inertia is None else inertia)
    root = _load(path_or_xml)
    links = _links(root)
    if link not in links:
        raise UnknownNameError(f"link: unknown link {link!r}; links (closest first): "
                               f"{', '.join(closest_first(link, links)[:12])}")
    m1, c1, I1 = _read_inertial(links[link])
    m, c, I = combine_inertials(m1, c1, I1, mass, c2, 0.5 * (I2 + I2.T))
    _write_inertial(links[link], m, c, I)
    return _dump(root)


def scale_inertia(path_or_xml: str | Path, scale: float | Mapping[str, float]) -> str:
    """The URDF with link masses and inertias scaled (COMs unchanged).

    Args:
        scale: one factor > 0 for every link, or {link name: factor} (others unchanged).
    """
    root = _load(path_or_xml)
    links = _links(root)
    if isinstance(scale, Mapping):
        factors = {}
        for name, s in scale.items():
            if name not in links:
                raise UnknownNameError(f"scale: unknown link {name!r}; links (closest first): "
                                       f"{', '.join(closest_first(str(name), links)[:12])}")
            factors[name] = val.positive_scalar(f"scale[{name!r}]", s)
    else:
        s = val.positive_scalar("scale", scale)
        factors = {name: s for name in links}
    for name, s in factors.items():
        el = links[name].find("inertial")
        if el is None:
            continue
        mass = el.find("mass")
        if mass is not None and mass.get("value") is not None:
            mass.set("value", _num(float(_floats(mass.get("value"), 1, f"{name} mass")[0]) * s))
        ie = el.find("inertia")
        for k in _INERTIA if ie is not None else ():
            if ie.get(k) is not None:
                ie.set(k, _num(float(_floats(ie.get(k), 1, f"{name} {k}")[0]) * s))
    return _dump(root)
