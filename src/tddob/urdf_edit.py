"""Editing a URDF's inertials with yourdfpy: payloads and scaled masses written back as URDF.

``Robot.with_payload`` / ``with_scaled_inertia`` edit the Pinocchio model in memory; this
module makes the same variants as URDF text, for other tools (a physics engine, a real
controller's model) and as an independent check of the in-memory variants (the tests
compare M(q) of both). The input is read through :func:`tddob.urdf_check.read_urdf`
(no DTD, no entities, size limit) before yourdfpy parses it.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.errors import UnknownNameError, URDFParseError, closest_first

__all__ = ["add_payload", "scale_inertia", "combine_inertials"]


def _load(path_or_xml: str | Path) -> Any:
    import yourdfpy

    from tddob.urdf_check import read_urdf

    source = read_urdf(path_or_xml)
    try:
        return yourdfpy.URDF.load(io.BytesIO(source.xml.encode("utf-8")),
                                  build_scene_graph=False, load_meshes=False)
    except Exception as e:  # yourdfpy raises a mix of built-in errors
        raise URDFParseError(f"{source.label}: yourdfpy could not parse it "
                             f"({type(e).__name__}: {e})") from None


def _dump(urdf: Any) -> str:
    out = urdf.write_xml_string()
    return out.decode("utf-8") if isinstance(out, bytes) else str(out)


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
    import yourdfpy

    mass = val.positive_scalar("mass", mass)
    c2 = val.finite_array("com", com, (3,))
    I2 = val.psd_inertia("inertia", np.zeros((3, 3)) if inertia is None else inertia)
    urdf = _load(path_or_xml)
    links = {lk.name: lk for lk in urdf.robot.links}
    if link not in links:
        raise UnknownNameError(f"link: unknown link {link!r}; links (closest first): "
                               f"{', '.join(closest_first(link, links)[:12])}")
    lk = links[link]
    if lk.inertial is None or lk.inertial.mass is None:
        m1, c1, I1 = 0.0, np.zeros(3), np.zeros((3, 3))
    else:
        T1 = np.eye(4) if lk.inertial.origin is None else np.asarray(lk.inertial.origin)
        R1 = T1[:3, :3]
        m1 = float(lk.inertial.mass)
        c1 = T1[:3, 3].copy()
        I_local = np.zeros((3, 3)) if lk.inertial.inertia is None else np.asarray(
            lk.inertial.inertia, dtype=float)
        I1 = R1 @ I_local @ R1.T
    m, c, I = combine_inertials(m1, c1, I1, mass, c2, 0.5 * (I2 + I2.T))
    origin = np.eye(4)
    origin[:3, 3] = c
    lk.inertial = yourdfpy.Inertial(origin=origin, mass=m, inertia=I)
    return _dump(urdf)


def scale_inertia(path_or_xml: str | Path, scale: float | Mapping[str, float]) -> str:
    """The URDF with link masses and inertias scaled (COMs unchanged).

    Args:
        scale: one factor > 0 for every link, or {link name: factor} (others unchanged).
    """
    urdf = _load(path_or_xml)
    links = {lk.name: lk for lk in urdf.robot.links}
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
        inertial = links[name].inertial
        if inertial is None:
            continue
        if inertial.mass is not None:
            inertial.mass = float(inertial.mass) * s
        if inertial.inertia is not None:
            inertial.inertia = np.asarray(inertial.inertia, dtype=float) * s
    return _dump(urdf)
