"""References: values, derivatives (checked by finite differences), limits."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from tddob.errors import ConfigError, ReferenceLimitError, ShapeError
from tddob.references import (
    Quintic,
    ReferenceLimitWarning,
    Sinusoid,
    Step,
    Trapezoidal,
    WaypointSpline,
    new_sample,
)


def _sampled(ref, t):
    out = new_sample(ref.nv)
    rows = []
    for ti in t:
        ref.sample(float(ti), out)
        rows.append(np.concatenate([out.q, out.v, out.a]))
    a = np.array(rows)
    n = ref.nv
    return a[:, :n], a[:, n:2 * n], a[:, 2 * n:]


def _check_derivatives(ref, t0, t1, rtol=1e-4):
    """v = dq/dt and a = dv/dt by central differences (independent of the formulas)."""
    t = np.linspace(t0, t1, 2001)
    q, v, a = _sampled(ref, t)
    dt = t[1] - t[0]
    dq = (q[2:] - q[:-2]) / (2 * dt)
    dv = (v[2:] - v[:-2]) / (2 * dt)
    scale_v, scale_a = np.max(np.abs(v)) + 1e-12, np.max(np.abs(a)) + 1e-12
    assert np.max(np.abs(dq - v[1:-1])) <= rtol * 10 * scale_v
    return dv, a[1:-1], scale_a


def test_sample_matches_evaluate():
    refs = [Step([1.0, 2.0]), Quintic([0, 0], [1, -1], 2.0, t0=0.5),
            Trapezoidal([0, 0], [1, -2], 1.0, 2.0), Sinusoid([0, 1], 0.3, [1.0, 2.0]),
            WaypointSpline([0, 1, 3], [[0, 0], [1, 2], [0, 1]])]
    t = np.linspace(0, 4, 97)
    for ref in refs:
        for got, want in zip(_sampled(ref, t), ref.evaluate(t), strict=True):
            np.testing.assert_allclose(got, want, atol=1e-12)


def test_step():
    ref = Step([0.7854, -0.7854], [1.355, 0.7854], t0=0.5)
    q, v, a = ref.evaluate([0.0, 0.49, 0.5, 3.0])
    np.testing.assert_array_equal(q[:2], [[0.7854, -0.7854]] * 2)
    np.testing.assert_array_equal(q[2:], [[1.355, 0.7854]] * 2)
    assert not v.any() and not a.any()
    with pytest.raises(ConfigError, match="q_initial"):
        Step([1.0], t0=1.0)


def test_quintic_endpoints_and_derivatives():
    ref = Quintic([0.0, 1.0], [1.0, -1.0], 2.0, t0=0.5)
    q, v, a = ref.evaluate([0.0, 0.5, 1.5, 2.5, 4.0])
    np.testing.assert_allclose(q[[0, 1]], [[0, 1]] * 2)
    np.testing.assert_allclose(q[2], [0.5, 0.0])  # s(1/2) = 1/2 by symmetry
    np.testing.assert_allclose(q[[3, 4]], [[1, -1]] * 2)
    np.testing.assert_allclose(v[[0, 1, 3, 4]], 0, atol=1e-12)
    np.testing.assert_allclose(a[[1, 3]], 0, atol=1e-12)
    dv, a_mid, scale = _check_derivatives(ref, 0.5, 2.5)
    assert np.max(np.abs(dv - a_mid)) <= 1e-3 * scale


def test_trapezoidal_profile():
    # one joint, distance 1, v_max 1, a_max 2: accelerate 0.5 s (covers 0.25), cruise 0.5 s
    # (covers 0.5), brake 0.5 s: total 1.5 s (hand derivation)
    ref = Trapezoidal([0.0], [1.0], v_max=1.0, a_max=2.0)
    assert ref.t_accel == pytest.approx(0.5)
    assert ref.t_cruise == pytest.approx(0.5)
    assert ref.duration == pytest.approx(1.5)
    q, v, a = ref.evaluate(np.linspace(0, 2, 401))
    assert np.max(np.abs(v)) <= 1.0 + 1e-12
    assert np.max(np.abs(a)) <= 2.0 + 1e-12
    np.testing.assert_allclose(ref.evaluate([0.75])[0], [[0.5]])
    np.testing.assert_allclose(ref.evaluate([0.75])[2], [[0.0]])  # cruise: no acceleration
    np.testing.assert_allclose(q[-1], [1.0])
    _check_derivatives(ref, 0.0, 1.5)


def test_trapezoidal_triangular_and_synchronised():
    # distance 1, a_max 1, v_max 10: never cruises, t_accel = sqrt(1/1) = 1, total 2
    tri = Trapezoidal([0.0], [1.0], v_max=10.0, a_max=1.0)
    assert tri.t_cruise == 0.0 and tri.duration == pytest.approx(2.0)
    both = Trapezoidal([0.0, 0.0], [1.0, -2.0], v_max=1.0, a_max=100.0)
    q, v, _ = both.evaluate(np.linspace(0, both.duration, 50))
    np.testing.assert_allclose(q[:, 1], -2.0 * q[:, 0])  # one straight line in joint space
    assert np.max(np.abs(v)) <= 1.0 + 1e-12


def test_sinusoid_derivatives():
    ref = Sinusoid([0.1, 0.2], [0.5, 0.1], [1.0, 3.0], phase=[0.0, 1.0])
    dv, a_mid, scale = _check_derivatives(ref, 0.0, 1.0)
    assert np.max(np.abs(dv - a_mid)) <= 1e-3 * scale


def test_waypoint_spline():
    times = [0.0, 1.0, 2.5]
    pts = [[0.0, 0.0], [1.0, 0.5], [0.2, -0.3]]
    ref = WaypointSpline(times, pts)
    q, v, _ = ref.evaluate(times)
    np.testing.assert_allclose(q, pts, atol=1e-12)
    np.testing.assert_allclose(v[[0, -1]], 0.0, atol=1e-12)  # clamped ends
    dv, a_mid, scale = _check_derivatives(ref, 0.0, 2.5)
    assert np.max(np.abs(dv - a_mid)) <= 2e-3 * scale
    with pytest.raises(ConfigError, match="times"):
        WaypointSpline([0.0, 0.0], pts[:2])
    with pytest.raises(ShapeError, match="points"):
        WaypointSpline(times, pts[:2])


def test_check_limits(two_link):
    assert Step([1.355, 0.7854]).check(two_link) == []
    bad = Step([4.0, 0.0])  # two_link.urdf limits are +-3.14159
    with pytest.raises(ReferenceLimitError, match="joint1"):
        bad.check(two_link)
    with pytest.warns(ReferenceLimitWarning, match="upper limit"):
        bad.check(two_link, on_violation="warn")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(bad.check(two_link, on_violation="ignore")) == 1
    fast = Sinusoid([0.0, 0.0], 1.0, 5.0)  # peak speed 2 pi 5 = 31 rad/s > 10 rad/s
    with pytest.raises(ReferenceLimitError, match="velocity"):
        fast.check(two_link)
    with pytest.raises(ShapeError, match="joints"):
        Step([0.0]).check(two_link)


def test_a_repeated_check_says_the_same_and_sees_the_limits_change():
    """Reference.check remembers its answer per (reference content, limits): asked again it
    raises and warns as the first time; equal references share it; a model whose limits
    were edited in place, or another reference, is checked anew."""
    from tddob.model.robot import Robot

    robot = Robot.from_name("two_link")  # our own: its model is edited below
    bad = Step([4.0, 0.0])
    for _ in range(2):
        with pytest.raises(ReferenceLimitError, match="joint1"):
            bad.check(robot)
        with pytest.warns(ReferenceLimitWarning, match="upper limit"):
            bad.check(robot, on_violation="warn")
    assert Step([4.0, 0.0]).check(robot, on_violation="ignore") == \
        bad.check(robot, on_violation="ignore")
    bad.check(robot, on_violation="ignore").append("a caller's own list")
    assert len(bad.check(robot, on_violation="ignore")) == 1
    hi = robot.model.upperPositionLimit.copy()
    hi[0] = 5.0
    robot.model.upperPositionLimit = hi
    assert bad.check(robot) == []
    assert len(Step([4.0, 6.0]).check(robot, on_violation="ignore")) == 1


def test_one_argument_order_q_start_q_goal_and_the_old_spellings_warn():
    """Step, Quintic and Trapezoidal take (q_start, q_goal, ...), like a Scenario; Step(q)
    holds q. The old Step(q_final, t0, q_initial) and the q_final= / q_initial= / q0= /
    q1= keywords give the same reference with a DeprecationWarning."""
    qs, qg = [0.7854, -0.7854], [1.355, 0.7854]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new spellings do not warn
        new = Step(qs, qg, t0=0.5)
        hold = Step(qg)
        quin = Quintic(qs, qg, 2.0, t0=0.5)
        kw = Quintic(q_start=qs, q_goal=qg, duration=2.0, t0=0.5)
        trap = Trapezoidal(qs, qg, 1.0, 2.0)
    np.testing.assert_array_equal(new.q_start, qs)
    np.testing.assert_array_equal(new.q_goal, qg)
    np.testing.assert_array_equal(hold.q_start, qg)
    assert quin.to_dict() == kw.to_dict() and list(trap.q_goal) == qg
    for old in (lambda: Step(qg, 0.5, qs), lambda: Step(qg, t0=0.5, q_initial=qs),
                lambda: Step(q_final=qg, q_initial=qs, t0=0.5)):
        with pytest.warns(DeprecationWarning, match=r"Step\(q_start, q_goal"):
            assert old().to_dict() == new.to_dict()
    with pytest.warns(DeprecationWarning, match="Quintic"):
        assert Quintic(q0=qs, q1=qg, duration=2.0, t0=0.5).to_dict() == quin.to_dict()
    with pytest.warns(DeprecationWarning, match="Trapezoidal"):
        assert Trapezoidal(q0=qs, q1=qg, v_max=1.0, a_max=2.0).to_dict() == trap.to_dict()
    with pytest.raises(ConfigError, match="q_goal"):
        Step()
