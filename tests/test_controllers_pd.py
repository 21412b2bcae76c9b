"""PD through M̂, eq. (4)-(5): hand-computed values, options, validation."""

from __future__ import annotations

import numpy as np
import pytest

from tddob.controllers import Controller, Measurement, ReferenceSample
from tddob.controllers.pd import PD, PDSpec, pd_torque
from tddob.errors import ConfigError, ShapeError, SimulationError

# the paper's eq. (24) and gains (Sec. V)
MHAT = np.array([[2.4, 0.8], [0.8, 0.8]])


def _inputs():
    ref = ReferenceSample(np.array([1.0, 0.0]), np.array([0.0, 0.0]), np.array([0.1, 0.0]))
    meas = Measurement(0.0, np.array([0.5, 0.1]), np.array([0.2, -0.1]))
    return meas, ref


def test_hand_computed_without_and_with_feedforward():
    meas, ref = _inputs()
    # e = [0.5, -0.1], ė = [-0.2, 0.1]; Kd ė + Kp e = [-8 + 40, 4 - 8] = [32, -4]
    # M̂ [32, -4] = [76.8 - 3.2, 25.6 - 3.2]
    c = PD(PDSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=80.0, Kd=40.0))
    c.reset(np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(c.step(meas, ref), [73.6, 22.4], rtol=1e-13)
    # feed-forward adds M̂ q̈_d = M̂ [0.1, 0] = [0.24, 0.08]
    c = PD(PDSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=80.0, Kd=40.0, feedforward=True))
    c.reset(np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(c.step(meas, ref), [73.84, 22.48], rtol=1e-13)
    np.testing.assert_allclose(
        pd_torque(ref.q, ref.v, ref.a, meas.q, meas.v, MHAT, np.full(2, 80.0), np.full(2, 40.0)),
        [73.84, 22.48], rtol=1e-13)


def test_per_joint_gains_and_controller_saturation():
    meas, ref = _inputs()
    c = PD(PDSpec(nv=2, Mhat=np.eye(2), T=1e-3, Kp=[10.0, 20.0], Kd=[1.0, 2.0],
                  tau_limit=[3.0, 100.0]))
    c.reset(np.zeros(2), np.zeros(2))
    # U = [1*(-0.2) + 10*0.5, 2*0.1 + 20*(-0.1)] = [4.8, -1.8]; joint 1 clipped at 3
    np.testing.assert_allclose(c.step(meas, ref), [3.0, -1.8], rtol=1e-13)
    assert isinstance(c, Controller)
    assert c.disturbance_estimate is None and c.ideal_gain is None and c.acceleration is None


def test_spec_validation_and_protocol_errors():
    with pytest.raises(ConfigError, match="Kp"):
        PDSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=-1.0, Kd=1.0)
    with pytest.raises(ShapeError, match="Kd"):
        PDSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=1.0, Kd=[1.0, 2.0, 3.0])
    with pytest.raises(ConfigError, match="positive-definite"):
        PDSpec(nv=2, Mhat=[[1.0, 2.0], [2.0, 1.0]], T=1e-3, Kp=1.0, Kd=1.0)
    with pytest.raises(ConfigError, match="T"):
        PDSpec(nv=2, Mhat=MHAT, T=0.0, Kp=1.0, Kd=1.0)
    with pytest.raises(ConfigError, match="feedforward"):
        PDSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=1.0, Kd=1.0, feedforward="yes")
    c = PD(PDSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=1.0, Kd=1.0))
    meas, ref = _inputs()
    with pytest.raises(SimulationError, match="reset"):
        c.step(meas, ref)
    with pytest.raises(ShapeError, match="q0"):
        c.reset(np.zeros(3), np.zeros(3))


def test_to_dict_is_json_ready():
    import json

    d = PDSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=80.0, Kd=40.0, tau_limit=np.inf).to_dict()
    assert d["name"] == "pd" and d["paper_eq"] == "eq. (4)-(5)"
    assert d["Kp"] == [80.0, 80.0] and d["tau_limit"] == ["inf", "inf"]
    json.dumps(d)
