"""STD DOB, eq. (17)-(18): hand-computed values, the order of K and M̂, the accumulator
(the sum of its increments; the damping kept out of it), saturation, and a closed loop."""

from __future__ import annotations

import numpy as np
import pytest

from tddob.controllers import Controller, Measurement, ReferenceSample
from tddob.controllers.std_dob import STDDOB, STDDOBSpec, std_dob_torque
from tddob.errors import ConfigError

MHAT = np.array([[2.4, 0.8], [0.8, 0.8]])  # the paper's eq. (24)


def _inputs():
    ref = ReferenceSample(np.array([1.0, 0.0]), np.array([0.0, 0.0]), np.array([5.0, 5.0]))
    meas = Measurement(0.0, np.array([0.5, 0.1]), np.array([0.2, -0.1]))
    return meas, ref


def test_hand_computed_scalar_and_per_joint_K_both_sides():
    meas, ref = _inputs()
    # Ū_s = Kd ė + Kp e = [32, -4] (q̈_d is not used); M̂ Ū_s = [73.6, 22.4]
    c = STDDOB(STDDOBSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=80.0, Kd=40.0))
    assert c.acceleration is None and isinstance(c, Controller)
    c.reset(np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(c.step(meas, ref), [73.6, 22.4], rtol=1e-13)
    c.commit(np.array([1.0, 2.0]))
    np.testing.assert_allclose(c.step(meas, ref), [74.6, 24.4], rtol=1e-13)
    np.testing.assert_allclose(c.disturbance_estimate, [1.0, 2.0])
    # K = [2, 3], K M̂ (rows scaled, eq. 17/20): [2*73.6, 3*22.4]
    c = STDDOB(STDDOBSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=80.0, Kd=40.0, K=[2.0, 3.0]))
    c.reset(np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(c.step(meas, ref), [147.2, 67.2], rtol=1e-13)
    # M̂ K (columns scaled): M̂ [64, -12] = [153.6 - 9.6, 51.2 - 9.6]
    c = STDDOB(STDDOBSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=80.0, Kd=40.0, K=[2.0, 3.0],
                          K_side="right"))
    c.reset(np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(c.step(meas, ref), [144.0, 41.6], rtol=1e-13)
    # damping D = [10, 20]: tau = s - D q̇ = [73.6 - 2, 22.4 + 2]
    c = STDDOB(STDDOBSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=80.0, Kd=40.0, D=[10.0, 20.0]))
    c.reset(np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(c.step(meas, ref), [71.6, 24.4], rtol=1e-13)
    assert c.spec.to_dict()["damping_not_in_paper"] is True


@pytest.mark.parametrize("D", [0.0, [3.0, 7.0]])
def test_accumulator_is_the_sum_of_its_increments_and_excludes_damping(D):
    rng = np.random.default_rng(1)
    K = np.array([2.0, 3.0])
    c = STDDOB(STDDOBSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=[80.0, 60.0], Kd=[40.0, 20.0], K=K, D=D))
    c.reset(np.zeros(2), np.zeros(2))
    total = np.zeros(2)
    for _ in range(30):
        meas = Measurement(0.0, rng.normal(size=2), rng.normal(size=2))
        ref = ReferenceSample(rng.normal(size=2), rng.normal(size=2), rng.normal(size=2))
        tau = c.step(meas, ref).copy()
        e, de = ref.q - meas.q, ref.v - meas.v
        total += K * (MHAT @ (np.array([40.0, 20.0]) * de + np.array([80.0, 60.0]) * e))
        np.testing.assert_allclose(tau, total - np.asarray(D) * meas.v, rtol=1e-12, atol=1e-12)
        c.commit(tau)
        np.testing.assert_allclose(c.accumulator, total, rtol=1e-12, atol=1e-12)


def test_saturation_accumulator_restarts_from_the_applied_torque():
    meas, ref = _inputs()
    D = np.array([10.0, 20.0])
    c = STDDOB(STDDOBSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=80.0, Kd=40.0, D=D))
    c.reset(np.zeros(2), np.zeros(2))
    tau = c.step(meas, ref).copy()
    applied = np.clip(tau, -5.0, 5.0)
    c.commit(applied)
    # s(t - T) = tau_applied + D q̇(t - T): the damping part is put back, not wound up
    np.testing.assert_allclose(c.accumulator, applied + D * meas.v, rtol=1e-13)
    s_prev = applied + D * meas.v
    expect, _ = std_dob_torque(ref.q, ref.v, meas.q, meas.v, s_prev, MHAT, np.full(2, 80.0),
                               np.full(2, 40.0), np.ones(2), D)
    np.testing.assert_allclose(c.step(meas, ref), expect, rtol=1e-13)


def _std_map(m, k, Kp, Kd, D, T):
    """Independent derivation: one joint, plant m q̈ = tau (exact under the hold), q_d = 0,
    tau_k = s_k - D v_k, s_k = s_{k-1} + k m (-Kp q_k - Kd v_k); state x = [q, v, s_prev]."""
    S = np.array([-k * m * Kp, -k * m * Kd, 1.0])
    a = (S - np.array([0.0, D, 0.0])) / m
    return np.array([np.array([1.0, T, 0.0]) + T**2 / 2 * a, np.array([0.0, 1.0, 0.0]) + T * a, S])


def _run_std(D, h, n, T=1e-3, K=2.0):
    M = np.diag([2.4, 0.8])  # M̂ = M, diagonal: the joints decouple
    c = STDDOB(STDDOBSpec(nv=2, Mhat=M, T=T, Kp=80.0, Kd=40.0, K=K, D=D))
    q, v = np.array([0.5, -0.3]), np.zeros(2)
    ref = ReferenceSample(np.zeros(2), np.zeros(2), np.zeros(2))
    c.reset(q, v)
    qs = []
    for k in range(n):
        tau = c.step(Measurement(k * T, q, v), ref).copy()
        c.commit(tau)
        a = np.linalg.solve(M, tau - h)
        qs.append(q)
        q, v = q + T * v + 0.5 * T**2 * a, v + T * a
    return np.array(qs), c


def test_closed_loop_is_the_derived_map_unstable_undamped_stable_with_damping():
    # Without plant damping the STD DOB loop is m s^3 + D s^2 + (k m Kd/T) s + k m Kp/T ~ 0
    # (continuous approximation): Routh needs D Kd > m Kp. D = 0: a slowly growing
    # oscillation (rate ~ +Kp/(2 Kd) = 1/s); D = 4 m: D Kd = 160 m > 80 m, stable. The
    # controller in closed loop reproduces the exact discrete map, whose radius agrees.
    m, T = np.array([2.4, 0.8]), 1e-3
    for D, unstable in ((np.zeros(2), True), (4.0 * m, False)):
        qs, _ = _run_std(D, np.zeros(2), 3000)
        for j in range(2):
            P = _std_map(m[j], 2.0, 80.0, 40.0, D[j], T)
            x, ref = np.array([qs[0, j], 0.0, 0.0]), []
            for _ in range(len(qs)):
                ref.append(x[0])
                x = P @ x
            np.testing.assert_allclose(qs[:, j], ref, atol=1e-9)
            assert (max(abs(np.linalg.eigvals(P))) > 1.0) == unstable
    qs, _ = _run_std(np.zeros(2), np.zeros(2), 8000)
    assert np.max(np.abs(qs[-1000:])) > 2 * np.max(np.abs(qs[1000:2000]))  # it grows


def test_closed_loop_with_damping_rejects_a_constant_disturbance():
    # the DOB property (eq. 19-21): at steady state tau(t) = tau(t - T) forces
    # Kd ė + Kp e = 0, so a constant h (a friction-like offset) leaves no steady error
    h = np.array([5.0, -3.0])
    # D = 10 m: the fast pair decays at ~ (D/m - Kp/Kd)/2 = 4/s, the slow root at Kp/Kd = 2/s
    qs, c = _run_std(10.0 * np.array([2.4, 0.8]), h, 8000)
    np.testing.assert_allclose(qs[-1], 0.0, atol=1e-5)
    np.testing.assert_allclose(c.accumulator, h, atol=1e-3)


def test_spec_validation():
    with pytest.raises(ConfigError, match="K"):
        STDDOBSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=80.0, Kd=40.0, K=0.0)
    with pytest.raises(ConfigError, match="D"):
        STDDOBSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=80.0, Kd=40.0, D=-1.0)
    with pytest.raises(ConfigError, match="K_side"):
        STDDOBSpec(nv=2, Mhat=MHAT, T=1e-3, Kp=80.0, Kd=40.0, K_side="middle")
