"""tddob.loop: the strategies agree, continuous joints are unwrapped, a new law is one
registry row, every law's python-control StateSpace closes to the analysis' poles."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from tddob.controllers import (
    CONTROLLERS,
    ControllerInfo,
    LawBuilder,
    LinearController,
    build,
    register,
)
from tddob.controllers import _common as cm
from tddob.errors import ConfigError
from tddob.loop import simulate
from tddob.loop.batched import simulate_batch
from tddob.model.robot import Robot
from tddob.plant import Friction, Plant, Sensors, StepDisturbance, Stribeck
from tddob.references import Quintic, Step

T = 1e-3
MHAT = np.array([[2.4, 0.8], [0.8, 0.8]])  # eq. (24)
SAFE = 0.45 * MHAT  # inside the TDE condition on the short move (see test_simulation)
Q0 = np.array([0.7854, -0.7854])
QF = np.array([1.355, 0.7854])
FIELDS = ("t", "q", "theta", "v", "a", "tau_cmd", "tau_applied", "q_ref", "v_ref", "a_ref",
          "friction", "disturbance", "d_hat")

#: every built-in law with a constant M̂ (the registry's LinearLaw controllers)
LAWS = [
    ("pd", {}, MHAT), ("pd", {"feedforward": True}, MHAT),
    ("tddob", {"accel": "sensor"}, SAFE), ("tddob", {"accel": "ideal"}, MHAT),
    ("tddob", {"accel": "estimated", "estimator": "velocity"}, SAFE),
    ("tddob", {"accel": "estimated", "estimator": "position", "accel_cutoff": 300.0}, SAFE),
    ("stddob", {"K": 2.0, "D": 1.5}, MHAT), ("dob", {"g": [80.0, 150.0]}, MHAT),
]
#: sensor models x friction models (each plant one of each, plus a disturbance and limits)
PLANTS = {
    "exact+coulomb": dict(friction=Friction(Fc=5.0, Fv=3.0)),
    "quantised_noisy+stribeck": dict(
        friction=Friction(Fc=2.0, Fv=1.0, stribeck=Stribeck(Fs=3.0, vs=0.1)),
        sensors=Sensors(position_noise=1e-5, velocity_noise=1e-4, acceleration_noise=0.01,
                        counts_per_rev=2**18),
        disturbance=StepDisturbance([2.0, -1.0], 0.05)),
    "differenced+smooth+limits": dict(
        friction=Friction(Fc=1.0, Fv=0.5, smooth_velocity=0.5),
        sensors=Sensors(resolution=1e-5, velocity="difference"), tau_limit=[60.0, 25.0]),
}


def assert_same(a: Any, b: Any, tol: float = 1e-12) -> None:
    """Equal to ``tol`` relative to each field's scale, same outcome and verdict."""
    assert (a.success, a.message, a.diverged_at, len(a)) == \
        (b.success, b.message, b.diverged_at, len(b))
    assert a.metadata["ideal_loop_saturated_steps"] == b.metadata["ideal_loop_saturated_steps"]
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        if y is None:
            assert x is None, f
            continue
        scale = max(1.0, float(np.max(np.abs(y), initial=0.0)))
        np.testing.assert_allclose(x, y, rtol=0, atol=tol * scale, err_msg=f)


@pytest.mark.parametrize("plant_key", list(PLANTS))
@pytest.mark.parametrize(("name", "params", "mhat"), LAWS)
def test_the_three_strategies_agree(two_link: Robot, name: str, params: dict, mhat: Any,
                                    plant_key: str) -> None:
    plant = Plant(two_link, **PLANTS[plant_key])
    ref = Quintic(Q0, QF, 0.2)

    def make() -> Any:
        return build(name, nv=2, Mhat=mhat, T=T, Kp=100.0, Kd=20.0, **params)

    kw = dict(duration=0.3, q0=Q0, seed=7, log_every=2, check_reference="ignore")
    fused = simulate(plant, make(), ref, loop="fused", **kw)
    slow = simulate(plant, make(), ref, loop="reference", **kw)
    assert (fused.metadata["loop"], slow.metadata["loop"]) == ("fused", "reference")
    assert slow.diverged_at is None and len(slow) == 151  # completed (success: the verdict too)
    # the position estimator's second difference over T^2 amplifies rounding by 1e6
    tol = 1e-9 if params.get("estimator") == "position" else 1e-12
    assert_same(fused, slow, tol)
    batch = simulate_batch(plant, [make(), make()], ref, T=T, duration=0.3, q0=Q0,
                           seeds=[7, 8], log_every=2, check_reference="ignore")
    assert batch[0].metadata["loop"] in ("kernel", "batched")  # auto: the kernel if built
    assert_same(batch[0], slow, tol)


def test_fused_saturating_chunk_is_not_poisoned_by_its_unsaturated_pass(two_link: Robot):
    """The fused loop first runs a chunk as if no torque saturated; with K = 1e12 that
    unsaturated pass overflows within a few instants. The saturating re-run must start
    from the chunk as it was (it used to read the pass's inf through zero coefficients and
    report a divergence at t = 7 ms that the reference loop never has)."""
    plant = Plant(two_link, friction=Friction(Fc=5.0, Fv=3.0), tau_limit=[1000.0, 1000.0])
    ref = Step(Q0, QF)

    def make() -> Any:
        return build("stddob", nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0, K=1e12)

    kw = dict(duration=0.05, q0=Q0, seed=0, check_reference="ignore")
    fused = simulate(plant, make(), ref, loop="fused", **kw)
    slow = simulate(plant, make(), ref, loop="reference", **kw)
    assert slow.diverged_at is None and np.abs(slow.tau_applied).max() == 1000.0
    assert np.isfinite(fused.tau_cmd).all()
    assert_same(fused, slow)


def test_loop_argument_and_T_given_once(two_link: Robot) -> None:
    c = build("pd", nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0)
    plant = Plant(two_link)
    res = simulate(plant, c, Step(QF), duration=0.01, q0=Q0)  # T from the controller
    # auto: the compiled kernel where it is built, else the fused Python loop
    assert res.metadata["T"] == T and res.metadata["loop"] in ("kernel", "fused")
    assert len(res) == 11
    with pytest.raises(ConfigError, match="loop"):
        simulate(plant, c, Step(QF), duration=0.01, loop="fast")
    with pytest.raises(ConfigError, match="spec.T"):
        simulate(plant, c, Step(QF), T=2e-3, duration=0.01)
    oracle = build("ct", nv=2, T=T, Kp=100.0, Kd=20.0, robot=two_link)
    assert simulate(plant, oracle, Step(QF), duration=0.01).metadata["loop"] == "reference"
    with pytest.raises(ConfigError, match="fused"):
        simulate(plant, oracle, Step(QF), duration=0.01, loop="fused")


# ------------------------------------------------------------- continuous joints
@pytest.fixture(scope="module")
def pendulum() -> Robot:
    return Robot.from_name("double_pendulum_continuous")


def _continuous_runs(robot: Robot, ref: Any, duration: float, q0: Any) -> list[Any]:
    """PD on the pendulum turned horizontal (no gravity: a PD through M̂ = M settles
    exactly) and STD DOB + D with gravity (D = 0.5: rho = 0.992 by the analysis at 0 and
    pi), each on the fused, reference and batched loops."""
    import pinocchio as pin

    flat_model = pin.Model(robot.model)
    flat_model.gravity.linear[:] = 0.0
    flat = Robot(flat_model, name=robot.name, source=robot.source, variant="horizontal")
    Mh = robot.mass_matrix(robot.configuration(np.zeros(2)))
    out = []
    for arm, name, params in ((flat, "pd", {}), (robot, "stddob", {"K": 1.0, "D": 0.5})):
        def make(name: str = name, params: dict = params) -> Any:
            return build(name, nv=2, Mhat=Mh, T=T, Kp=400.0, Kd=40.0, **params)

        for loop in ("fused", "reference"):
            out.append(simulate(Plant(arm), make(), ref, duration=duration, q0=q0, loop=loop))
        out.append(simulate_batch(Plant(arm), [make()], ref, duration=duration, q0=q0)[0])
    return out


def _no_jump(res: Any) -> None:
    step = np.abs(np.diff(res.theta, axis=0)).max()
    assert step < 0.1, f"theta jumps by {step:.3g} rad in one period"
    assert np.abs(np.diff(res.error, axis=0)).max() < 0.1


def test_continuous_joint_moves_two_turns(pendulum: Robot) -> None:
    """0 -> 4 pi: the angle counts turns; the error stays small, no 2 pi jump."""
    runs = _continuous_runs(pendulum, Quintic([0.0, 0.0], [4 * np.pi, -4 * np.pi], 2.0), 3.0,
                            [0.0, 0.0])
    for res in runs:
        assert res.success and res.verdict.kind != "growing", res.message
        _no_jump(res)
        np.testing.assert_allclose(res.theta[-1], [4 * np.pi, -4 * np.pi], atol=2e-3)
        assert np.abs(res.error[-200:]).max() < 2e-3
        # q is Pinocchio's (cos, sin) of the unwrapped angle
        np.testing.assert_allclose(res.q[-1, ::2] ** 2 + res.q[-1, 1::2] ** 2, 1.0, atol=1e-12)
    for a, b in zip(runs[::3], runs[1::3], strict=True):
        assert_same(a, b, 1e-10)


def test_continuous_joint_step_across_pi(pendulum: Robot) -> None:
    """3.0 -> 3.3 rad crosses +pi: an overshoot past pi is an overshoot, not a spin."""
    runs = _continuous_runs(pendulum, Step([3.3, -3.3]), 3.0, [3.0, -3.0])
    for res in runs:
        assert res.success and res.verdict.kind != "growing", res.message
        assert np.abs(res.theta).max() > np.pi  # it did cross
        _no_jump(res)
        assert np.abs(res.error[-200:]).max() < 5e-3
        assert np.abs(res.v[-1]).max() < 1e-2
    for a, b in zip(runs[::3], runs[1::3], strict=True):
        assert_same(a, b, 1e-10)


# ------------------------------------------------------- a law added as one registry row
@dataclass(frozen=True, eq=False)
class PIDSpec:
    """PD through M̂ plus an integral of the error (a small extra law for the test)."""

    nv: int
    Mhat: Any
    T: float
    Kp: Any
    Kd: Any
    tau_limit: Any = None
    Ki: float = 50.0
    name = "pid_test"

    def __post_init__(self) -> None:
        cm.init_common(self)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "Ki": self.Ki}


def pid_law(spec: PIDSpec) -> Any:
    """tau = M̂ (Kp e + Kd ė + Ki z), z+ = z + T e."""
    Mh, one = spec.Mhat, np.ones(spec.nv)
    A, B = Mh * spec.Kp[None, :], Mh * spec.Kd[None, :]
    b = LawBuilder(spec.nv, spec.T, ("e_int",))
    b.y("tau", {"q_d": A, "v_d": B, "q": -A, "v": -B, "e_int": spec.Ki * Mh})
    b.x("e_int", {"e_int": one, "q_d": spec.T * one, "q": -spec.T * one})
    return b.build(tau_limit=spec.tau_limit, name="pid_test")


class PID(LinearController):
    name = "pid_test"

    def __init__(self, spec: PIDSpec) -> None:
        super().__init__(spec, pid_law(spec))


@pytest.fixture
def pid_registered() -> Any:
    register(ControllerInfo("pid_test", "PD + integral (test)", False, {"Ki": 50.0},
                            factory=lambda **kw: PID(PIDSpec(**kw))))
    yield
    del CONTROLLERS["pid_test"]


def test_a_law_added_as_one_registry_row_runs_everywhere(two_link: Robot,
                                                         pid_registered: Any) -> None:
    from tddob.analysis import LinearPlant, linearize, loop_spec

    plant = Plant(two_link, friction=Friction(Fv=3.0), disturbance=StepDisturbance(3.0, 0.1))

    def make() -> Any:
        return build("pid_test", nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0, Ki=300.0)

    ref = Step(QF)
    runs = [simulate(plant, make(), ref, duration=2.0, q0=Q0, loop=lp)
            for lp in ("fused", "reference")]
    runs.append(simulate_batch(plant, [make()], ref, duration=2.0, q0=Q0)[0])
    for res in runs[1:]:
        assert_same(runs[0], res)
    pd = simulate(plant, build("pd", nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0), ref,
                  duration=2.0, q0=Q0)
    # the integral state is the law's: it shrinks PD's offset (gravity, disturbance)
    assert np.abs(runs[0].error[-1]).max() < 0.5 * np.abs(pd.error[-1]).max()
    # the analysis closes the same law (by name or from the controller)
    P = LinearPlant.from_robot(two_link, QF, viscous=3.0)
    lin = linearize(make(), P)
    lin2 = linearize(loop_spec("pid_test", Mhat=MHAT, T=T, Kp=100.0, Kd=20.0, Ki=300.0), P)
    np.testing.assert_allclose(lin.eigenvalues, lin2.eigenvalues)
    assert lin.stable and lin.A.shape == (6, 6) and lin.layout[4] == "e_int[0]"
    # and the run's verdict carries the analysis' prediction for it (from the law itself,
    # at the final reference, gravity linearised, viscous friction as the plant's)
    Pg = LinearPlant.from_robot(two_link, QF, viscous=3.0, gravity="linearised")
    rho = float(np.max(np.abs(linearize(make(), Pg).eigenvalues)))
    for res in runs:
        pred = res.verdict.predicted
        assert pred is not None, res.verdict.note
        assert pred["stable"] is True
        assert pred["rho"] == pytest.approx(rho, rel=1e-9)


# -------------------------------------------------------------- python-control interop
@pytest.mark.parametrize(("name", "params", "mhat"),
                         [*LAWS, ("ct", {}, None), ("stddob_exact", {"K": 2.0}, None)])
def test_statespace_closed_with_the_plant_has_the_analysis_poles(
        two_link: Robot, name: str, params: dict, mhat: Any) -> None:
    import control

    from tddob.analysis import LinearPlant, linearize
    from tddob.analysis.loops import controller_law, discretize
    from tddob.analysis.spec import loop_spec

    P = LinearPlant.from_robot(two_link, QF, viscous=[3.0, 2.0], gravity="linearised")
    spec = loop_spec(name, Mhat=mhat, T=T, Kp=[80.0, 60.0], Kd=[40.0, 30.0], nv=2,
                     **{k: v for k, v in params.items() if k != "feedforward"})
    law = controller_law(spec, P)
    K = law.to_statespace()
    n = 2
    assert K.ninputs == 7 * n and K.dt == T
    assert K.input_labels[:2] == ["q_d[0]", "q_d[1]"] and K.output_labels[0] == "tau_cmd[0]"
    # the plant with an accelerometer: a_k = M^-1 (u_{k-1} + H x_k) (state p = u_{k-1});
    # for the ideal loop the plant takes tau0 and closes u = tau0 - G a, (M + G) a =
    # tau0 + H x itself (python-control does not solve algebraic loops)
    Ad, Bd = discretize(P, T)
    Minv = np.linalg.inv(P.M)
    H = -np.hstack([P.Kg, P.B])
    I, Z = np.eye(n), np.zeros((n, n))
    Ux, Uu = np.zeros((n, 2 * n)), I  # u = Ux x + Uu (plant input)
    acc_x, acc_p, acc_u = Minv @ H, Minv, Z
    if law.acceleration == "ideal":
        G = np.asarray(law.ideal_gain)
        S = np.linalg.inv(P.M + G)
        Ux, Uu = -G @ S @ H, I - G @ S
        acc_x, acc_p, acc_u = S @ H, Z, S
    A = np.block([[Ad + Bd @ Ux, np.zeros((2 * n, n))], [Ux, Z]])
    B = np.vstack([Bd @ Uu, Uu])
    C = np.vstack([np.hstack([I, Z, Z]), np.hstack([Z, I, Z]), np.hstack([acc_x, acc_p]),
                   np.hstack([Ux, Z])])
    D = np.vstack([Z, Z, acc_u, Uu])
    plant = control.ss(A, B, C, D, T, inputs=[f"u[{j}]" for j in range(n)],
                       outputs=[f"{s}[{j}]" for s in ("y", "vel", "acc", "tau") for j in range(n)],
                       name="plant")
    kn = K.name
    conns = [[f"{kn}.q[{j}]", f"plant.y[{j}]"] for j in range(n)]
    conns += [[f"{kn}.v[{j}]", f"plant.vel[{j}]"] for j in range(n)]
    conns += [[f"{kn}.a[{j}]", f"plant.acc[{j}]"] for j in range(n)]
    conns += [[f"plant.u[{j}]", f"{kn}.tau_cmd[{j}]"] for j in range(n)]
    conns += [[f"{kn}.tau[{j}]", f"plant.tau[{j}]"] for j in range(n)]
    # python-control propagates feedthrough (u -> plant.tau -> K.tau -> K.d_hat) by
    # iterating once per subsystem plus one; two empty gains give it the passes it needs
    systems = [plant, K] + [control.ss([], [], [], np.zeros((0, 0)), T, name=f"pad{i}")
                            for i in range(2)]
    closed = control.interconnect(systems, connections=conns, inplist=[], outlist=[],
                                  check_unused=False)
    lin = linearize(spec, P)
    poles = np.asarray(closed.poles())
    # the plant's accelerometer state is redundant when the law keeps tau_prev itself:
    # its extra poles are at 0
    expected = np.concatenate([lin.eigenvalues, np.zeros(poles.size - lin.eigenvalues.size)])
    left = list(poles)
    for lam in expected:  # every analysis eigenvalue is a pole (greedy nearest match)
        i = int(np.argmin(np.abs(np.array(left) - lam)))
        assert abs(left.pop(i) - lam) < 1e-6, (lam, poles)


@pytest.mark.timeout(300)
def test_continuous_arms_run_in_compare() -> None:
    """kinova (three continuous joints) and double_pendulum_continuous in ``compare``: the
    unwrapped angles keep every error continuous (before, a wrap made errors jump by 2 pi)."""
    from tddob.compare import compare

    pend = compare("double_pendulum_continuous", duration=1.5, moves=("quintic",))
    assert pend.rows and not any(r["diverged"] for r in pend.rows)
    assert max(r["max_error"] for r in pend.rows) < 0.2
    kin = compare("kinova", duration=1.5, moves=("quintic",), controllers=("pd", "stddob:K=1"))
    assert len(kin.rows) == 2 and not any(r["diverged"] for r in kin.rows)
    assert max(r["max_error"] for r in kin.rows) < 1.0


def test_one_blas_thread_covers_numpy_and_scipy_openblas_and_restores():
    """The loops run (and finish) with BLAS on one thread: an OpenBLAS thread woken by a
    small product busy-waits, so a one-arm run burnt ~2x its wall time in CPU. scipy's
    own OpenBLAS (used by finish's analysis) must be limited too, and the limits restored."""
    import scipy.linalg  # noqa: F401  (loads scipy's BLAS, if it has its own)
    from threadpoolctl import threadpool_info

    from tddob.loop.contract import one_blas_thread

    loaded = {i["filepath"] for i in threadpool_info() if i["user_api"] == "blas"}
    with one_blas_thread():
        inside = {i["filepath"]: i["num_threads"] for i in threadpool_info()
                  if i["user_api"] == "blas"}
    assert loaded and set(inside) == loaded and set(inside.values()) == {1}
    before = {i["filepath"]: i["num_threads"] for i in threadpool_info()}
    with one_blas_thread():
        pass
    assert {i["filepath"]: i["num_threads"] for i in threadpool_info()} == before
