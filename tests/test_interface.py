"""The real interface (tddob.plant.Interface): torque-rate limit, drive gravity, jitter and
missed cycles, the same on every loop strategy (the rules of tddob.loop.contract)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from tddob.controllers import build
from tddob.errors import ConfigError
from tddob.loop import simulate
from tddob.loop.batched import simulate_batch
from tddob.loop.contract import drive_torque, interface_schedule
from tddob.model.robot import Robot
from tddob.plant import Friction, Interface, Plant, Sensors
from tddob.references import Quintic, Step
from test_loop import MHAT, Q0, QF, SAFE, assert_same

T = 1e-3
#: the smooth friction keeps sgn(v) away from rest's rounding (with gravity compensated by
#: the drive the arm starts with zero net torque, where a hard sign amplifies 1e-16 to 5 N m)
FRICTION = Friction(Fc=5.0, Fv=3.0, smooth_velocity=0.5)
INTERFACES = {
    "rate": dict(interface=Interface(tau_rate_limit=[2000.0, 800.0])),
    "gravity+rate+limits+accelerometer": dict(
        interface=Interface(tau_rate_limit=1500.0, drive_gravity=True),
        tau_limit=[60.0, 25.0], sensors=Sensors(acceleration_noise=0.01)),
    "jitter+missed": dict(interface=Interface(jitter=4e-4, missed_cycles=0.05)),
    "all, jitter beyond T": dict(
        interface=Interface(tau_rate_limit=1500.0, drive_gravity=True, jitter=1.2e-3,
                            missed_cycles=0.02), tau_limit=[60.0, 25.0]),
}
LAWS = [("stddob", {"K": 2.0}, MHAT), ("tddob", {"accel": "sensor"}, SAFE), ("pd", {}, MHAT)]


def _plant(two_link: Robot, key: str) -> Plant:
    return Plant(two_link, friction=FRICTION, **INTERFACES[key])


@pytest.mark.parametrize("key", list(INTERFACES))
@pytest.mark.parametrize(("name", "params", "mhat"), LAWS)
def test_every_strategy_follows_the_interface(two_link: Robot, key: str, name: str,
                                              params: dict, mhat: Any) -> None:
    plant = _plant(two_link, key)
    ref = Quintic(Q0, QF, 0.2)

    def make() -> Any:
        return build(name, nv=2, Mhat=mhat, T=T, Kp=100.0, Kd=20.0, **params)

    sub = {"substeps": 2, "integrator": "rk4"} if name == "tddob" else {}
    kw = dict(duration=0.15, q0=Q0, seed=7, log_every=2, check_reference="ignore", **sub)
    slow = simulate(plant, make(), ref, loop="reference", **kw)
    fused = simulate(plant, make(), ref, loop="fused", **kw)
    assert slow.diverged_at is None and fused.metadata["loop"] == "fused"
    assert_same(fused, slow)
    # the Python batched loop (auto takes the kernel where built: tests/test_kernel.py)
    batch = simulate_batch(plant, [make(), make()], ref, T=T, duration=0.15, q0=Q0,
                           seeds=[7, 8], log_every=2, check_reference="ignore", loop="python",
                           **sub)
    assert batch[0].metadata["loop"] == "batched"
    assert_same(batch[0], slow)
    assert batch[0].metadata["interface"] == slow.metadata["interface"] \
        == fused.metadata["interface"]


def test_rate_limit_bounds_the_applied_torque_change_and_is_reported(two_link: Robot) -> None:
    rate = np.array([2000.0, 800.0])
    plant = Plant(two_link, interface=Interface(tau_rate_limit=rate.tolist()))
    ctrl = build("stddob", nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0)
    r = simulate(plant, ctrl, Step(None, QF), duration=0.1, q0=Q0, check_reference="ignore")
    tau = np.vstack([np.zeros(2), r.tau_applied])  # tau_applied_{-1} = 0
    step = np.abs(np.diff(tau, axis=0))
    assert np.all(step <= rate * T * (1 + 1e-12))
    limited = np.abs(r.tau_applied - r.tau_cmd) > 0
    rep = r.metadata["interface"]
    assert rep["rate_limited_instants"] == int(limited.any(axis=1).sum()) > 10
    assert rep["rate_limited_per_joint"] == {"joint1": int(limited[:, 0].sum()),
                                             "joint2": int(limited[:, 1].sum())}
    assert f"torque-rate limit acted at {rep['rate_limited_instants']} of 101" in r.message
    assert r.metadata["plant"]["interface"]["tau_rate_limit"] == [2000.0, 800.0]
    assert r.verdict.saturated > 0  # the rate limit is saturation: the verdict's evidence


def test_drive_gravity_holds_the_arm_with_a_law_that_ignores_gravity(two_link: Robot) -> None:
    # PD without gravity compensation, started at rest at its goal: only the drive's g(q)
    # holds the arm (without it, the arm sags by tens of mrad in 0.2 s)
    ctrl = lambda: build("pd", nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0)  # noqa: E731
    ref = Step(None, Q0)
    held = simulate(Plant(two_link, interface=Interface(drive_gravity=True)), ctrl(), ref,
                    duration=0.2, q0=Q0)
    sags = simulate(Plant(two_link), ctrl(), ref, duration=0.2, q0=Q0)
    assert np.abs(held.error).max() < 1e-9 < 1e-2 < np.abs(sags.error).max()
    # the logged row: M a + h + f = tau_applied + g(q) + d, tau_applied without gravity
    k = 50
    q, v = held.q[k], held.v[k]
    lhs = two_link.mass_matrix(q) @ held.a[k] + two_link.nonlinear_effects(q, v)
    np.testing.assert_allclose(lhs, held.tau_applied[k] + two_link.gravity(q), atol=1e-9)
    assert np.abs(held.tau_applied).max() < 1e-6


def test_missed_cycles_hold_the_previous_torque_and_are_seeded(two_link: Robot) -> None:
    plant = Plant(two_link, interface=Interface(missed_cycles=0.2))
    run = lambda seed: simulate(plant, build("pd", nv=2, Mhat=MHAT, T=T, Kp=100.0,  # noqa
                                             Kd=20.0), Quintic(Q0, QF, 0.2), duration=0.1,
                                q0=Q0, seed=seed, check_reference="ignore")
    a, b, c = run(3), run(3), run(4)
    _, missed = interface_schedule(plant, 100, T, 3)
    assert missed is not None and 5 < missed.sum() < 40
    assert a.metadata["interface"]["missed_instants"] == int(missed.sum())
    prev = np.vstack([np.zeros(2), a.tau_applied[:-1]])
    np.testing.assert_array_equal(a.tau_applied[missed], prev[missed])
    assert not np.array_equal(a.tau_applied[~missed], prev[~missed])
    np.testing.assert_array_equal(a.theta, b.theta)
    assert not np.array_equal(a.theta, c.theta)
    assert f"{int(missed.sum())} missed cycles (torque held)" in a.message


def test_jitter_late_commands_and_later_than_T_is_missed(two_link: Robot) -> None:
    plant = Plant(two_link, interface=Interface(jitter=1.5 * T))
    late, missed = interface_schedule(plant, 2000, T, 0)
    assert late is not None and missed is not None
    assert 0 < late.max() < T and np.all(late[missed] == 0.0)
    assert abs(missed.mean() - 1 / 3) < 0.05  # P(U(0, 1.5 T) >= T) = 1/3
    # a late command moves the arm less over its period than one on time
    ctrl = lambda: build("pd", nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0)  # noqa: E731
    kw = dict(duration=0.02, q0=Q0, check_reference="ignore")
    on_time = simulate(Plant(two_link), ctrl(), Step(None, QF), **kw)
    small = simulate(Plant(two_link, interface=Interface(jitter=0.5 * T)), ctrl(),
                     Step(None, QF), **kw)
    assert 0 < np.abs(small.theta - on_time.theta).max() < 1e-2
    assert small.metadata["interface"]["late_max_s"] < 0.5 * T


def test_drive_torque_rule() -> None:
    tau, prev = np.array([5.0, -5.0, 0.5]), np.array([1.0, 1.0, 0.0])
    limited = np.zeros(3, dtype=bool)
    drive_torque(tau, prev, np.array([1.0, 1.0, 1.0]), False, limited)
    np.testing.assert_array_equal(tau, [2.0, 0.0, 0.5])
    np.testing.assert_array_equal(limited, [True, True, False])
    tau = np.array([[5.0, 5.0], [5.0, 5.0]])
    limited = np.zeros((2, 2), dtype=bool)
    drive_torque(tau, np.zeros((2, 2)), None, np.array([True, False]), limited)
    np.testing.assert_array_equal(tau, [[0.0, 0.0], [5.0, 5.0]])
    assert not limited.any()


@pytest.mark.parametrize(("kw", "message"), [
    ({"tau_rate_limit": -1.0}, "tau_rate_limit: expected every entry > 0.0, got -1.0"),
    ({"tau_rate_limit": [1.0, 0.0]}, "tau_rate_limit: expected every entry > 0.0"),
    ({"jitter": -1e-3}, "jitter: expected a finite number >= 0, got -0.001"),
    ({"missed_cycles": 1.0}, "missed_cycles: expected a probability in [0, 1), got 1"),
    ({"drive_gravity": "yes"}, "drive_gravity: expected true or false, got 'yes'"),
])
def test_interface_errors_are_one_line(kw: dict, message: str) -> None:
    with pytest.raises(ConfigError) as e:
        Interface(**kw)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_rate_limit_per_joint_must_match_nv(two_link: Robot) -> None:
    with pytest.raises(Exception, match=r"tau_rate_limit: expected a scalar or shape \(2,\)"):
        Plant(two_link, interface=Interface(tau_rate_limit=[1.0, 2.0, 3.0]))


def test_scenario_keys_build_the_interface() -> None:
    from tddob.scenario import Scenario

    s = Scenario(robot="two_link", tau_rate_limit=[1000.0, 500.0], drive_gravity=True,
                 jitter=1e-4, missed_cycles=0.01)
    plant = s.build().plant
    assert plant.interface == Interface(tau_rate_limit=(1000.0, 500.0), drive_gravity=True,
                                        jitter=1e-4, missed_cycles=0.01)
    assert Scenario.from_json(s.to_json()) == s
    assert not Scenario(robot="two_link").build().plant.interface.active
    with pytest.raises(ConfigError, match=r"^tau_rate_limit: expected a scalar or 2 values"):
        Scenario(robot="two_link", tau_rate_limit=[1.0, 2.0, 3.0]).build()


def test_cli_flags(tmp_path: Any, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from tddob.cli import main

    code = main(["simulate", "two_link", "--controller", "stddob", "--tau-rate-limit", "1000",
                 "--drive-gravity", "--jitter", "2e-4", "--missed-cycles", "0.05",
                 "--duration", "0.1", "--q-start", "0.7854", "-0.7854", "--q-goal", "1.355",
                 "0.7854", "--out", str(tmp_path / "r"), "--no-plots", "--json"])
    out = json.loads(capsys.readouterr().out)
    # (exit 1: the verdict of the saturating drive is no success; the run completed)
    assert out["diverged_at"] is None and "torque-rate limit acted at" in out["message"]
    assert code == (0 if out["success"] else 1)
    assert out["scenario"]["drive_gravity"] is True and out["scenario"]["jitter"] == 2e-4
    assert out["interface"]["rate_limited_instants"] > 0 and out["interface"]["instants"] == 101
    code = main(["simulate", "two_link", "--missed-cycles", "1.5", "--duration", "0.01",
                 "--out", str(tmp_path / "bad")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.endswith(
        "--missed-cycles: expected a probability in [0, 1), got 1.5") and "\n" not in err


@pytest.mark.parametrize("mode", [{"anti_windup": "none"},
                                  {"anti_windup": "back_calculation", "aw_gain": 0.3}])
def test_anti_windup_on_every_strategy(two_link: Robot, mode: dict) -> None:
    plant = Plant(two_link, friction=FRICTION, tau_limit=[60.0, 25.0],
                  interface=Interface(tau_rate_limit=[2000.0, 800.0], missed_cycles=0.05))
    ref = Quintic(Q0, QF, 0.2)

    def make() -> Any:
        return build("stddob", nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0, D=1.0, **mode)

    kw = dict(duration=0.15, q0=Q0, seed=3, check_reference="ignore")
    slow = simulate(plant, make(), ref, loop="reference", **kw)
    assert_same(simulate(plant, make(), ref, loop="fused", **kw), slow)
    batch = simulate_batch(plant, [make(), make()], ref, T=T, duration=0.15, q0=Q0,
                           seeds=[3, 4], check_reference="ignore", loop="python")
    assert_same(batch[0], slow)
    auto = simulate_batch(plant, [make(), make()], ref, T=T, duration=0.15, q0=Q0,
                          seeds=[3, 4], check_reference="ignore")  # the kernel where built
    assert_same(auto[0], slow)


def test_anti_windup_is_one_law_when_nothing_saturates_and_differs_when_it_does(
        two_link: Robot) -> None:
    ref = Quintic(Q0, QF, 0.5)
    kw = dict(duration=0.3, q0=Q0, check_reference="ignore")

    def run(plant: Plant, **mode: Any) -> Any:
        return simulate(plant, build("stddob", nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0,
                                     **mode), ref, **kw)

    free = Plant(two_link, tau_limit=None)
    a, n = run(free), run(free, anti_windup="none")
    b = run(free, anti_windup="back_calculation", aw_gain=1.0)
    np.testing.assert_allclose(n.theta, a.theta, atol=1e-10)
    np.testing.assert_array_equal(b.theta, a.theta)
    # under the rate limit the command of "none" runs away from the applied torque (its
    # accumulator integrates what the drive refused); "applied" stays on it
    lim = Plant(two_link, tau_limit=None, interface=Interface(tau_rate_limit=300.0))
    a, n = run(lim), run(lim, anti_windup="none")
    gap = lambda r: float(np.abs(r.tau_cmd - r.tau_applied).max())  # noqa: E731
    assert gap(n) > 10 * gap(a)


@pytest.mark.parametrize(("kw", "message"), [
    ({"anti_windup": "clamp"}, "anti_windup: expected one of applied, back_calculation, none"),
    ({"anti_windup": "back_calculation", "aw_gain": 1.5},
     "aw_gain: expected a tracking gain in (0, 1], got 1.5"),
    ({"aw_gain": 0.2}, "aw_gain: only with anti_windup='back_calculation', got aw_gain=0.2"),
])
def test_anti_windup_errors(kw: dict, message: str) -> None:
    with pytest.raises(ConfigError) as e:
        build("stddob", nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0, **kw)
    assert message in str(e.value)


def test_analysis_held_torque_and_delay(two_link: Robot) -> None:
    from tddob.analysis import (
        LinearPlant,
        LoopSpec,
        closed_loop,
        discretize,
        held_torque_loops,
        interface_growth,
        missed_cycle_growth,
    )

    plant = LinearPlant.from_robot(two_link, QF, viscous=3.0, gravity="linearised")
    std = LoopSpec("stddob", MHAT, T, Kp=80.0, Kd=40.0)
    run, _ = held_torque_loops(std, plant)
    lam = np.sort(np.abs(np.linalg.eigvals(closed_loop(std, plant)[0])))
    lam_run = np.sort(np.abs(np.linalg.eigvals(run)))
    np.testing.assert_allclose(lam_run[-lam.size:], lam, atol=1e-12)  # + zeros for p
    assert np.all(lam_run[:-lam.size] < 1e-12)
    # an independent PD loop missing every other command: x2 = Ad x1 + Bd u0
    pd = LoopSpec("pd", MHAT, T, Kp=80.0, Kd=40.0)
    Ad, Bd = discretize(plant, T)
    L = -MHAT @ np.hstack([80.0 * np.eye(2), 40.0 * np.eye(2)])
    two = Ad @ (Ad + Bd @ L) + Bd @ L
    rho = float(np.max(np.abs(np.linalg.eigvals(two))))
    assert missed_cycle_growth(pd, plant, 2) == pytest.approx(np.log(rho) / (2 * T), rel=1e-9)
    g = interface_growth(std, plant)
    assert g["missed_every"][100] == pytest.approx(g["nominal"], abs=1e-3)
    # without anti-windup a missed command is integrated as if applied: misses destabilise
    none = LoopSpec("stddob", MHAT, T, Kp=80.0, Kd=40.0, params={"anti_windup": "none"})
    assert interface_growth(none, plant)["nominal"] == pytest.approx(g["nominal"], abs=1e-9)
    assert missed_cycle_growth(none, plant, 5) > 2.0 > missed_cycle_growth(std, plant, 5)


def test_analyze_cli_interface(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from tddob.cli import main

    argv = ["analyze", "two_link", "--controller", "stddob", "--T", "0.001", "--q", "1.355",
            "0.7854", "--gravity", "linearised", "--interface", "--json"]
    assert main(argv + ["--param", "anti_windup=none"]) == 0
    none = json.loads(capsys.readouterr().out)["interface"][0]
    assert main(argv) == 0
    applied = json.loads(capsys.readouterr().out)["interface"][0]
    assert none["nominal"] == pytest.approx(applied["nominal"], abs=1e-9)
    assert none["missed_every"]["5"] > 2.0 > applied["missed_every"]["5"]


def test_panda_rate_limit_and_drive_gravity_fused_equals_reference() -> None:
    # one large arm: libfranka's 1000 N m/s and a drive adding gravity, as on a real Panda
    panda = Robot.from_name("panda")
    plant = Plant(panda, interface=Interface(tau_rate_limit=1000.0, drive_gravity=True,
                                             missed_cycles=0.02))
    q0 = panda.coordinates(panda.neutral())
    ref = Quintic(q0, q0 + 0.2, 0.1)
    make = lambda: build("stddob", nv=panda.nv, Mhat=np.diag(np.full(panda.nv, 0.5)),  # noqa
                         T=T, Kp=100.0, Kd=20.0)
    kw = dict(duration=0.06, q0=q0, seed=1, substeps=1, check_reference="ignore")
    slow = simulate(plant, make(), ref, loop="reference", **kw)
    assert_same(simulate(plant, make(), ref, loop="fused", **kw), slow)
    assert slow.metadata["interface"]["rate_limited_instants"] > 0
    assert np.all(np.abs(np.diff(slow.tau_applied, axis=0)) <= 1000.0 * T * (1 + 1e-12))


def test_jitter_matches_an_independent_piecewise_integration(two_link: Robot) -> None:
    # the loop's two segments per period against scipy's solve_ivp over the same piecewise
    # constant torque (tau_applied_{k-1} until t_k + delta_k, then tau_applied_k)
    import pinocchio as pin
    from scipy.integrate import solve_ivp

    plant = Plant(two_link, interface=Interface(jitter=0.8 * T))
    r = simulate(plant, build("pd", nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0),
                 Quintic(Q0, QF, 0.2), duration=0.02, q0=Q0, seed=5, substeps=8,
                 integrator="rk4", check_reference="ignore")
    late, _ = interface_schedule(plant, 20, T, 5)
    assert late is not None
    model, data = two_link.model, two_link.model.createData()

    def f(_t: float, y: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return np.concatenate((y[2:], pin.aba(model, data, y[:2], y[2:], tau)))

    y = np.concatenate((Q0, np.zeros(2)))
    prev = np.zeros(2)
    for k in range(20):
        t = k * T
        for a, b, tau in ((t, t + late[k], prev), (t + late[k], t + T, r.tau_applied[k])):
            if b > a:
                y = solve_ivp(f, (a, b), y, args=(tau,), rtol=1e-11, atol=1e-13).y[:, -1]
        prev = r.tau_applied[k]
    np.testing.assert_allclose(y[:2], r.theta[20], atol=1e-9)
    np.testing.assert_allclose(y[2:], r.v[20], atol=1e-7)


@pytest.mark.parametrize("loop", ["python", "auto"])  # auto: the kernel where built
def test_a_batch_of_arms_with_different_interfaces_equals_each_alone(two_link: Robot,
                                                                     loop: str) -> None:
    plants = [Plant(two_link, friction=FRICTION, interface=Interface(jitter=5e-4)),
              Plant(two_link, friction=FRICTION),
              Plant(two_link, friction=FRICTION,
                    interface=Interface(tau_rate_limit=900.0, drive_gravity=True))]
    ref = Quintic(Q0, QF, 0.2)

    def make() -> Any:
        return build("stddob", nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0)

    kw = dict(duration=0.1, q0=Q0, check_reference="ignore", substeps=2)
    batch = simulate_batch(plants, [make() for _ in plants], ref, T=T, seeds=[1, 2, 3],
                           loop=loop, **kw)
    for b, plant in enumerate(plants):
        alone = simulate(plant, make(), ref, seed=b + 1, loop="reference", **kw)
        assert_same(batch[b], alone)
