"""The sampled-data loop: physics checks, timing (ZOH), the protocol, divergence, seeding."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from tddob.errors import ConfigError, ShapeError
from tddob.loop import simulate
from tddob.model.robot import Robot
from tddob.plant import Friction, Plant, Sensors, StepDisturbance
from tddob.references import Quintic, Step

LOOP = {True: "fused", False: "reference"}  # the strategies the equality tests compare

PAPER_Q0 = [0.7854, -0.7854]
PAPER_QD = [1.355, 0.7854]
MHAT = [[2.4, 0.8], [0.8, 0.8]]  # eq. (24)

PENDULUM = """<?xml version="1.0"?>
<robot name="pendulum">
  <link name="base"/>
  <joint name="hinge" type="revolute">
    <parent link="base"/><child link="bob"/><axis xyz="0 1 0"/>
    <limit lower="-3.14" upper="3.14" effort="100" velocity="100"/>
  </joint>
  <link name="bob">
    <inertial><origin xyz="0 0 -0.5"/><mass value="1.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
</robot>"""


class Zero:
    """No control: tau = 0."""

    acceleration = None
    ideal_gain = None
    disturbance_estimate = None

    def __init__(self, nv):
        self.nv = nv
        self.out = np.zeros(nv)

    def reset(self, q0, v0):
        pass

    def step(self, meas, ref):
        return self.out

    def commit(self, tau):
        pass


class Recorder:
    """PD that records what it is given and what is committed (protocol checks)."""

    ideal_gain = None

    def __init__(self, nv, acceleration=None):
        self.nv = nv
        self.acceleration = acceleration
        self.Mhat = np.asarray(MHAT)
        self.times, self.meas_a, self.committed = [], [], []
        self.disturbance_estimate = None

    def reset(self, q0, v0):
        self.times.clear()

    def step(self, meas, ref):
        self.times.append(meas.t)
        self.meas_a.append(None if meas.a is None else meas.a.copy())
        return self.Mhat @ (40.0 * (ref.v - meas.v) + 80.0 * (ref.q - meas.q))

    def commit(self, tau):
        self.committed.append(tau.copy())
        self.disturbance_estimate = 0.5 * tau  # anything, to exercise the d_hat log


class IdealTD:
    """TD DOB with the "ideal" acceleration: tau = Mhat U + tau(t - T) - Mhat a (eq. 14)."""

    acceleration = "ideal"
    disturbance_estimate = None

    def __init__(self):
        self.nv = 2
        self.Mhat = np.asarray(MHAT)
        self.tau0 = []

    @property
    def ideal_gain(self):
        return self.Mhat

    def reset(self, q0, v0):
        self.prev = np.zeros(2)

    def step(self, meas, ref):
        assert meas.a is None
        U = ref.a + 40.0 * (ref.v - meas.v) + 80.0 * (ref.q - meas.q)
        tau0 = self.Mhat @ U + self.prev
        self.tau0.append(tau0.copy())
        return tau0

    def commit(self, tau):
        self.prev = tau.copy()


def _no_gravity(robot):
    model = pin.Model(robot.model)
    model.gravity = pin.Motion.Zero()
    return Robot(model, name=robot.name, source=robot.source, variant="no gravity")


def _kinetic(robot, res):
    return np.array([0.5 * v @ robot.mass_matrix(q) @ v for q, v in zip(res.q, res.v,
                                                                          strict=True)])


def test_kinetic_energy_conserved_without_gravity_friction_control(two_link):
    robot = _no_gravity(two_link)
    ref = Step([0.3, 0.2])
    kw = dict(T=1e-3, duration=2.0, q0=[0.3, 0.2], v0=[1.5, -2.0], check_reference="ignore")
    rk4 = simulate(Plant(robot), Zero(2), ref, integrator="rk4", **kw)
    E = _kinetic(robot, rk4)
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-9  # RK4, h = 1 ms: O(h^4) per unit time
    # semi-implicit Euler: bounded O(h) energy error, shrinking with the sub-step
    errs = []
    for substeps in (1, 4):
        eu = simulate(Plant(robot), Zero(2), ref, substeps=substeps, **kw)
        Ee = _kinetic(robot, eu)
        errs.append(np.max(np.abs(Ee - Ee[0])) / Ee[0])
    assert errs[0] < 1e-2 and errs[1] < errs[0] / 3


def test_energy_never_increases_with_viscous_friction(two_link):
    robot = _no_gravity(two_link)
    plant = Plant(robot, friction=Friction(Fc=0.0, Fv=0.5))
    res = simulate(plant, Zero(2), Step([0.3, 0.2]), T=1e-3, duration=2.0, q0=[0.3, 0.2],
                   v0=[1.5, -2.0], integrator="rk4", check_reference="ignore")
    E = _kinetic(robot, res)
    assert np.all(np.diff(E) <= 1e-12 * E[0])
    assert E[-1] < 0.5 * E[0]  # and it really dissipates


def test_pendulum_small_angle_period():
    robot = Robot.from_urdf(PENDULUM)
    l, g = 0.5, 9.81
    period = 2 * math.pi * math.sqrt(l / g)  # analytic small-angle period
    res = simulate(Plant(robot), Zero(1), Step([0.0]), T=1e-3, duration=5 * period,
                   q0=[0.01], v0=[0.0], integrator="rk4")
    x, t = res.theta[:, 0], res.t
    i = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))  # upward zero crossings
    crossings = t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])
    measured = np.mean(np.diff(crossings))
    assert measured == pytest.approx(period, rel=2e-4)  # amplitude correction ~ 6e-6


def test_torque_held_over_each_period(two_link):
    """Re-integrate each period by hand with the logged torque held: the next state matches."""
    plant = Plant(two_link, friction=Friction.paper())
    ctrl = Recorder(2)
    T, sub = 2e-3, 5
    res = simulate(plant, ctrl, Step(PAPER_QD), T=T, duration=0.2, q0=PAPER_Q0, v0=[0, 0],
                   substeps=sub)
    # the controller is evaluated exactly once per sampling instant, at t_k = k T
    np.testing.assert_allclose(ctrl.times, np.arange(len(res)) * T, atol=1e-15)
    np.testing.assert_array_equal(np.array(ctrl.committed), res.tau_applied)
    m, d = two_link.model, two_link.model.createData()
    h = T / sub
    for k in range(0, len(res) - 1, 7):
        q, v = res.q[k].copy(), res.v[k].copy()
        for _ in range(sub):
            f = 5 * np.sign(v) + 3 * v
            v = v + h * pin.aba(m, d, q, v, res.tau_applied[k] - f)
            q = q + h * v
        np.testing.assert_allclose(q, res.q[k + 1], atol=1e-12)
        np.testing.assert_allclose(v, res.v[k + 1], atol=1e-11)


def test_converges_as_substeps_grow(two_link):
    plant = Plant(two_link, disturbance=StepDisturbance([2.0, -1.0], t0=0.1))
    ref = Quintic(PAPER_Q0, PAPER_QD, 0.5)

    def final(substeps, integrator="euler"):
        r = simulate(plant, Recorder(2), ref, T=2e-3, duration=0.5, substeps=substeps,
                     integrator=integrator)
        return np.concatenate([r.theta[-1], r.v[-1]])

    exact = final(16, "rk4")
    errs = [np.max(np.abs(final(s) - exact)) for s in (1, 2, 4, 8)]
    assert all(b < a for a, b in zip(errs, errs[1:], strict=False))
    assert errs[0] / errs[-1] > 4  # first order: about 8 from 1 to 8 sub-steps


def test_divergence_is_reported_with_its_time(two_link):
    ctrl = Recorder(2)
    ctrl.Mhat = 1e4 * np.asarray(MHAT)  # absurd gains: the sampled loop explodes
    res = simulate(Plant(two_link, tau_limit=None), ctrl, Step(PAPER_QD), T=1e-3,
                   duration=1.0, q0=PAPER_Q0, v0=[0, 0])
    assert not res.success
    assert res.diverged_at is not None and 0 < res.diverged_at < 1.0
    assert f"t = {res.diverged_at:.6g} s" in res.message
    assert len(res) >= 1 and res.t[-1] < res.diverged_at
    for name in ("q", "theta", "v", "a", "tau_cmd", "tau_applied", "friction"):
        assert np.all(np.isfinite(getattr(res, name)))
    assert res.d_hat is not None and np.all(np.isfinite(res.d_hat))


def test_divergence_by_velocity_bound(two_link):
    res = simulate(Plant(two_link), Zero(2), Step(PAPER_QD), T=1e-3, duration=2.0,
                   q0=[0.0, 0.0], v0=[0, 0], v_bound=1.0)  # falls under gravity
    assert not res.success and "v_bound" in res.message
    assert np.max(np.abs(res.v)) <= 1.0
    assert res.diverged_at == pytest.approx(res.t[-1] + 1e-3)


def test_ideal_acceleration_loop_is_solved(two_link):
    plant = Plant(two_link, friction=Friction.paper(), disturbance=StepDisturbance([3.0, 1.0]))
    ctrl = IdealTD()
    res = simulate(plant, ctrl, Quintic(PAPER_Q0, PAPER_QD, 1.0), T=1e-3, duration=0.3)
    G = ctrl.Mhat
    for k in range(0, len(res), 10):
        q, v, a = res.q[k], res.v[k], res.a[k]
        tau = res.tau_applied[k]
        np.testing.assert_allclose(tau, ctrl.tau0[k] - G @ a, atol=1e-10)
        lhs = two_link.mass_matrix(q) @ a + two_link.nonlinear_effects(q, v) + res.friction[k]
        np.testing.assert_allclose(lhs, tau + res.disturbance[k], atol=1e-10)
    assert res.metadata["acceleration"] == "ideal"


def test_ideal_loop_with_saturation_is_flagged(two_link):
    res = simulate(Plant(two_link, tau_limit=5.0), IdealTD(), Step(PAPER_QD), T=1e-3,
                   duration=0.05, q0=PAPER_Q0, v0=[0, 0])
    assert res.metadata["ideal_loop_saturated_steps"] > 0
    assert "saturated" in res.message
    assert np.max(np.abs(res.tau_applied)) <= 5.0


def test_accelerometer_reports_previous_torque_effect(two_link):
    plant = Plant(two_link, friction=Friction.paper())
    ctrl = Recorder(2, acceleration="sensor")
    res = simulate(plant, ctrl, Step(PAPER_QD), T=1e-3, duration=0.05, q0=PAPER_Q0, v0=[0, 0])
    m, d = two_link.model, two_link.model.createData()
    for k in (0, 1, 10, 40):
        tau_prev = np.zeros(2) if k == 0 else res.tau_applied[k - 1]
        want = pin.aba(m, d, res.q[k], res.v[k], tau_prev - res.friction[k])
        np.testing.assert_allclose(ctrl.meas_a[k], want, atol=1e-12)


def test_saturation_logged(two_link):
    res = simulate(Plant(two_link, tau_limit=[20.0, 10.0]), Recorder(2), Step(PAPER_QD),
                   T=1e-3, duration=0.1, q0=PAPER_Q0, v0=[0, 0])
    assert np.max(np.abs(res.tau_cmd[:, 0])) > 20.0
    np.testing.assert_array_equal(res.tau_applied, np.clip(res.tau_cmd, [-20, -10], [20, 10]))


def test_log_every_decimates_exactly(two_link):
    kw = dict(T=1e-3, duration=0.1, q0=PAPER_Q0, v0=[0, 0])
    plant = Plant(two_link, friction=Friction.paper())
    full = simulate(plant, Recorder(2), Step(PAPER_QD), **kw)
    dec = simulate(plant, Recorder(2), Step(PAPER_QD), log_every=7, **kw)
    assert len(dec) == 100 // 7 + 1
    np.testing.assert_array_equal(dec.theta, full.theta[::7])
    np.testing.assert_array_equal(dec.tau_applied, full.tau_applied[::7])


def test_sensor_seeding_reproducible(two_link):
    plant = Plant(two_link, sensors=Sensors(position_noise=1e-3, velocity_noise=1e-2))
    kw = dict(T=1e-3, duration=0.1, q0=PAPER_Q0, v0=[0, 0])
    a = simulate(plant, Recorder(2), Step(PAPER_QD), seed=3, **kw)
    b = simulate(plant, Recorder(2), Step(PAPER_QD), seed=3, **kw)
    c = simulate(plant, Recorder(2), Step(PAPER_QD), seed=4, **kw)
    np.testing.assert_array_equal(a.tau_cmd, b.tau_cmd)
    assert not np.array_equal(a.tau_cmd, c.tau_cmd)
    fresh = simulate(plant, Recorder(2), Step(PAPER_QD), seed=None, **kw)
    again = simulate(plant, Recorder(2), Step(PAPER_QD), seed=fresh.metadata["seed"], **kw)
    np.testing.assert_array_equal(fresh.tau_cmd, again.tau_cmd)


def test_continuous_joints_conserve_energy():
    robot = Robot.from_name("double_pendulum_continuous")
    assert robot.nq == 4 and robot.nv == 2
    res = simulate(Plant(robot), Zero(2), Step([0.0, 0.0]), T=1e-3, duration=1.0,
                   q0=[3.0, -2.5], v0=[1.0, 0.0], integrator="rk4", check_reference="ignore")
    assert res.success and res.q.shape == (len(res), 4) and res.theta.shape == (len(res), 2)
    m, d = robot.model, robot.model.createData()
    E = [pin.computeKineticEnergy(m, d, q, v) + pin.computePotentialEnergy(m, d, q)
         for q, v in zip(res.q, res.v, strict=True)]
    assert np.ptp(E) < 1e-6 * max(1.0, abs(E[0]))
    # theta is the angle the configuration encodes (it passes +-pi without a jump in q)
    for q, th in zip(res.q[::97], res.theta[::97], strict=True):
        np.testing.assert_allclose(robot.configuration(th), q, atol=1e-12)


def test_metadata(two_link):
    res = simulate(Plant(two_link), Recorder(2), Step(PAPER_QD), T=1e-3, duration=0.01,
                   q0=PAPER_Q0, v0=[0, 0], substeps=2, integrator="rk4", seed=5)
    md = res.metadata
    assert md["robot"] == "two_link" and md["T"] == 1e-3 and md["substeps"] == 2
    assert md["integrator"] == "rk4" and md["seed"] == 5
    assert set(md["versions"]) == {"tddob", "pinocchio", "numpy"}
    assert md["controller"]["name"] == "Recorder"


def test_validation(two_link):
    plant = Plant(two_link)
    with pytest.raises(ShapeError, match="nv"):
        simulate(plant, Zero(3), Step(PAPER_QD), T=1e-3, duration=0.1)
    with pytest.raises(ConfigError, match="integrator"):
        simulate(plant, Zero(2), Step(PAPER_QD), T=1e-3, duration=0.1, integrator="rk45")
    with pytest.raises(ConfigError, match="duration"):
        simulate(plant, Zero(2), Step(PAPER_QD), T=1e-3, duration=1e-4)
    with pytest.raises(ConfigError, match="substeps"):
        simulate(plant, Zero(2), Step(PAPER_QD), T=1e-3, duration=0.1, substeps=0)


def test_cli_simulate_writes_outputs(tmp_path):
    from tddob.cli import main

    out = tmp_path / "run"
    code = main(["simulate", "two_link", "--controller", "pd", "--friction", "5", "3",
                 "--q-start", "0.7854", "-0.7854", "--q-goal", "1.355", "0.7854",
                 "--T", "0.002", "--duration", "0.2", "--out", str(out), "--json"])
    assert code == 0
    for name in ("result.npz", "result.json", "metrics.csv", "metrics.md", "tracking.png",
                 "friction.png"):
        assert (out / name).is_file(), name
    from tddob.result import Result

    res = Result.load(out / "result.npz")
    assert res.metadata["controller"]["name"] == "pd" and len(res) == 101
    assert main(["simulate", "two_link", "--controller", "nope", "--out", str(out)]) == 2


def test_progress_bar_runs(two_link, capsys):
    res = simulate(Plant(two_link), Zero(2), Step(PAPER_QD), T=1e-3, duration=0.05,
                   q0=PAPER_Q0, v0=[0, 0], progress=True)
    assert res.diverged_at is None and "simulate two_link" in capsys.readouterr().err


def test_bad_controller_output_is_refused(two_link):
    from tddob.errors import SimulationError

    bad = Zero(2)
    bad.out = np.zeros(3)
    with pytest.raises(SimulationError, match="shape"):
        simulate(Plant(two_link), bad, Step(PAPER_QD), T=1e-3, duration=0.01)


@pytest.mark.parametrize(("name", "params", "plant_kw"), [
    ("stddob", {}, {"friction": Friction(Fc=5.0, Fv=3.0, smooth_velocity=0.5)}),
    ("stddob", {"K": 2.0, "D": 1.5}, {"disturbance": StepDisturbance(2.0, 0.05)}),
    ("stddob", {"D": 1.0, "tau_limit": 40.0}, {"tau_limit": 30.0,
                                               "friction": Friction(Fc=1.0, Fv=1.0)}),
    ("pd", {"feedforward": True}, {"friction": Friction(Fc=1.0, Fv=1.0, smooth_velocity=0.5)}),
    ("pd", {"tau_limit": 20.0}, {}),
])
def test_fused_loop_equals_generic_loop(two_link, monkeypatch, name, params, plant_kw):
    """The fused STD DOB / PD loop is the protocol loop up to rounding (1e-12 of each
    field's scale), decimated logging included."""
    from tddob.controllers import build

    plant = Plant(two_link, **plant_kw)
    ref = Quintic(PAPER_Q0, PAPER_QD, 0.3)
    out = {}
    for fused in (True, False):
        c = build(name, nv=2, Mhat=MHAT, T=1e-3, Kp=100.0, Kd=20.0, **params)
        out[fused] = simulate(plant, c, ref, T=1e-3, duration=0.6, q0=PAPER_Q0, log_every=3,
                              loop=LOOP[fused])
    a, b = out[True], out[False]
    assert a.metadata["loop"] == "fused" and b.metadata["loop"] == "reference"
    # same outcome and message (which names a growing loop since the verdict: two of
    # these STD DOB loops are unstable, as the analysis predicts)
    assert (a.success, a.message, len(a)) == (b.success, b.message, len(b))
    assert (a.diverged_at, len(a)) == (None, 201) and a.message.startswith("completed")
    assert a.verdict.kind == b.verdict.kind
    for f in ("t", "q", "theta", "v", "a", "tau_cmd", "tau_applied", "q_ref", "v_ref", "a_ref",
              "friction", "disturbance", "d_hat"):
        x, y = getattr(a, f), getattr(b, f)
        if y is None:
            assert x is None, f
            continue
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12 * max(1.0, np.abs(y).max()),
                                   err_msg=f)


def test_fused_loop_divergence_matches_generic(two_link, monkeypatch):
    """Divergence found inside a chunk ends the fused run at the same instant, same rows."""
    from tddob.controllers import build

    plant = Plant(two_link, tau_limit=None)
    out = {}
    for fused in (True, False):
        c = build("pd", nv=2, Mhat=MHAT, T=1e-3, Kp=1e6, Kd=1e4)
        out[fused] = simulate(plant, c, Step(PAPER_QD), T=1e-3, duration=1.0, q0=PAPER_Q0,
                              loop=LOOP[fused])
    a, b = out[True], out[False]
    assert not a.success and (a.message, a.diverged_at, len(a)) == \
        (b.message, b.diverged_at, len(b))


# TD DOB "sensor" needs a TDE-safe M̂ to stay stable here: 0.45 * eq. (24) is inside the
# condition rho(I - M^-1 M̂) < 1 on this short move (tde_safe gives ~0.47).
SAFE = (0.45 * np.array(MHAT)).tolist()


def _sim_both(monkeypatch, plant, name, params, *, substeps, mhat=MHAT, duration=0.6):
    from tddob.controllers import build

    ref = Quintic(PAPER_Q0, PAPER_QD, 0.3)
    out = {}
    for fused in (True, False):
        c = build(name, nv=2, Mhat=mhat, T=1e-3, Kp=100.0, Kd=20.0, **params)
        out[fused] = simulate(plant, c, ref, T=1e-3, duration=duration, q0=PAPER_Q0,
                              log_every=3, substeps=substeps, loop=LOOP[fused])
    return out[True], out[False]


def _assert_same(a, b):
    assert a.metadata["loop"] == "fused" and b.metadata["loop"] == "reference"
    assert (a.success, a.message, len(a), a.diverged_at) == \
        (b.success, b.message, len(b), b.diverged_at)
    assert a.metadata["ideal_loop_saturated_steps"] == b.metadata["ideal_loop_saturated_steps"]
    assert a.metadata["acceleration"] == b.metadata["acceleration"]
    for f in ("t", "q", "theta", "v", "a", "tau_cmd", "tau_applied", "q_ref", "v_ref", "a_ref",
              "friction", "disturbance", "d_hat"):
        x, y = getattr(a, f), getattr(b, f)
        if y is None:
            assert x is None, f
            continue
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12 * max(1.0, np.abs(y).max()),
                                   err_msg=f)


def _ramp(t):
    return np.array([2.0 if t > 0.05 else 0.0, -1.0 if t > 0.1304 else 0.0])


@pytest.mark.parametrize(("name", "params", "plant_kw", "substeps"), [
    ("pd", {}, {"friction": Friction(Fc=5.0, Fv=3.0)}, 10),
    ("stddob", {"K": 2.0, "D": 1.5}, {"friction": Friction(Fc=5.0, Fv=3.0),
                                      "disturbance": _ramp}, 7),
    ("stddob", {"D": 1.0, "tau_limit": 40.0},
     {"tau_limit": 30.0, "friction": Friction(Fc=1.0, Fv=1.0, smooth_velocity=0.5)}, 2),
    ("stddob", {}, {}, 3),
    ("tddob", {"accel": "sensor"}, {"friction": Friction(Fc=5.0, Fv=3.0)}, 1),
    ("tddob", {"accel": "sensor"}, {"friction": Friction(Fc=5.0, Fv=3.0)}, 10),
    ("tddob", {"accel": "sensor", "tau_limit": 25.0},
     {"tau_limit": 30.0, "friction": Friction(Fc=5.0, Fv=3.0), "disturbance": _ramp}, 2),
    ("tddob", {"accel": "ideal"}, {"friction": Friction(Fc=5.0, Fv=3.0)}, 1),
    ("tddob", {"accel": "ideal"}, {"friction": Friction(Fc=5.0, Fv=3.0, smooth_velocity=0.5),
                                   "disturbance": _ramp}, 5),
])
def test_fused_loop_with_substeps_and_td_dob_equals_generic(two_link, monkeypatch, name, params,
                                                            plant_kw, substeps):
    """Sub-steps > 1 (torque held, friction and disturbance re-evaluated per sub-step) and
    TD DOB "sensor" / "ideal" in the fused loop: the protocol loop up to rounding."""
    mhat = SAFE if params.get("accel") == "sensor" else MHAT
    a, b = _sim_both(monkeypatch, Plant(two_link, **plant_kw), name, params,
                     substeps=substeps, mhat=mhat)
    assert a.diverged_at is None and len(a) == 201
    _assert_same(a, b)


def test_fused_ideal_loop_saturation_is_counted_like_generic(two_link, monkeypatch):
    """The plant's torque limit clips the ideal loop's torque: same count, message, rows."""
    a, b = _sim_both(monkeypatch, Plant(two_link, tau_limit=20.0,
                                        friction=Friction(Fc=5.0, Fv=3.0)),
                     "tddob", {"accel": "ideal"}, substeps=4)
    assert a.metadata["ideal_loop_saturated_steps"] > 0
    _assert_same(a, b)


@pytest.mark.parametrize(("name", "params", "mhat", "gains", "substeps"), [
    # 4 x eq. (24) is far outside the TDE condition: a fast, deterministic blow-up
    ("tddob", {"accel": "sensor"}, 4.0 * np.array(MHAT), (100.0, 20.0), 1),
    ("tddob", {"accel": "sensor"}, 4.0 * np.array(MHAT), (100.0, 20.0), 10),
    ("pd", {}, MHAT, (1e6, 1e4), 10),
])
def test_fused_divergence_with_td_dob_and_substeps_matches_generic(two_link, monkeypatch, name,
                                                                    params, mhat, gains,
                                                                    substeps):
    """A divergence inside a chunk ends the fused run at the generic loop's instant."""
    from tddob.controllers import build

    plant = Plant(two_link, tau_limit=None, friction=Friction(Fc=5.0, Fv=3.0))
    out = {}
    for fused in (True, False):
        c = build(name, nv=2, Mhat=mhat, T=1e-3, Kp=gains[0], Kd=gains[1], **params)
        out[fused] = simulate(plant, c, Step(PAPER_QD), T=1e-3, duration=1.0, q0=PAPER_Q0,
                              substeps=substeps, loop=LOOP[fused])
    a, b = out[True], out[False]
    assert a.metadata["loop"] == "fused" and b.metadata["loop"] == "reference"
    assert not a.success and 0 < len(a) < 1000
    assert (a.message, a.diverged_at, len(a)) == (b.message, b.diverged_at, len(b))


def test_controller_built_for_another_T_is_refused(two_link):
    from tddob.controllers import build

    c = build("stddob", nv=2, Mhat=MHAT, T=2e-3, Kp=100.0, Kd=20.0)
    with pytest.raises(ConfigError, match=r"T: .*2 ms|T: .*0\.002"):
        simulate(Plant(two_link), c, Step(PAPER_QD), T=1e-3, duration=0.01)
