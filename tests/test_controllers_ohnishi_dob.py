"""Ohnishi DOB (velocity form, first-order Q-filter): hand-computed update, causality, and
convergence to a constant disturbance at the Q-filter's rate exp(-g t)."""

from __future__ import annotations

import numpy as np
import pytest

from tddob.controllers import Controller, Measurement, ReferenceSample
from tddob.controllers.ohnishi_dob import OhnishiDOB, OhnishiDOBSpec, dob_update
from tddob.errors import ConfigError

MHAT = np.array([[2.4, 0.8], [0.8, 0.8]])  # the paper's eq. (24)


def test_hand_computed_update_and_torque():
    T, g = 1e-3, 100.0
    c = OhnishiDOB(OhnishiDOBSpec(nv=2, Mhat=MHAT, T=T, Kp=80.0, Kd=40.0, g=g))
    assert c.acceleration is None and c.ideal_gain is None and isinstance(c, Controller)
    c.reset(np.zeros(2), np.zeros(2))
    ref = ReferenceSample(np.array([1.0, 0.0]), np.zeros(2), np.array([0.1, 0.0]))
    c.step(Measurement(0.0, np.zeros(2), np.zeros(2)), ref)
    np.testing.assert_allclose(c.disturbance_estimate, 0.0)  # d̂_0 = 0 (rest before t = 0)
    c.commit(np.array([10.0, 4.0]))
    # d̂_1 = (1 - α)(tau_0 - M̂ (v_1 - v_0)/T), α = exp(-0.1); v_1 = [0.001, 0.002]
    # M̂ [1, 2] = [4.0, 2.4]  ->  u = [6.0, 1.6]
    v1 = np.array([0.001, 0.002])
    tau = c.step(Measurement(T, np.zeros(2), v1), ref).copy()
    d1 = (1 - np.exp(-0.1)) * np.array([6.0, 1.6])
    np.testing.assert_allclose(c.disturbance_estimate, d1, rtol=1e-12)
    np.testing.assert_allclose(dob_update(np.zeros(2), np.array([10.0, 4.0]), v1, np.zeros(2),
                                          MHAT, np.full(2, g), T), d1, rtol=1e-12)
    # Ū = q̈_d + Kd ė + Kp e = [0.1 - 0.04 + 80, -0.08]; tau = M̂ Ū + d̂_1
    U = np.array([0.1 - 40 * 0.001 + 80.0, -40 * 0.002])
    np.testing.assert_allclose(tau, MHAT @ U + d1, rtol=1e-12)


@pytest.mark.parametrize("g", [50.0, [30.0, 200.0]])
def test_estimate_converges_to_a_constant_disturbance_at_the_q_filter_rate(g):
    # Exact plant M q̈ + d = tau with M = M̂, d constant, zero-order hold: over every period
    # tau - M̂ q̈ = d exactly, so the exactly discretised Q-filter gives d̂_k = d (1 - e^{-g t_k}),
    # the continuous first-order response sampled (independent of the control law).
    T, d = 1e-3, np.array([5.0, -3.0])
    gv = np.broadcast_to(np.asarray(g, dtype=float), (2,))
    c = OhnishiDOB(OhnishiDOBSpec(nv=2, Mhat=MHAT, T=T, Kp=80.0, Kd=40.0, g=g))
    q, v = np.array([0.7854, -0.7854]), np.zeros(2)
    ref = ReferenceSample(np.array([1.355, 0.7854]), np.zeros(2), np.zeros(2))
    c.reset(q, v)
    for k in range(600):
        tau = c.step(Measurement(k * T, q, v), ref).copy()
        np.testing.assert_allclose(c.disturbance_estimate, d * (1 - np.exp(-gv * k * T)),
                                   rtol=1e-9, atol=1e-9)
        c.commit(tau)
        a = np.linalg.solve(MHAT, tau - d)
        q, v = q + T * v + 0.5 * T**2 * a, v + T * a


def test_estimate_uses_the_applied_torque():
    T = 1e-3
    c = OhnishiDOB(OhnishiDOBSpec(nv=2, Mhat=MHAT, T=T, Kp=80.0, Kd=40.0, g=100.0))
    c.reset(np.zeros(2), np.zeros(2))
    ref = ReferenceSample(np.ones(2), np.zeros(2), np.zeros(2))
    tau = c.step(Measurement(0.0, np.zeros(2), np.zeros(2)), ref).copy()
    applied = np.clip(tau, -1.0, 1.0)
    c.commit(applied)
    c.step(Measurement(T, np.zeros(2), np.zeros(2)), ref)
    np.testing.assert_allclose(c.disturbance_estimate, (1 - np.exp(-0.1)) * applied, rtol=1e-12)


def test_spec_validation():
    with pytest.raises(ConfigError, match="g"):
        OhnishiDOBSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=80.0, Kd=40.0, g=0.0)
    d = OhnishiDOBSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=80.0, Kd=40.0).to_dict()
    assert d["name"] == "dob" and d["g"] == [100.0, 100.0]
