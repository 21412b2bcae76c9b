"""TD DOB, eq. (14)-(15): hand-computed values, the three acceleration sources, the error
dynamics against the analytic solution of ë + Kd ė + Kp e = 0, and saturation.

The plant in the closed-loop tests is a constant-inertia arm M q̈ + h = tau with a constant
h, stepped exactly under the zero-order hold (q̈ is constant over each period), so the
only approximation left is the controller's own.
"""

from __future__ import annotations

import numpy as np
import pytest

from tddob.controllers import Controller, Measurement, ReferenceSample
from tddob.controllers.td_dob import TDDOB, TDDOBSpec, td_dob_torque
from tddob.errors import ConfigError, SimulationError

MHAT = np.array([[2.4, 0.8], [0.8, 0.8]])  # the paper's eq. (24)
KP, KD = np.array([80.0, 50.0]), np.array([40.0, 30.0])


def _inputs():
    ref = ReferenceSample(np.array([1.0, 0.0]), np.array([0.0, 0.0]), np.array([0.1, 0.0]))
    meas = Measurement(0.0, np.array([0.5, 0.1]), np.array([0.2, -0.1]), np.array([0.3, 0.2]))
    return meas, ref


def _spec(**kw):
    return TDDOBSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=80.0, Kd=40.0, **kw)


def test_hand_computed_sensor_and_ideal():
    meas, ref = _inputs()
    # Ū = q̈_d + Kd ė + Kp e = [0.1 - 8 + 40, 0 + 4 - 8] = [32.1, -4]; Ū - q̈ = [31.8, -4.2]
    # M̂ (Ū - q̈) = [76.32 - 3.36, 25.44 - 3.36] = [72.96, 22.08]; + tau(t-T) = [1, 2]
    c = TDDOB(_spec())
    assert c.acceleration == "sensor" and c.ideal_gain is None and isinstance(c, Controller)
    c.reset(np.zeros(2), np.zeros(2))
    c.step(meas, ref)
    c.commit(np.array([1.0, 2.0]))
    np.testing.assert_allclose(c.step(meas, ref), [73.96, 24.08], rtol=1e-13)
    # ĥ = tau(t-T) - M̂ q̈ = [1 - 0.88, 2 - 0.4]
    np.testing.assert_allclose(c.disturbance_estimate, [0.12, 1.6], rtol=1e-12)
    np.testing.assert_allclose(
        td_dob_torque(ref.q, ref.v, ref.a, meas.q, meas.v, meas.a, np.array([1.0, 2.0]), MHAT,
                      np.full(2, 80.0), np.full(2, 40.0)), [73.96, 24.08], rtol=1e-13)
    # ideal: tau0 = M̂ Ū + tau(t-T) = [77.04 - 3.2 + 1, 25.68 - 3.2 + 2], gain M̂
    c = TDDOB(_spec(accel="ideal"))
    assert c.acceleration == "ideal"
    np.testing.assert_array_equal(c.ideal_gain, MHAT)
    c.reset(np.zeros(2), np.zeros(2))
    c.step(meas, ref)
    c.commit(np.array([1.0, 2.0]))
    np.testing.assert_allclose(c.step(meas, ref), [74.84, 24.48], rtol=1e-13)
    # the simulator applies tau0 - M̂ q̈ (unsaturated); then ĥ = tau(t-T) - M̂ q̈
    c.commit(np.array([74.84, 24.48]) - MHAT @ meas.a)
    np.testing.assert_allclose(c.disturbance_estimate, [0.12, 1.6], rtol=1e-10)
    assert "idealisation" in c.spec.to_dict()["idealisation"]


def _analytic(e0, de0, Kp, Kd, t):
    """e(t) of ë + Kd ė + Kp e = 0 (distinct real roots), per joint."""
    disc = np.sqrt(Kd**2 - 4 * Kp)
    r1, r2 = (-Kd + disc) / 2, (-Kd - disc) / 2
    c1 = (de0 - r2 * e0) / (r1 - r2)
    return c1 * np.exp(np.outer(t, r1)) + (e0 - c1) * np.exp(np.outer(t, r2))


H = np.array([3.0, -2.0])


def _run(accel, T, duration=1.0, M=MHAT, h=H):
    """Constant-inertia plant M q̈ + h = tau stepped exactly; step reference q_d."""
    c = TDDOB(TDDOBSpec(nv=2, Mhat=MHAT, T=T, Kp=KP, Kd=KD, accel=accel))
    q_d = np.array([1.355, 0.7854])
    q, v = np.array([0.7854, -0.7854]), np.zeros(2)
    ref = ReferenceSample(q_d, np.zeros(2), np.zeros(2))
    c.reset(q, v)
    a_prev = np.linalg.solve(M, -h)  # tau(-T) = 0 before the start
    n = round(duration / T)
    es, taus, accs = [], [], []
    for k in range(n):
        meas = Measurement(k * T, q.copy(), v.copy(), a_prev.copy() if accel == "sensor" else None)
        tau0 = c.step(meas, ref).copy()
        if accel == "ideal":  # close tau = tau0 - G a with the plant: (M + G) a = tau0 - h
            G = c.ideal_gain
            a = np.linalg.solve(M + G, tau0 - h)
            tau = tau0 - G @ a
        else:
            tau = tau0
            a = np.linalg.solve(M, tau - h)
        c.commit(tau)
        es.append(q_d - q)
        taus.append(tau)
        accs.append(a)
        q, v = q + T * v + 0.5 * T**2 * a, v + T * a
        a_prev = a
    return np.array(es), np.array(taus), np.array(accs)


def test_sensor_with_exact_inertia_gives_exact_sampled_pd_error_dynamics():
    # Independent derivation: with M̂ = M and a constant h, tau_k = M̂ Ū_k + h, so every joint
    # accelerates at exactly -(Kp e_k + Kd ė_k) over each period: x_{k+1} = Φ x_k with
    # Φ = [[1 - Kp T²/2, T - Kd T²/2], [-Kp T, 1 - Kd T]] (zero-order hold), decoupled.
    T = 1e-3
    e, _, _ = _run("sensor", T)
    e0 = np.array([1.355 - 0.7854, 0.7854 + 0.7854])
    for j in range(2):
        Phi = np.array([[1 - KP[j] * T**2 / 2, T - KD[j] * T**2 / 2], [-KP[j] * T, 1 - KD[j] * T]])
        x = np.array([e0[j], 0.0])
        ref = []
        for _ in range(len(e)):
            ref.append(x[0])
            x = Phi @ x
        np.testing.assert_allclose(e[:, j], ref, rtol=0, atol=1e-11)
    # and it is the analytic continuous solution up to O(T)
    t = np.arange(len(e)) * T
    err = np.max(np.abs(e - _analytic(e0, np.zeros(2), KP, KD, t)))
    assert err < 2e-2 * T / 1e-3 * np.max(e0)


@pytest.mark.parametrize("accel", ["sensor", "ideal"])
def test_error_dynamics_converge_to_the_analytic_solution_as_T_shrinks(accel):
    e0 = np.array([1.355 - 0.7854, 0.7854 + 0.7854])
    errs = []
    for T in (2e-3, 1e-3, 5e-4):
        e, _, _ = _run(accel, T, duration=0.5)
        t = np.arange(len(e)) * T
        errs.append(np.max(np.abs(e - _analytic(e0, np.zeros(2), KP, KD, t))))
    assert errs[0] < 0.05 * np.max(e0)
    # first order in T: halving T roughly halves the deviation
    assert 0.4 < errs[1] / errs[0] < 0.6 and 0.4 < errs[2] / errs[1] < 0.6


def test_ideal_loop_satisfies_eq_16_identity():
    # eq. (16): ë + Kd ė + Kp e = M̂^-1 (tau(t) - tau(t-T)) at every sample, ë = q̈_d - q̈
    T = 1e-3
    e, tau, a = _run("ideal", T, duration=0.2)
    # ė = v_d - v = -v, with v_k the sum of the held accelerations (v0 = 0)
    v = np.vstack([np.zeros(2), np.cumsum(a[:-1] * T, axis=0)])
    lhs = -a + KD * (-v) + KP * e
    tau_prev = np.vstack([np.zeros(2), tau[:-1]])
    rhs = np.linalg.solve(MHAT, (tau - tau_prev).T).T
    np.testing.assert_allclose(lhs, rhs, rtol=1e-9, atol=1e-8)


def test_saturation_delayed_torque_is_the_applied_one():
    meas, ref = _inputs()
    c = TDDOB(_spec())
    c.reset(np.zeros(2), np.zeros(2))
    tau = c.step(meas, ref).copy()
    applied = np.clip(tau, -5.0, 5.0)
    assert not np.allclose(applied, tau)
    c.commit(applied)
    expect = td_dob_torque(ref.q, ref.v, ref.a, meas.q, meas.v, meas.a, applied, MHAT,
                           np.full(2, 80.0), np.full(2, 40.0))
    np.testing.assert_allclose(c.step(meas, ref), expect, rtol=1e-13)
    # the controller's own limit clips its command
    c = TDDOB(_spec(tau_limit=[10.0, 1.0]))
    c.reset(np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(c.step(meas, ref), [10.0, 1.0])


@pytest.mark.parametrize("cutoff", [None, 150.0])
def test_estimated_velocity_backward_difference_with_exact_lowpass(cutoff):
    # v = c t from t = 0 (v0 = 0): x_k = (v_k - v_{k-1})/T = c for k >= 1, x_0 = 0. The
    # exactly discretised wc/(s + wc) of a step in acceleration at t = 0 is
    # c (1 - exp(-wc t_k)): the continuous filter's own response, sampled.
    T, cacc = 1e-3, np.array([2.0, -1.0])
    c = TDDOB(_spec(accel="estimated", accel_cutoff=cutoff))
    assert c.acceleration is None
    c.reset(np.zeros(2), np.zeros(2))
    ref = ReferenceSample(np.zeros(2), np.zeros(2), np.zeros(2))
    for k in range(50):
        t = k * T
        c.step(Measurement(t, 0.5 * cacc * t**2, cacc * t), ref)
        c.commit(np.zeros(2))
        a_est = -np.linalg.solve(MHAT, c.disturbance_estimate)  # ĥ = 0 - M̂ a_est
        expect = cacc * (1 - np.exp(-cutoff * t)) if cutoff else (cacc if k else 0 * cacc)
        np.testing.assert_allclose(a_est, expect, rtol=1e-9, atol=1e-9)


def test_estimated_position_second_difference():
    # q = c t²/2 from rest at t = 0, unfiltered: x_0 = 0, x_1 = c/2 (straddles t = 0), x_k = c
    T, cacc = 1e-3, np.array([2.0, -1.0])
    c = TDDOB(_spec(accel="estimated", estimator="position", accel_cutoff=None))
    c.reset(np.zeros(2), np.zeros(2))
    ref = ReferenceSample(np.zeros(2), np.zeros(2), np.zeros(2))
    got = []
    for k in range(5):
        t = k * T
        c.step(Measurement(t, 0.5 * cacc * t**2, cacc * t), ref)
        c.commit(np.zeros(2))
        got.append(-np.linalg.solve(MHAT, c.disturbance_estimate))
    np.testing.assert_allclose(got, [0 * cacc, cacc / 2, cacc, cacc, cacc], atol=1e-7)
    # with reset at a moving state (v0 != 0) and constant velocity, the estimate stays 0
    c.reset(np.zeros(2), np.array([1.0, 2.0]))
    for k in range(3):
        t = k * T
        c.step(Measurement(t, np.array([1.0, 2.0]) * t, np.array([1.0, 2.0])), ref)
        c.commit(np.zeros(2))
        np.testing.assert_allclose(c.disturbance_estimate, 0.0, atol=1e-9)


def test_spec_validation_and_protocol_errors():
    with pytest.raises(ConfigError, match="accel"):
        _spec(accel="magic")
    with pytest.raises(ConfigError, match="tau_limit"):
        _spec(accel="ideal", tau_limit=10.0)
    with pytest.raises(ConfigError, match="accel_cutoff"):
        _spec(accel="estimated", accel_cutoff=0.0)
    meas, ref = _inputs()
    c = TDDOB(_spec())
    c.reset(np.zeros(2), np.zeros(2))
    c.step(meas, ref)
    with pytest.raises(SimulationError, match="commit"):
        c.step(meas, ref)
    c.commit(np.zeros(2))
    with pytest.raises(SimulationError, match="measurement.a"):
        c.step(Measurement(0.0, meas.q, meas.v), ref)


def test_closed_loop_on_two_link_with_friction_beats_pd():
    # the paper's scenario (Sec. V: friction 5 sgn(q̇) + 3 q̇, M̂ of eq. 24, Kp 80, Kd 40) run
    # by the simulator. The causal ("sensor") TD DOB needs a M̂ meeting the TDE condition
    # (the paper's M̂ does not: it diverges), so it runs with 0.5 M̂; "ideal" with M̂ itself.
    from tddob.controllers import build
    from tddob.loop import simulate
    from tddob.model.robot import Robot
    from tddob.plant import Friction, Plant
    from tddob.references import Step

    plant = Plant(Robot.from_name("two_link"), friction=Friction(Fc=5.0, Fv=3.0))
    q_d = np.array([1.355, 0.7854])
    final = {}
    for key, name, Mhat, kw in [("pd", "pd", MHAT, {}), ("sensor", "tddob", 0.5 * MHAT, {}),
                                ("ideal", "tddob", MHAT, {"accel": "ideal"})]:
        c = build(name, nv=2, Mhat=Mhat, T=1e-3, Kp=80.0, Kd=40.0, **kw)
        res = simulate(plant, c, Step(q_d), T=1e-3, duration=3.0, q0=np.array([0.7854, -0.7854]),
                       v0=np.zeros(2), seed=0)
        assert res.success, res.message
        final[key] = np.max(np.abs(q_d - res.theta[-200:]))
        if name == "tddob":
            assert res.d_hat is not None and np.all(np.isfinite(res.d_hat))
    assert final["sensor"] < 0.2 * final["pd"] and final["ideal"] < 0.2 * final["pd"]
