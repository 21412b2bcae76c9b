"""Property-based mutations of valid URDFs (hypothesis).

Each example applies 1-3 mutations (an attribute set to a hostile value, an element
deleted or duplicated, two names swapped, a joint type changed) to two_link or to the
panda of example-robot-data. The outcome must be a Robot whose M(q) is symmetric
positive definite at a random q, or a URDFError; never another exception.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import tddob.errors as E
from tddob.model import catalog
from tddob.model.robot import Robot

pytestmark = pytest.mark.timeout(120)

SOURCES = {
    name: (catalog.entry(name).path().read_text(), catalog.entry(name).locked_joints,
           catalog.entry(name).package_dirs())
    for name in ("two_link", "panda")
}

HOSTILE_VALUES = ["nan", "inf", "-inf", "-1", "0", "", "abc", "1e400", " 5 ", "1e300",
                  "-1e-300", "0 0 0", "1 2", "1 2 3 4", "nan 0 0", "0 0 1e999", "1_0",
                  "0x10", "../../../../etc/passwd", "package://x/../../etc/passwd",
                  "/etc/passwd", "http://evil.example/m.stl", "revolute", "floating",
                  "\u00e9\u4e2d", "j1", "base", "panda_link0", "panda_joint1"]
NUMBER = st.floats(allow_nan=True, allow_infinity=True, width=64).map(repr)
VECTOR = st.lists(st.floats(-10, 10), min_size=3, max_size=3).map(
    lambda v: " ".join(repr(x) for x in v))
VALUE = st.one_of(st.sampled_from(HOSTILE_VALUES), NUMBER, VECTOR)
JOINT_TYPES = ["revolute", "continuous", "prismatic", "fixed", "floating", "planar",
               "spherical", "Revolute"]


def _elements(root):
    return [el for el in root.iter() if isinstance(el.tag, str)]


@st.composite
def mutated(draw):
    import lxml.etree as etree

    name = draw(st.sampled_from(sorted(SOURCES)))
    text, locked, pdirs = SOURCES[name]
    parser = etree.XMLParser(resolve_entities=False, load_dtd=False, no_network=True,
                             remove_comments=True)
    root = etree.fromstring(text.encode(), parser=parser)
    for _ in range(draw(st.integers(1, 3))):
        els = _elements(root)
        op = draw(st.sampled_from(["attr", "attr", "attr", "delete", "duplicate", "swap",
                                   "type"]))
        el = els[draw(st.integers(0, len(els) - 1))]
        if op == "attr" and el.attrib:
            key = draw(st.sampled_from(sorted(el.attrib)))
            el.set(key, draw(VALUE))
        elif op == "delete" and el is not root:
            el.getparent().remove(el)
        elif op == "duplicate" and el is not root:
            el.getparent().append(copy.deepcopy(el))
        elif op == "swap":
            named = [e for e in els if e.tag in ("link", "joint") and e.get("name")]
            a, b = draw(st.sampled_from(named)), draw(st.sampled_from(named))
            na, nb = a.get("name"), b.get("name")
            a.set("name", nb)
            b.set("name", na)
        elif op == "type":
            joints = [e for e in els if e.tag == "joint"]
            if joints:
                draw(st.sampled_from(joints)).set("type", draw(st.sampled_from(JOINT_TYPES)))
    xml = etree.tostring(root, encoding="unicode")
    # lock only the default-locked joints the mutation left movable (a missing or fixed
    # locked joint is a caller error, UnknownNameError, not what this test is about)
    present = {e.get("name") for e in root.iter("joint")
               if e.get("type") in ("revolute", "continuous", "prismatic")}
    return name, xml, [j for j in locked if j in present], pdirs


@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(case=mutated(), seed=st.integers(0, 2**32 - 1))
def test_mutated_urdf_loads_spd_or_raises_urdf_error(case, seed):
    name, xml, locked, pdirs = case
    try:
        robot = Robot.from_urdf(xml, locked_joints=locked, package_dirs=pdirs)
    except E.URDFError as e:
        event(f"{name}: {type(e).__name__}")
        msg = str(e)
        assert "\n" not in msg and msg.startswith("<string>")
        assert "root:x:0:0" not in msg
        return
    event(f"{name}: loaded")
    q = robot.random_configuration(np.random.default_rng(seed))
    M = robot.mass_matrix(q)
    assert np.all(np.isfinite(M)) and np.allclose(M, M.T)
    np.linalg.cholesky(M)  # raises if not positive definite
    assert robot.nv >= 1


@pytest.mark.parametrize("name", sorted(SOURCES))
def test_unmutated_sources_load(name):
    text, locked, pdirs = SOURCES[name]
    assert Robot.from_urdf(text, locked_joints=locked, package_dirs=pdirs).nv >= 2
