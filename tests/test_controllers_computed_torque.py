"""Computed-torque oracle: M(q) Ū + h(q, v) against CRBA and RNEA computed separately."""

from __future__ import annotations

import numpy as np
import pytest

from tddob.controllers import Controller, Measurement, ReferenceSample
from tddob.controllers.computed_torque import ComputedTorque, ComputedTorqueSpec
from tddob.errors import ConfigError
from tddob.model.robot import Robot


@pytest.fixture(scope="module")
def robot():
    return Robot.from_name("two_link")


def test_law_equals_mass_matrix_times_U_plus_h(robot):
    c = ComputedTorque(ComputedTorqueSpec(nv=2, T=1e-3, Kp=[80.0, 60.0], Kd=[40.0, 30.0]), robot)
    assert isinstance(c, Controller) and c.disturbance_estimate is None
    c.reset(np.zeros(2), np.zeros(2))
    q, v = np.array([0.3, -0.7]), np.array([0.5, 1.5])
    ref = ReferenceSample(np.array([1.0, 0.2]), np.array([0.1, -0.2]), np.array([2.0, -1.0]))
    tau = c.step(Measurement(0.0, q, v), ref)
    U = ref.a + np.array([40.0, 30.0]) * (ref.v - v) + np.array([80.0, 60.0]) * (ref.q - q)
    cfg = robot.configuration(q)
    np.testing.assert_allclose(tau, robot.mass_matrix(cfg) @ U + robot.nonlinear_effects(cfg, v),
                               rtol=1e-12, atol=1e-12)


def test_robot_must_match(robot):
    with pytest.raises(ConfigError, match="robot"):
        ComputedTorque(ComputedTorqueSpec(nv=3, T=1e-3, Kp=1.0, Kd=1.0), robot)
    d = ComputedTorqueSpec(nv=2, T=1e-3, Kp=1.0, Kd=1.0, robot_name="two_link").to_dict()
    assert "oracle" in d["oracle"] and d["robot"] == "two_link"
