"""STD DOB with the exact inertia (oracle, Fig. 9): K M(q) Ū_s + tau(t - T) at the measured q."""

from __future__ import annotations

import numpy as np
import pytest

from tddob.controllers import Controller, Measurement, ReferenceSample
from tddob.controllers.std_dob import std_dob_torque
from tddob.controllers.std_dob_exact import STDDOBExact, STDDOBExactSpec
from tddob.model.robot import Robot


@pytest.fixture(scope="module")
def robot():
    return Robot.from_name("two_link")


def test_uses_the_mass_matrix_at_the_measured_q(robot):
    spec = STDDOBExactSpec(nv=2, T=1e-3, Kp=80.0, Kd=40.0, K=[2.0, 3.0], D=[1.0, 2.0])
    c = STDDOBExact(spec, robot)
    assert isinstance(c, Controller) and c.acceleration is None
    c.reset(np.zeros(2), np.zeros(2))
    ref = ReferenceSample(np.array([1.0, 0.2]), np.array([0.1, -0.2]), np.zeros(2))
    s_prev = np.zeros(2)
    for q, v, applied in [(np.array([0.3, -0.7]), np.array([0.5, 1.5]), np.array([3.0, -1.0])),
                          (np.array([0.4, 1.2]), np.array([-0.2, 0.1]), np.array([0.0, 2.0]))]:
        M = robot.mass_matrix(robot.configuration(q))
        expect, _ = std_dob_torque(ref.q, ref.v, q, v, s_prev, M, spec.Kp, spec.Kd, spec.K, spec.D)
        np.testing.assert_allclose(c.step(Measurement(0.0, q, v), ref), expect, rtol=1e-12)
        c.commit(applied)
        s_prev = applied + spec.D * v
    # M(q) really varies on the two-link arm (eq. 23: through cos q2)
    M1 = robot.mass_matrix(robot.configuration(np.array([0.0, 0.0])))
    M2 = robot.mass_matrix(robot.configuration(np.array([0.0, 1.5])))
    assert abs(M1[0, 0] - M2[0, 0]) > 0.1
    assert "oracle" in spec.to_dict()["oracle"]
