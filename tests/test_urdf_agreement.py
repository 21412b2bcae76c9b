"""The URDF checker and Pinocchio's parser (urdfdom) agree, and urdfdom's console never shows.

Each case below is text that urdfdom rejects or drops with its own "Error: ... at line ..."
lines (checked here too, so the list cannot rot): tddob must refuse it first, in one line
naming the element and the file, and nothing may reach the process's stdout/stderr fds.
"""

from __future__ import annotations

import pinocchio as pin
import pytest

from tddob import errors as E
from tddob.model.robot import Robot
from tddob.model.urdf_check import ParserFailure, pinocchio_call

BASE = """<?xml version="1.0"?>
<robot name="p">
 <material name="m0"><color rgba="1 0 0 1"/></material>
 <link name="base"/>
 <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
  <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
  <limit lower="-1" upper="1" effort="10" velocity="1"/>JEXTRA</joint>
 <link name="l1"><inertial><mass value="1"/>
  <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>LEXTRA</link>
</robot>
"""


def _urdf(j: str = "", lk: str = "") -> str:
    return BASE.replace("JEXTRA", j).replace("LEXTRA", lk)


def _vis(geom: str, extra: str = "") -> str:
    return _urdf(lk=f"<visual><geometry>{geom}</geometry>{extra}</visual>")


CASES = {  # name -> (urdf text, a word the message must hold)
    "unicode-digit-mass": (_urdf().replace('<mass value="1"/>', '<mass value="\uff15"/>'),
                           "mass"),
    "unicode-digit-vector": (_urdf().replace('xyz="0 0 0.1"', 'xyz="0 0 \u0661"'), "origin"),
    "nbsp-in-vector": (_urdf().replace('xyz="0 0 0.1"', 'xyz="0\u00a00 0.1"'), "origin"),
    "charref-tab-in-vector": (_urdf().replace('xyz="0 0 0.1"', 'xyz="0&#9;0 0.1"'), "origin"),
    "raw-tab-in-vector": (_urdf().replace('xyz="0 0 0.1"', 'xyz="0\t0 0.1"'), "origin"),
    "box-bad": (_vis('<box size="1 a 1"/>'), "box"),
    "box-two-numbers": (_vis('<box size="1 1"/>'), "box"),
    "box-no-size": (_vis("<box/>"), "box"),
    "sphere-nan": (_vis('<sphere radius="nan"/>'), "sphere"),
    "sphere-no-radius": (_vis("<sphere/>"), "sphere"),
    "cylinder-no-length": (_vis('<cylinder radius="1"/>'), "cylinder"),
    "capsule": (_vis('<capsule radius="1" length="1"/>'), "capsule"),
    "unknown-geometry": (_vis("<blob/>"), "blob"),
    "empty-geometry": (_urdf(lk="<visual><geometry/></visual>"), "geometry"),
    "no-geometry": (_urdf(lk='<visual><origin xyz="0 0 0"/></visual>'), "geometry"),
    "visual-origin": (_urdf(lk='<visual><origin xyz="a 0 0"/><geometry><sphere radius="1"/>'
                               "</geometry></visual>"), "origin"),
    "collision-radius": (_urdf(lk='<collision><geometry><sphere radius="inf"/></geometry>'
                                  "</collision>"), "collision"),
    "mesh-scale": (_vis('<mesh filename="a.stl" scale="1 1"/>'), "scale"),
    "material-rgba-range": (_vis('<sphere radius="1"/>',
                                 '<material name="x"><color rgba="2 0 0 1"/></material>'), "rgba"),
    "material-no-name": (_vis('<sphere radius="1"/>', '<material><color rgba="1 0 0 1"/>'
                                                       "</material>"), "material"),
    "dynamics-damping": (_urdf(j='<dynamics damping="x"/>'), "damping"),
    "dynamics-hex": (_urdf(j='<dynamics friction="0x10"/>'), "friction"),
    "dynamics-overflow": (_urdf(j='<dynamics damping="1e400"/>'), "damping"),
    "safety-no-k-velocity": (_urdf(j='<safety_controller soft_lower_limit="0"/>'), "k_velocity"),
    "calibration": (_urdf(j='<calibration rising="a"/>'), "rising"),
    "inertial-origin": (_urdf().replace("<inertial>", '<inertial><origin xyz="0 0"/>'), "xyz"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_urdfdom_really_complains(name: str, capfd: pytest.CaptureFixture[str]) -> None:
    """The premise: each case makes urdfdom print an error (or fail), so the list stays honest."""
    text, _ = CASES[name]
    try:
        _, console = pinocchio_call(pin.buildModelFromXML, text)
    except ParserFailure as e:
        console = e.console or "raised"
    assert "Error" in console or console == "raised", name
    assert capfd.readouterr() == ("", "")


@pytest.mark.parametrize("name", sorted(CASES))
def test_checker_refuses_first_in_one_line(name: str, tmp_path,
                                           capfd: pytest.CaptureFixture[str]) -> None:
    text, word = CASES[name]
    p = tmp_path / "r.urdf"
    p.write_text(text)
    with pytest.raises(E.URDFError) as info:
        Robot.from_urdf(p)
    msg = str(info.value)
    assert "\n" not in msg and str(p) in msg and word in msg, msg
    assert capfd.readouterr() == ("", ""), "something reached the console"


def test_pinocchios_console_output_is_captured_at_the_fd_level(
        capfd: pytest.CaptureFixture[str]) -> None:
    text, _ = CASES["dynamics-damping"]
    with pytest.raises(ParserFailure) as info:
        pinocchio_call(pin.buildModelFromXML, text)
    assert "damping" in info.value.reason() and "\n" not in info.value.reason()
    assert "at line" in info.value.console  # urdfdom did print, into the sink
    assert capfd.readouterr() == ("", "")


@pytest.mark.parametrize("head", [
    '<?xml version="1.0"?>\n<?xml-stylesheet type="text/xsl" href="robot.xsl"?>\n',
    '<?xml-stylesheet href="robot.css" type="text/css" charset="UTF-8"?>\n',
    '<?xml version="1.0" encoding="UTF-8" standalone="yes"?>\n',
])
def test_legal_prologs_are_accepted(head: str) -> None:
    assert Robot.from_urdf(head + _urdf().split("\n", 1)[1]).nv == 1


def test_legal_spacing_is_accepted() -> None:
    text = _urdf().replace('xyz="0 0 0.1"', 'xyz="  0   0 0.1 "').replace(
        "<origin", "<origin\n   ")
    assert Robot.from_urdf(text).nv == 1


@pytest.mark.parametrize("mass", ["1e308", "1e200", "2e9"])
def test_absurd_masses_are_refused_without_a_misleading_no_mass(mass: str) -> None:
    with pytest.raises(E.InertialError, match="plausibility") as info:
        Robot.from_urdf(_urdf().replace('<mass value="1"/>', f'<mass value="{mass}"/>'))
    assert "no mass" not in str(info.value)
