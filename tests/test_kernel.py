"""tddob.loop.kernel: the compiled loop equals the reference loop (the oracle) on every
built-in law x the strategy tests' plants, the plant's interface (rate limit, drive
gravity, jitter, missed cycles) and an arm with a mimic joint; its model is the Robot's
own, and where it cannot run ``loop="kernel"`` refuses with one line while
``loop="auto"`` falls back."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tddob import _kernel
from tddob.controllers import build
from tddob.errors import ConfigError
from tddob.loop import kernel as kernel_loop
from tddob.loop import simulate, simulate_batch
from tddob.model.catalog import robot_names
from tddob.model.robot import Robot
from tddob.plant import (
    Friction,
    Interface,
    Plant,
    Sensors,
    SinusoidDisturbance,
    StepDisturbance,
    Stribeck,
)
from tddob.references import Quintic, Step
from test_interface import FRICTION, INTERFACES
from test_loop import FIELDS, LAWS, MHAT, PID, PLANTS, Q0, QF, PIDSpec, T, assert_same

EXT, WHY = _kernel.load()
needs_kernel = pytest.mark.skipif(EXT is None, reason=f"kernel not available: {WHY}")


@pytest.mark.skipif(not os.environ.get("CI"), reason="CI only: a fresh clone with gcc")
def test_ci_builds_the_kernel() -> None:
    """On CI (a fresh clone, gcc, `python3 run.py test`) the install built the kernel: the
    equality tests below must not pass by being skipped."""
    assert EXT is not None, WHY


@needs_kernel
@pytest.mark.parametrize("plant_key", list(PLANTS))
@pytest.mark.parametrize(("name", "params", "mhat"), LAWS)
def test_kernel_equals_the_reference_loop(two_link: Robot, name: str, params: dict,
                                          mhat: Any, plant_key: str) -> None:
    plant = Plant(two_link, **PLANTS[plant_key])
    ref = Quintic(Q0, QF, 0.2)

    def make() -> Any:
        return build(name, nv=2, Mhat=mhat, T=T, Kp=100.0, Kd=20.0, **params)

    kw = dict(duration=0.3, q0=Q0, seed=7, log_every=2, check_reference="ignore")
    fast = simulate(plant, make(), ref, loop="kernel", **kw)
    slow = simulate(plant, make(), ref, loop="reference", **kw)
    assert fast.metadata["loop"] == "kernel" and slow.diverged_at is None  # completed
    assert len(slow) == 151
    tol = 1e-9 if params.get("estimator") == "position" else 1e-12  # as test_loop
    assert_same(fast, slow, tol)
    batch = simulate_batch(plant, [make(), make()], ref, T=T, duration=0.3, q0=Q0,
                           seeds=[7, 8], log_every=2, check_reference="ignore",
                           loop="kernel", threads=2)
    assert batch[0].metadata["loop"] == "kernel" and batch[1].metadata["seed"] == 8
    assert_same(batch[0], slow, tol)


@needs_kernel
@pytest.mark.parametrize(("integrator", "substeps"), [("rk4", 1), ("rk4", 3), ("euler", 4)])
def test_kernel_substeps_and_rk4(two_link: Robot, integrator: str, substeps: int) -> None:
    plant = Plant(two_link, **PLANTS["quantised_noisy+stribeck"])
    kw = dict(duration=0.2, q0=Q0, seed=3, integrator=integrator, substeps=substeps,
              check_reference="ignore")
    for name, params, mhat in (LAWS[2], LAWS[6]):  # TD DOB (accelerometer), STD DOB + D
        def make(name: str = name, params: dict = params, mhat: Any = mhat) -> Any:
            return build(name, nv=2, Mhat=mhat, T=T, Kp=100.0, Kd=20.0, **params)

        ref = Quintic(Q0, QF, 0.1)
        assert_same(simulate(plant, make(), ref, loop="kernel", **kw),
                    simulate(plant, make(), ref, loop="reference", **kw))


@needs_kernel
def test_kernel_continuous_joint_and_divergence() -> None:
    robot = Robot.from_name("double_pendulum_continuous")
    Mh = robot.mass_matrix(robot.configuration(np.zeros(2)))
    ref = Quintic([0.0, 0.0], [4 * np.pi, -4 * np.pi], 0.5)
    c = {"nv": 2, "Mhat": Mh, "T": T, "Kp": 400.0, "Kd": 40.0, "K": 1.0, "D": 0.5}
    kw = dict(duration=0.8, q0=[0.0, 0.0], check_reference="ignore")
    a = simulate(Plant(robot), build("stddob", **c), ref, loop="kernel", **kw)
    b = simulate(Plant(robot), build("stddob", **c), ref, loop="reference", **kw)
    assert a.metadata["nq"] == 4 and abs(a.theta[-1, 0]) > 2 * np.pi  # unwrapped, turned
    assert_same(a, b, 1e-10)  # as test_loop's continuous-joint equality
    # a loop that diverges stops at the same instant with the same message
    wild = {"nv": 2, "Mhat": Mh, "T": T, "Kp": 4e6, "Kd": 1e4}
    kw = dict(duration=0.5, q0=[0.0, 0.0], v_bound=50.0, check_reference="ignore")
    a = simulate(Plant(robot), build("pd", **wild), Step([1.0, 1.0]), loop="kernel", **kw)
    b = simulate(Plant(robot), build("pd", **wild), Step([1.0, 1.0]), loop="reference", **kw)
    assert b.diverged_at is not None and "diverged" in b.message
    assert_same(a, b)


@needs_kernel
def test_kernel_runs_a_registered_law(two_link: Robot) -> None:
    plant = Plant(two_link, friction=Friction(Fc=1.0, Fv=3.0), tau_limit=[40.0, 20.0])

    def make() -> Any:
        return PID(PIDSpec(nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0, Ki=300.0,
                           tau_limit=[50.0, 50.0]))

    kw = dict(duration=0.5, q0=Q0, log_every=3)
    a = simulate(plant, make(), Step(QF), **kw)
    assert a.metadata["loop"] == "kernel"
    assert_same(a, simulate(plant, make(), Step(QF), loop="reference", **kw))


@needs_kernel
@pytest.mark.parametrize("name", [*robot_names(), "mimic", "panda with mimic fingers"])
def test_kernel_model_is_the_robots_own(name: str) -> None:
    """M(q), h(q, v), g(q) and ABA (CRBA and a solve with a mimic joint) of the
    serialised model equal Python's to 1e-14 (the loop's WORLD-convention ABA to 1e-12)."""
    import pinocchio as pin

    from tddob.model.load import load_robot
    from tddob.model.robot import forward_dynamics_function
    from test_load import PANDA, _erd

    robot = (_mimic() if name == "mimic" else load_robot(_erd(PANDA)) if name.endswith(
        "fingers") else Robot.from_name(name))
    dyn = kernel_loop.dynamics(robot)
    fd = forward_dynamics_function(robot.model)
    assert (dyn.nq, dyn.nv) == (robot.nq, robot.nv)
    rng = np.random.default_rng(1)
    model, data = robot.model, robot.model.createData()
    for _ in range(3):
        theta, v, tau = (rng.uniform(-1.0, 1.0, robot.nv) for _ in range(3))
        q = robot.configuration(theta)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        for got, want in ((dyn.mass(theta), M),
                          (dyn.bias(theta, v), pin.nonLinearEffects(model, data, q, v)),
                          (dyn.gravity(theta), pin.computeGeneralizedGravity(model, data, q)),
                          (dyn.aba(theta, v, tau), fd(model, data, q, v, tau))):
            scale = max(1.0, float(np.abs(want).max()))
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-14 * scale)
        # the loop's ABA (WORLD convention): the same accelerations to rounding
        want = fd(model, data, q, v, tau)
        np.testing.assert_allclose(dyn.forward(theta, v, tau), want, rtol=0,
                                   atol=1e-12 * max(1.0, float(np.abs(want).max())))


def test_loop_kernel_refused_and_auto_falls_back(two_link: Robot,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    plant = Plant(two_link)
    oracle = build("ct", nv=2, T=T, Kp=100.0, Kd=20.0, robot=two_link)
    with pytest.raises(ConfigError, match="loop: 'kernel' cannot run .*LinearLaw"):
        simulate(plant, oracle, Step(QF), duration=0.01, loop="kernel")
    # no kernel built (a machine without a compiler): auto runs fused and says why
    monkeypatch.setattr(_kernel, "_CACHE", [(None, "the compiled kernel is not built")])
    pd = build("pd", nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0)
    res = simulate(plant, pd, Step(QF), duration=0.01, q0=Q0)
    assert res.metadata["loop"] == "fused"
    assert res.metadata["loop_reason"] == "kernel skipped: the compiled kernel is not built"
    with pytest.raises(ConfigError, match="kernel is not built"):
        simulate(plant, pd, Step(QF), duration=0.01, q0=Q0, loop="kernel")


def test_kernel_version_check_refuses_a_foreign_build(monkeypatch: pytest.MonkeyPatch) -> None:
    """A module built against another libpinocchio is never loaded: a clear reason."""
    import importlib.metadata as md
    import types

    info = types.SimpleNamespace(LIBPINOCCHIO="0.0.1", CMEEL_BOOST=md.version("cmeel-boost"))
    real = _kernel.importlib.import_module

    def fake(name: str) -> Any:
        if name == "tddob._kernel._build_info":
            return info
        if name == "tddob._kernel._ext":
            raise AssertionError("a foreign build must not be loaded")
        return real(name)

    monkeypatch.setattr(_kernel.importlib, "import_module", fake)
    ext, why = _kernel._try_load()
    assert ext is None
    assert why.startswith("the compiled kernel was built against libpinocchio 0.0.1")
    assert "reinstall tddob" in why


@needs_kernel
def test_kernel_batch_per_arm_plants_laws_and_refusals(two_link: Robot) -> None:
    """Per-arm laws, plants (a payload variant: two models) and seeds: arm b equals the
    reference loop of arm b alone; a batched controller is refused by loop='kernel'."""
    from tddob.plant import Interface

    heavy = two_link.with_payload(0.5)
    plants = [Plant(two_link, **PLANTS["exact+coulomb"]), Plant(heavy, **PLANTS[
        "quantised_noisy+stribeck"]), Plant(two_link, **PLANTS["differenced+smooth+limits"])]
    laws = [LAWS[0], LAWS[6], LAWS[7]]  # (a batch shares its acceleration input)

    def make() -> list[Any]:
        return [build(n, nv=2, Mhat=m, T=T, Kp=100.0, Kd=20.0, **p) for n, p, m in laws]

    ref = Quintic(Q0, QF, 0.2)
    kw = dict(duration=0.2, q0=Q0, check_reference="ignore", substeps=1)
    br = simulate_batch(plants, make(), ref, T=T, seeds=[1, 2, 3], **kw)
    assert br.groups == [[0, 2], [1]]
    for b, c in enumerate(make()):
        assert br[b].metadata["loop"] == "kernel"
        assert_same(br[b], simulate(plants[b], c, ref, seed=b + 1, loop="reference", **kw))
    batched = build("pd", nv=2, Mhat=np.stack([MHAT, MHAT]), T=T, Kp=100.0, Kd=20.0)
    with pytest.raises(ConfigError, match="loop: 'kernel' cannot run this batch"):
        simulate_batch(plants[0], batched, ref, T=T, B=2, loop="kernel", **kw)
    rate = Plant(two_link, interface=Interface(tau_rate_limit=100.0))
    assert simulate_batch(rate, make(), ref, T=T, **kw)[0].metadata["loop"] == "kernel"


#: the interface settings of test_interface, plus jitter with a disturbance under RK4
#: sub-steps (a late period's two segments each evaluate d(t) at their own stage times)
KERNEL_INTERFACES = {
    **{key: dict(friction=FRICTION, **kw) for key, kw in INTERFACES.items()},
    "jitter+missed+rate+sine, rk4 x 3": dict(
        friction=FRICTION, disturbance=SinusoidDisturbance([3.0, -2.0], 7.0, 0.3),
        interface=Interface(tau_rate_limit=[2500.0, 900.0], jitter=7e-4, missed_cycles=0.03),
        sensors=Sensors(position_noise=1e-5, acceleration_noise=0.01)),
}


def _kw(key: str, name: str, params: dict, **kw: Any) -> dict[str, Any]:
    """The run's step: RK4 x 3 for the disturbance case, RK4 x 2 for TD DOB with an
    accelerometer (as test_interface), else the default Euler x 1."""
    if key.endswith("rk4 x 3"):
        kw.update(integrator="rk4", substeps=3)
    elif name == "tddob" and params.get("accel") == "sensor":
        kw.update(integrator="rk4", substeps=2)
    else:
        kw.update(substeps=1)
    return kw


@needs_kernel
@pytest.mark.parametrize("key", list(KERNEL_INTERFACES))
@pytest.mark.parametrize(("name", "params", "mhat"), LAWS)
def test_kernel_follows_the_interface(two_link: Robot, key: str, name: str, params: dict,
                                      mhat: Any) -> None:
    """Every built-in law x the interface settings: the kernel equals the reference loop,
    single and batched, and reports what the drive did as the Python loops do."""
    plant = Plant(two_link, **KERNEL_INTERFACES[key])
    ref = Quintic(Q0, QF, 0.2)

    def make() -> Any:
        return build(name, nv=2, Mhat=mhat, T=T, Kp=100.0, Kd=20.0, **params)

    kw = _kw(key, name, params, duration=0.15, q0=Q0, log_every=2, check_reference="ignore")
    slow = simulate(plant, make(), ref, loop="reference", seed=7, **kw)
    fast = simulate(plant, make(), ref, seed=7, **kw)  # auto takes the kernel
    assert fast.metadata["loop"] == "kernel" and "loop_reason" not in fast.metadata
    assert slow.diverged_at is None and len(slow) == 76
    tol = 1e-9 if params.get("estimator") == "position" else 1e-12  # as test_loop
    assert_same(fast, slow, tol)
    assert fast.metadata["interface"] == slow.metadata["interface"]
    batch = simulate_batch(plant, [make(), make()], ref, T=T, seeds=[8, 7], loop="kernel",
                           threads=2, **kw)
    assert batch[1].metadata["loop"] == "kernel"
    assert_same(batch[1], slow, tol)
    assert batch[1].metadata["interface"] == slow.metadata["interface"]


@needs_kernel
def test_kernel_interface_counts_the_drive_and_divergence_stops_them(two_link: Robot) -> None:
    """The report counts the instants the kernel ran: a loop that diverges under the
    interface stops at the reference loop's instant with the same counts."""
    plant = Plant(two_link, interface=Interface(tau_rate_limit=5e4, missed_cycles=0.1,
                                                jitter=3e-4, drive_gravity=True))
    wild = dict(nv=2, Mhat=MHAT, T=T, Kp=4e6, Kd=1e4)
    kw = dict(duration=0.3, q0=Q0, v_bound=50.0, seed=2, check_reference="ignore",
              substeps=1)
    a = simulate(plant, build("pd", **wild), Step(QF), loop="kernel", **kw)
    b = simulate(plant, build("pd", **wild), Step(QF), loop="reference", **kw)
    assert b.diverged_at is not None and "diverged" in b.message
    assert_same(a, b)
    rep = a.metadata["interface"]
    assert rep == b.metadata["interface"] and rep["instants"] == b.metadata["steps_done"]
    assert rep["rate_limited_instants"] > 0 and rep["missed_instants"] > 0


def _mimic() -> Robot:
    robot = Robot.from_urdf(Path(__file__).parent / "data" / "hostile_urdf" / "joint_mimic.urdf")
    assert robot.nv == 1 and robot.mimic_joints == {"j2": "j1"}
    return robot


#: every built-in law on the one-joint mimic arm (M about 0.06 kg m^2 on the move)
MIMIC_MHAT = np.array([[0.05]])
MIMIC_LAWS = [(name, {**params, "g": [80.0]} if "g" in params else params,
               MIMIC_MHAT if mhat is MHAT else 0.5 * MIMIC_MHAT) for name, params, mhat in LAWS]
MIMIC_PLANTS = {
    "exact+coulomb": dict(friction=Friction(Fc=0.2, Fv=0.1)),
    "noisy+stribeck+step+limits": dict(
        friction=Friction(Fc=0.1, Fv=0.05, stribeck=Stribeck(Fs=0.15, vs=0.1)),
        sensors=Sensors(position_noise=1e-5, velocity_noise=1e-4, acceleration_noise=0.01,
                        counts_per_rev=2**18),
        disturbance=StepDisturbance([0.2], 0.05), tau_limit=[8.0]),
    # the interface settings of test_interface, on one joint (a rate limit
    # of 60 N m/s acts on all but plain PD here)
    **{f"interface: {key}": dict(friction=Friction(Fc=0.1, Fv=0.05, smooth_velocity=0.5),
                                 **kw) for key, kw in {
        "rate": dict(interface=Interface(tau_rate_limit=60.0)),
        "gravity+rate+limits+accelerometer": dict(
            interface=Interface(tau_rate_limit=60.0, drive_gravity=True), tau_limit=[8.0],
            sensors=Sensors(acceleration_noise=0.01)),
        "jitter+missed": dict(interface=Interface(jitter=4e-4, missed_cycles=0.05)),
        "all, jitter beyond T": dict(
            interface=Interface(tau_rate_limit=60.0, drive_gravity=True, jitter=1.2e-3,
                                missed_cycles=0.02), tau_limit=[8.0]),
    }.items()},
}


@needs_kernel
@pytest.mark.parametrize("plant_key", list(MIMIC_PLANTS))
@pytest.mark.parametrize(("name", "params", "mhat"), MIMIC_LAWS)
def test_kernel_runs_a_mimic_arm(name: str, params: dict, mhat: Any, plant_key: str) -> None:
    """A follower joint (Pinocchio's ABA refuses it): the kernel steps it by CRBA and a
    solve, as the Python loops do, single and batched."""
    robot = _mimic()
    plant = Plant(robot, **MIMIC_PLANTS[plant_key])
    ref = Quintic([0.0], [0.3], 0.2)

    def make() -> Any:
        return build(name, nv=1, Mhat=mhat, T=T, Kp=100.0, Kd=20.0, **params)

    kw = dict(duration=0.3, q0=[0.0], seed=5, log_every=2, check_reference="ignore",
              substeps=1)
    slow = simulate(plant, make(), ref, loop="reference", **kw)
    fast = simulate(plant, make(), ref, **kw)
    assert fast.metadata["loop"] == "kernel" and slow.diverged_at is None
    tol = 1e-9 if params.get("estimator") == "position" else 1e-12
    assert_same(fast, slow, tol)
    assert fast.metadata.get("interface") == slow.metadata.get("interface")
    batch = simulate_batch(plant, [make(), make()], ref, T=T, seeds=[5, 6], loop="kernel",
                           **{k: v for k, v in kw.items() if k != "seed"})
    assert_same(batch[0], slow, tol)


@needs_kernel
def test_kernel_runs_the_panda_behind_its_interface() -> None:
    """The one large arm: libfranka's 1000 N m/s, a drive adding gravity, missed cycles."""
    panda = Robot.from_name("panda")
    plant = Plant(panda, friction=Friction(Fc=0.5, Fv=0.2, smooth_velocity=0.5),
                  interface=Interface(tau_rate_limit=1000.0, drive_gravity=True,
                                      missed_cycles=0.02, jitter=2e-4))
    q0 = panda.coordinates(panda.neutral())
    ref = Quintic(q0, q0 + 0.2, 0.1)

    def make() -> Any:
        return build("stddob", nv=panda.nv, Mhat=np.diag(np.full(panda.nv, 0.5)), T=T,
                     Kp=100.0, Kd=20.0)

    # 40 ms: the rate-limited relay amplifies rounding, ~10x per 20 ms here (the residual
    # in a is 1e-13 of its scale at 40 ms, 9e-13 at 60 ms: too close to the tolerance for
    # another CPU's BLAS kernels in the reference loop)
    kw = dict(duration=0.04, q0=q0, seed=1, substeps=1, check_reference="ignore")
    slow = simulate(plant, make(), ref, loop="reference", **kw)
    fast = simulate(plant, make(), ref, loop="kernel", **kw)
    assert_same(fast, slow)
    assert fast.metadata["interface"] == slow.metadata["interface"]
    iface = slow.metadata["interface"]
    assert iface["rate_limited_instants"] > 0 and iface["missed_instants"] > 0


@needs_kernel
def test_kernel_chunks_draw_the_noise_as_the_sensors_do(two_link: Robot,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """A run over several kernel calls (ROWS instants each, the last one partial) equals
    the reference loop: the noise of several of SensorState's 256-row draws is one
    Generator call, the reference and the disturbance are evaluated per call."""
    monkeypatch.setattr(kernel_loop, "ROWS", 512)
    import types

    assert kernel_loop.chunk_rows(types.SimpleNamespace(n=1300), 7) == 512  # type: ignore[arg-type]
    plant = Plant(two_link, **PLANTS["quantised_noisy+stribeck"])
    name, params, mhat = LAWS[2]  # TD DOB with the (noisy) accelerometer
    kw = dict(duration=1.3, q0=Q0, seed=11, log_every=3, check_reference="ignore")
    ref = Quintic(Q0, QF, 0.6)
    fast = simulate(plant, build(name, nv=2, Mhat=mhat, T=T, Kp=100.0, Kd=20.0, **params),
                    ref, loop="kernel", **kw)
    slow = simulate(plant, build(name, nv=2, Mhat=mhat, T=T, Kp=100.0, Kd=20.0, **params),
                    ref, loop="reference", **kw)
    assert len(slow) == 434 and fast.metadata["loop"] == "kernel"
    assert_same(fast, slow)


@needs_kernel
@pytest.mark.parametrize("threads", [1, 2])
def test_kernel_batch_shared_reference_and_a_diverging_arm(
        two_link: Robot, threads: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Arms following equal references (one object, or an equal copy) share one buffer,
    filled by the first arm still running; an arm that diverges stops while the others run
    on: each is simulate() of that arm alone with its seed, bit for bit, and the arms that
    hold equal the reference loop."""
    monkeypatch.setattr(kernel_loop, "ROWS", 256)  # three kernel calls
    plant = Plant(two_link, **PLANTS["quantised_noisy+stribeck"], tau_limit=None)
    gains = [(4e6, 1e4), (100.0, 20.0), (100.0, 20.0)]  # the first arm diverges

    def make(b: int) -> Any:
        return build("stddob", nv=2, Mhat=MHAT, T=T, Kp=gains[b][0], Kd=gains[b][1], K=1.0)

    ref = Quintic(Q0, QF, 0.2)
    refs = [ref, Quintic(Q0, QF, 0.2), ref]
    kw = dict(duration=0.6, q0=Q0, check_reference="ignore", substeps=1, v_bound=50.0)
    br = simulate_batch(plant, [make(b) for b in range(3)], refs, T=T, seeds=[4, 5, 6],
                        threads=threads, **kw)
    assert br[0].diverged_at < 0.25 and br[1].diverged_at is None  # in the first call
    for b in range(3):
        assert br[b].metadata["loop"] == "kernel"
        assert_same(br[b], simulate(plant, make(b), ref, seed=4 + b, loop="kernel", **kw), 0.0)
        if b != 0:  # (the diverging loop amplifies rounding by its gain every instant)
            assert_same(br[b], simulate(plant, make(b), ref, seed=4 + b, loop="reference",
                                        **kw))


@needs_kernel
@pytest.mark.parametrize(("block_arms", "given_arms"), [(8, 8), (3, 2)])
def test_kernel_batch_results_equal_each_arm_alone(two_link: Robot, block_arms: int,
                                                   given_arms: int,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """A batch run in step makes its completed arms' verdict evidence and limit checks for
    all of them at once (outcome.batch_given over the batch's one log block): every arm's
    Result (arrays, message, success, verdict, every metadata entry but the batch's own
    and the wall time) is simulate() of that arm alone, bit for bit, for arms that settle,
    chatter, saturate, grow, follow another reference (another fit window) and diverge;
    the logs in one block or in blocks of 3 arms, reduced 8 or 2 arms at a time."""
    from tddob.loop import batched, outcome

    monkeypatch.setattr(kernel_loop, "BLOCK_ARMS", block_arms)
    monkeypatch.setattr(outcome, "GIVEN_ARMS", given_arms)

    fr = Friction(Fc=2.0, Fv=1.0, smooth_velocity=0.5)
    noisy = Sensors(position_noise=1e-5, velocity_noise=1e-4)
    arms = [  # (plant, law, params, expected kind or "diverged")
        (Plant(two_link, friction=fr), "pd", {}, "settling"),
        (Plant(two_link, friction=fr), "stddob", {}, "chattering"),
        (Plant(two_link, friction=fr), "stddob", {"K": 1e12}, "saturated"),
        (Plant(two_link, tau_limit=None), "stddob", {"K": 1.0, "D": 0.0}, "growing"),
        (Plant(two_link, friction=fr, sensors=noisy), "stddob", {"K": 1.0, "D": 10.0}, None),
        (Plant(two_link, friction=fr, tau_limit=None), "pd", {"Kp": 4e6, "Kd": 1e4},
         "diverged"),
        (Plant(two_link, friction=fr, sensors=noisy), "pd", {}, "settling"),
    ]
    ref = Quintic(Q0, QF, 0.3)
    refs = [Quintic(Q0, QF, 0.9) if b in (2, 6) else ref for b in range(len(arms))]

    def make(b: int) -> Any:
        _, name, params, _ = arms[b]
        return build(name, nv=2, Mhat=MHAT, T=T, **{"Kp": 100.0, "Kd": 20.0, **params})

    given: list[int] = []
    real = batched.batch_given
    monkeypatch.setattr(batched, "batch_given",
                        lambda a, arms, starts: given.append(len(arms)) or real(a, arms, starts))
    kw = dict(duration=1.5, q0=Q0, check_reference="ignore", substeps=1, v_bound=50.0)
    br = simulate_batch([a[0] for a in arms], [make(b) for b in range(len(arms))], refs,
                        T=T, seeds=list(range(30, 30 + len(arms))), threads=1, **kw)
    # every completed arm of a block at once (the diverged arm 5 alone)
    assert given == ([6] if block_arms == 8 else [3, 2, 1])
    for b, (plant, _, _, kind) in enumerate(arms):
        one = simulate(plant, make(b), refs[b], seed=30 + b, loop="kernel", **kw)
        got = br[b]
        if kind == "diverged":
            assert got.diverged_at is not None
        elif kind is not None:
            assert got.diverged_at is None and got.verdict.kind == kind, got.message
        assert (got.message, got.success, got.diverged_at) == \
            (one.message, one.success, one.diverged_at)
        for f in FIELDS:
            x, y = getattr(got, f), getattr(one, f)
            assert (x is None and y is None) or np.array_equal(x, y), f
        mine = {k: v for k, v in got.metadata.items() if k not in ("batch", "wall_time_s")}
        assert mine == {k: v for k, v in one.metadata.items() if k != "wall_time_s"}


@needs_kernel
def test_kernel_batch_pooled_equals_each_arm_alone(two_link: Robot,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """On two threads a batch larger than a wave runs each arm whole on the kernel's worker
    threads while Python makes the finished arms' Results: every arm (laws, seeds, a
    diverging one, references shared or not) is simulate() of that arm alone, bit for bit;
    every Result carries the batch's wall time."""
    plant = Plant(two_link, **PLANTS["quantised_noisy+stribeck"], tau_limit=None)
    plain = [law for law in LAWS if build(law[0], nv=2, Mhat=law[2], T=T, Kp=1.0, Kd=1.0,
                                          **law[1]).acceleration is None]
    laws = [plain[b % len(plain)] for b in range(9)]  # (a batch shares its acceleration)
    ref = Quintic(Q0, QF, 0.2)
    refs = [ref if b % 3 else Quintic(Q0, QF, 0.25) for b in range(9)]

    def make(b: int) -> Any:
        name, params, mhat = laws[b]
        gains = (4e6, 1e4) if b == 4 else (100.0, 20.0)  # arm 4 diverges
        return build(name, nv=2, Mhat=mhat, T=T, Kp=gains[0], Kd=gains[1], **params)

    kw = dict(duration=0.3, q0=Q0, check_reference="ignore", substeps=1, v_bound=50.0)
    pooled = []
    real = kernel_loop._run_pooled
    monkeypatch.setattr(kernel_loop, "_run_pooled",
                        lambda *a, **k: pooled.append(1) or real(*a, **k))
    br = simulate_batch(plant, [make(b) for b in range(9)], refs, T=T,
                        seeds=list(range(20, 29)), threads=2, **kw)
    assert pooled and br[4].diverged_at is not None
    for b in range(9):
        assert br[b].metadata["wall_time_s"] == br.wall_time_s
        assert_same(br[b], simulate(plant, make(b), refs[b], seed=20 + b, loop="kernel",
                                    **kw), 0.0)


@needs_kernel
def test_kernel_log_is_field_major(two_link: Robot) -> None:
    """The kernel writes its log field-major: each Result array is one contiguous (N, nv)
    block of the log (no copy), equal to the reference loop's, logging every third
    instant."""
    plant = Plant(two_link, **PLANTS["quantised_noisy+stribeck"])
    name, params, mhat = LAWS[2]  # TD DOB with the (noisy) accelerometer: d_hat logged
    ref = Quintic(Q0, QF, 0.2)
    runs: dict[str, Any] = {}
    for loop in ("reference", "kernel"):
        runs[loop] = simulate(plant, build(name, nv=2, Mhat=mhat, T=T, Kp=100.0, Kd=20.0,
                                           **params),
                              ref, duration=0.3, q0=Q0, seed=5, log_every=3,
                              check_reference="ignore", loop=loop)
    fields = runs["kernel"]
    assert len(fields) == 101 and fields.d_hat is not None
    assert_same(fields, runs["reference"])
    for f in ("t", "q", "theta", "v", "a", "tau_cmd", "tau_applied", "q_ref", "v_ref",
              "a_ref", "friction", "disturbance", "d_hat"):
        assert getattr(fields, f).flags.c_contiguous, f
    base = fields.theta.base
    assert all(np.shares_memory(getattr(fields, f), base) for f in ("v", "a", "friction"))
