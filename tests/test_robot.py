"""Robot: loading, dynamics identities, the paper's eq. (23) and the gravity torque, variants."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tddob import Robot
from tddob.errors import ConfigError, ShapeError, UnknownNameError

M1 = M2 = 5.0
L1 = L2 = 0.4
G = 9.81


@pytest.fixture(scope="module")
def arm() -> Robot:
    return Robot.from_name("two_link")


def paper_eq23(q2: float, m2: float = M2) -> np.ndarray:
    """The paper's eq. (23), typed in from the paper."""
    c2 = np.cos(q2)
    return np.array([
        [(M1 + m2) * L1**2 + 2 * m2 * L1 * L2 * c2 + m2 * L2**2, m2 * L2**2 + m2 * L1 * L2 * c2],
        [m2 * L2**2 + m2 * L1 * L2 * c2, m2 * L2**2],
    ])


def test_two_link_structure(arm: Robot) -> None:
    assert (arm.nq, arm.nv) == (2, 2)
    assert arm.joint_names == ["joint1", "joint2"]
    assert np.allclose(arm.effort_limits, 1000.0)
    lo, hi = arm.position_limits
    assert np.all(lo < -3.14) and np.all(hi > 3.14)


def test_two_link_mass_matrix_is_paper_eq23(arm: Robot) -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, 2)
        np.testing.assert_allclose(arm.mass_matrix(q), paper_eq23(q[1]), rtol=0, atol=1e-12)


def test_two_link_gravity_matches_the_closed_form(arm: Robot) -> None:
    # independent derivation: potential energy of two point masses, q1 from the horizontal
    rng = np.random.default_rng(2)
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, 2)
        expected = [(M1 + M2) * G * L1 * np.cos(q[0]) + M2 * G * L2 * np.cos(q[0] + q[1]),
                    M2 * G * L2 * np.cos(q[0] + q[1])]
        np.testing.assert_allclose(arm.gravity(q), expected, rtol=0, atol=1e-10)


@pytest.mark.parametrize("name", ["two_link", "panda", "ur5", "kinova"])
def test_mass_matrix_symmetric_positive_definite(name: str) -> None:
    robot = Robot.from_name(name)
    rng = np.random.default_rng(3)
    for _ in range(20):
        M = robot.mass_matrix(robot.random_configuration(rng))
        assert np.array_equal(M, M.T)
        assert np.linalg.eigvalsh(M)[0] > 0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6),
       st.lists(st.floats(-50.0, 50.0), min_size=2, max_size=2))
def test_inverse_of_forward_dynamics_is_identity(x: list[float], tau: list[float]) -> None:
    robot = _two_link()
    q, v = np.array(x[:2]), np.array(x[2:4])
    tau_arr = np.array(tau)
    a = robot.forward_dynamics(q, v, tau_arr)
    np.testing.assert_allclose(robot.inverse_dynamics(q, v, a), tau_arr, atol=1e-9)
    np.testing.assert_allclose(robot.mass_matrix(q) @ a + robot.nonlinear_effects(q, v),
                               tau_arr, atol=1e-9)


_CACHE: dict[str, Robot] = {}


def _two_link() -> Robot:
    if "two_link" not in _CACHE:
        _CACHE["two_link"] = Robot.from_name("two_link")
    return _CACHE["two_link"]


def test_panda_identity_and_locked_fingers() -> None:
    robot = Robot.from_name("panda")
    assert (robot.nq, robot.nv) == (7, 7)
    assert "panda_finger_joint1" not in robot.joint_names
    rng = np.random.default_rng(4)
    q = robot.random_configuration(rng)
    v = rng.normal(size=7)
    tau = rng.normal(size=7) * 5
    np.testing.assert_allclose(robot.inverse_dynamics(q, v, robot.forward_dynamics(q, v, tau)),
                               tau, atol=1e-8)


def test_continuous_joints_coordinates_round_trip() -> None:
    robot = Robot.from_name("double_pendulum_continuous")
    assert (robot.nq, robot.nv) == (4, 2)
    assert robot.continuous_mask.all()
    theta = np.array([0.3, -2.0])
    np.testing.assert_allclose(robot.coordinates(robot.configuration(theta)), theta, atol=1e-12)


def test_payload_at_the_tool_is_a_heavier_tip_mass(arm: Robot) -> None:
    # a 1 kg point payload at the tool = m2 + 1 in eq. (23): an independent golden value
    heavy = arm.with_payload(1.0, "tool")
    assert "payload 1 kg at tool" in heavy.variant
    for q2 in (-2.0, 0.1, 1.3):
        np.testing.assert_allclose(heavy.mass_matrix([0.2, q2]), paper_eq23(q2, M2 + 1.0),
                                   atol=1e-12)
    # the nominal arm is untouched
    np.testing.assert_allclose(arm.mass_matrix([0.2, 0.1]), paper_eq23(0.1), atol=1e-12)


def test_scaled_inertia_scales_the_mass_matrix_linearly() -> None:
    robot = Robot.from_name("ur5")
    rng = np.random.default_rng(5)
    q = robot.random_configuration(rng)
    np.testing.assert_allclose(robot.with_scaled_inertia(1.3).mass_matrix(q),
                               1.3 * robot.mass_matrix(q), rtol=1e-12, atol=1e-12)


def test_variant_errors(arm: Robot) -> None:
    with pytest.raises(UnknownNameError, match="tool"):
        arm.with_payload(1.0, "tol")
    with pytest.raises(ConfigError, match="mass"):
        arm.with_payload(-1.0, "tool")
    with pytest.raises(ShapeError, match="scale"):
        arm.with_scaled_inertia([1.0, 2.0, 3.0])
    with pytest.raises(ConfigError, match="scale"):
        arm.with_scaled_inertia(0.0)


def test_bad_arguments_are_named(arm: Robot) -> None:
    with pytest.raises(ShapeError, match=r"q: expected shape \(2,\), got \(3,\)"):
        arm.mass_matrix([0.0, 0.0, 0.0])
    with pytest.raises(ConfigError, match="v: expected finite"):
        arm.nonlinear_effects([0.0, 0.0], [np.nan, 0.0])


def test_unknown_name_lists_closest_first() -> None:
    with pytest.raises(UnknownNameError) as info:
        Robot.from_name("pandaa")
    msg = str(info.value)
    assert msg.index("panda") < msg.index("two_link")


def test_unknown_locked_joint() -> None:
    with pytest.raises(UnknownNameError, match="panda_joint1"):
        Robot.from_name("panda", locked_joints=["panda_finger_joint1", "panda_finger_joint2",
                                                "panda_joint_1"])


def test_random_configuration_inside_limits_and_seeded() -> None:
    robot = Robot.from_name("panda")
    a = robot.random_configuration(np.random.default_rng(7))
    b = robot.random_configuration(np.random.default_rng(7))
    assert np.array_equal(a, b)
    lo, hi = robot.position_limits
    assert np.all(a >= lo) and np.all(a <= hi)


def test_joint_names_listed_once_per_model_object() -> None:
    """joint_names is remembered per model object: the movable joints of that model
    (a caller's edit of the returned list changes nothing), listed again for another."""
    robot = Robot.from_name("panda")
    m = robot.model

    def listed(model: object) -> list[str]:
        return [model.names[j] for j in range(1, model.njoints)  # type: ignore[attr-defined]
                if model.joints[j].nv > 0]  # type: ignore[attr-defined]

    names = robot.joint_names
    assert names == listed(m) and len(names) == robot.nv
    names.append("x")
    assert robot.joint_names == listed(m)
    two = Robot.from_name("two_link")
    robot.model = two.model  # (another model object: its own joints)
    assert robot.joint_names == listed(two.model) == two.joint_names
    robot.model = m
    assert robot.joint_names == listed(m)
