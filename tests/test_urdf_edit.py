"""URDF edits (lxml, surgical), checked against the in-memory Pinocchio variants (an oracle:
two independent implementations of the same payload / scaling must give the same M(q))."""

from __future__ import annotations

import numpy as np
import pytest

from tddob import Robot
from tddob.errors import ConfigError, UnknownNameError
from tddob.model import catalog
from tddob.model.urdf_edit import add_payload, combine_inertials, scale_inertia


def _from_text(robot: Robot, xml: str) -> Robot:
    return Robot.from_urdf(xml, package_dirs=list(robot.package_dirs),
                           locked_joints=list(robot.locked_joints))


def _same_dynamics(a: Robot, b: Robot, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(10):
        q = a.random_configuration(rng)
        v = rng.normal(size=a.nv)
        np.testing.assert_allclose(a.mass_matrix(q), b.mass_matrix(q), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(a.nonlinear_effects(q, v), b.nonlinear_effects(q, v),
                                   rtol=1e-9, atol=1e-9)


def test_two_link_payload_urdf_equals_the_model_variant() -> None:
    arm = Robot.from_name("two_link")
    xml = add_payload(catalog.entry("two_link").path(), link="tool", mass=1.0)
    _same_dynamics(_from_text(arm, xml), arm.with_payload(1.0, "tool"))


def test_panda_payload_with_offset_and_inertia_equals_the_model_variant() -> None:
    panda = Robot.from_name("panda")
    I = np.diag([0.002, 0.003, 0.004])
    com = (0.01, -0.02, 0.05)
    xml = add_payload(catalog.entry("panda").path(), link="panda_hand", mass=0.7, com=com,
                      inertia=I)
    _same_dynamics(_from_text(panda, xml), panda.with_payload(0.7, "panda_hand", com=com,
                                                              inertia=I))


def test_scaled_urdf_equals_the_model_variant() -> None:
    ur5 = Robot.from_name("ur5")
    xml = scale_inertia(catalog.entry("ur5").path(), 1.25)
    _same_dynamics(_from_text(ur5, xml), ur5.with_scaled_inertia(1.25))


def test_combine_inertials_parallel_axis() -> None:
    # two 1 kg points 2 m apart: COM in the middle, I = 2 kg m^2 about the perpendicular axes
    m, c, I = combine_inertials(1.0, np.zeros(3), np.zeros((3, 3)), 1.0,
                                np.array([2.0, 0.0, 0.0]), np.zeros((3, 3)))
    assert m == 2.0
    np.testing.assert_allclose(c, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(I, np.diag([0.0, 2.0, 2.0]))


def test_bad_edits_are_named() -> None:
    path = catalog.entry("two_link").path()
    with pytest.raises(UnknownNameError, match="tool"):
        add_payload(path, link="tol", mass=1.0)
    with pytest.raises(ConfigError, match="mass"):
        add_payload(path, link="tool", mass=0.0)
    with pytest.raises(ConfigError, match="inertia"):
        add_payload(path, link="tool", mass=1.0, inertia=-np.eye(3))
    with pytest.raises(UnknownNameError, match="link2"):
        scale_inertia(path, {"link_2": 2.0})
    with pytest.raises(ConfigError, match="scale"):
        scale_inertia(path, -1.0)


def test_cli_edit_urdf(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from tddob.cli import main

    out = tmp_path / "heavy.urdf"
    assert main(["edit-urdf", "two_link", "--payload", "1.5", "--link", "tool", "--out",
                 str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["total_mass_after"] == pytest.approx(info["total_mass_before"] + 1.5)
    heavy = Robot.from_urdf(out)
    np.testing.assert_allclose(heavy.mass_matrix([0.0, 0.3]),
                               Robot.from_name("two_link").with_payload(1.5, "tool")
                               .mass_matrix([0.0, 0.3]), atol=1e-12)
    assert main(["edit-urdf", "two_link", "--payload", "1.0", "--out", str(out)]) == 2


def _last_link(xml_path, joint: str) -> str:
    import lxml.etree as etree

    root = etree.parse(str(xml_path)).getroot()
    return next(j.find("child").get("link") for j in root.findall("joint")
                if j.get("name") == joint)


@pytest.mark.parametrize("name", catalog.robot_names())
def test_every_catalog_arm_survives_an_edit(name: str) -> None:
    """Each catalog arm's edited file keeps what it does not edit (mimic, transmissions,
    gazebo/safety tags, comments), is indented, and reloads with the same nv and M(q):
    scale 1 gives the arm itself, a 1 kg payload at the last link the in-memory variant."""
    arm = Robot.from_name(name)
    path = catalog.entry(name).path()
    src = path.read_text(encoding="utf-8")
    link = _last_link(path, arm.joint_names[-1])
    for xml, twin in ((scale_inertia(path, 1.0), arm),
                      (add_payload(path, link=link, mass=1.0), arm.with_payload(1.0, link))):
        for tag in ("<mimic", "<transmission", "<gazebo", "<safety_controller", "<!--"):
            assert xml.count(tag) == src.count(tag), (name, tag)
        assert xml.count("\n") > 20 and "\n  <link" in xml  # indented, not one line
        again = _from_text(arm, xml)
        assert (again.nv, again.nq) == (arm.nv, arm.nq)
        _same_dynamics(again, twin)


def test_rpy_matrix_is_pinocchios() -> None:
    import pinocchio as pin

    from tddob.model.urdf_edit import rpy_matrix

    for rpy in ([0.3, -1.1, 2.0], [0.0, np.pi / 2, 0.1], [-2.5, 0.2, -0.7]):
        np.testing.assert_allclose(rpy_matrix(rpy), pin.rpy.rpyToMatrix(*rpy), atol=1e-14)
