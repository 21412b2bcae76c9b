"""URDF edits through yourdfpy, checked against the in-memory Pinocchio variants (an oracle:
two independent implementations of the same payload / scaling must give the same M(q))."""

from __future__ import annotations

import numpy as np
import pytest

from tddob import Robot, catalog
from tddob.errors import ConfigError, UnknownNameError
from tddob.urdf_edit import add_payload, combine_inertials, scale_inertia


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
