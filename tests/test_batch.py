"""simulate_batch: equal to B separate simulate runs, per-arm divergence, the no-copy layout."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from tddob.controllers import build
from tddob.errors import ConfigError, ShapeError
from tddob.loop import simulate
from tddob.loop.batched import model_groups, simulate_batch
from tddob.plant import Friction, Plant, Sensors, StepDisturbance
from tddob.references import Quintic, Step

T = 1e-3
MHAT = np.array([[2.4, 0.8], [0.8, 0.8]])  # eq. (24)
Q0 = np.array([0.7854, -0.7854])
QF = [1.355, 0.7854]
FIELDS = ("t", "q", "theta", "v", "a", "tau_cmd", "tau_applied", "q_ref", "v_ref", "a_ref",
          "friction", "disturbance", "d_hat")


def assert_same(single, arm):
    """Equal to 1e-12 relative to each field's scale (the loops differ only in rounding:
    the batch's abaInParallel is Pinocchio's WORLD-convention ABA, simulate's the LOCAL)."""
    assert (single.success, single.message, single.diverged_at) == \
        (arm.success, arm.message, arm.diverged_at)
    assert len(single) == len(arm)
    for f in FIELDS:
        a, b = getattr(single, f), getattr(arm, f)
        if a is None:
            assert b is None, f
            continue
        scale = max(1.0, float(np.max(np.abs(a), initial=0.0)))
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * scale, err_msg=f)


def _plants(robot):
    fr = Friction(Fc=2.0, Fv=1.0, smooth_velocity=0.5)
    return [Plant(robot, friction=fr),
            Plant(robot, friction=fr, disturbance=StepDisturbance(3.0, 0.1),
                  sensors=Sensors(position_noise=1e-5, velocity_noise=1e-4,
                                  acceleration_noise=0.01)),
            Plant(robot.with_payload(1.0), friction=fr, tau_limit=80.0),
            Plant(robot, friction=Friction(Fc=1.0, Fv=0.5, smooth_velocity=0.5),
                  sensors=Sensors(counts_per_rev=2**16, velocity="difference"))]


REFS = [Quintic(Q0, QF, 0.5), Quintic(Q0, QF, 0.4), Quintic(Q0, [1.0, 0.0], 0.4), Step(QF)]
SEEDS = [1, 2, 3, 4]
ARMS = ((0.5, 100.0, 20.0), (0.4, 80.0, 18.0), (0.3, 100.0, 20.0), (0.5, 60.0, 15.0))


@pytest.mark.parametrize("accel", ["sensor", "ideal"])
def test_batch_equals_single_runs(two_link, accel):
    """Per-arm gains, M̂ scale, friction, payload (two model groups), limits, disturbance,
    sensors with their own seeds and references: arm b == simulate of arm b alone."""
    plants = _plants(two_link)

    def make():
        return [build("tddob", nv=2, Mhat=MHAT * s, T=T, Kp=kp, Kd=kd, accel=accel)
                for s, kp, kd in ARMS]

    br = simulate_batch(plants, make(), REFS, T=T, duration=0.4, q0=Q0, seeds=SEEDS)
    assert len(br) == 4 and br.groups == [[0, 1, 3], [2]]
    for b, c in enumerate(make()):
        # the batch shares one plant step (the most any arm needs): the single run takes it
        single = simulate(plants[b], c, REFS[b], T=T, duration=0.4, q0=Q0, seed=SEEDS[b],
                          substeps=br[b].metadata["substeps"])
        assert single.diverged_at is None
        assert_same(single, br[b])
        assert br[b].metadata["seed"] == SEEDS[b] and br[b].metadata["batch"]["index"] == b


@pytest.mark.parametrize(("integrator", "substeps"), [("euler", 1), ("rk4", 2), ("euler", 3)])
def test_batched_controller_equals_single_runs(two_link, integrator, substeps):
    """One STD DOB stepped on (B, nv) with a per-arm M̂ (B, nv, nv) and per-arm q0."""
    scales = np.array([0.6, 0.8, 1.0])
    plant = Plant(two_link, friction=Friction(Fc=2.0, Fv=1.0, smooth_velocity=0.5))
    ref = Quintic(Q0, QF, 0.5)
    q0 = Q0 + np.array([[0.0, 0.0], [0.01, -0.02], [-0.03, 0.0]])
    ctrl = build("stddob", nv=2, Mhat=MHAT[None] * scales[:, None, None], T=T, Kp=100.0,
                 Kd=20.0, D=1.0)
    br = simulate_batch(plant, ctrl, ref, T=T, duration=0.3, q0=q0, seeds=0,
                        integrator=integrator, substeps=substeps)
    for b, s in enumerate(scales):
        c = build("stddob", nv=2, Mhat=MHAT * s, T=T, Kp=100.0, Kd=20.0, D=1.0)
        single = simulate(plant, c, ref, T=T, duration=0.3, q0=q0[b], seed=br[b].metadata["seed"],
                          integrator=integrator, substeps=substeps)
        assert_same(single, br[b])
        assert br[b].metadata["controller"]["Mhat"] == (MHAT * s).tolist()


def test_divergence_is_per_arm(two_link):
    """Arm 1 (a PD with Kd T = 10: unstable in sampled data) diverges; arms 0 and 2 are
    their single runs, arm 1 has its own message and diverged_at (those of its single run)."""
    plant = Plant(two_link, tau_limit=None, friction=Friction(Fc=5.0, Fv=3.0, smooth_velocity=0.5))
    ref = Step(QF)

    def make():
        return [build("stddob", nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0),
                build("pd", nv=2, Mhat=MHAT, T=T, Kp=1e6, Kd=1e4),
                build("stddob", nv=2, Mhat=MHAT * 0.8, T=T, Kp=100.0, Kd=20.0)]

    br = simulate_batch(plant, make(), ref, T=T, duration=0.5, q0=Q0, seeds=[0, 0, 0])
    assert [r.diverged_at is None for r in br.results] == [True, False, True]
    assert "diverged at t =" in br[1].message and br[1].diverged_at is not None
    assert len(br[1]) < len(br[0]) == 501
    for b, c in enumerate(make()):
        single = simulate(plant, c, ref, T=T, duration=0.5, q0=Q0, seed=0,
                          substeps=br[b].metadata["substeps"])
        assert_same(single, br[b])


def test_abaInParallel_takes_the_transpose_without_a_copy(two_link):
    """A C-contiguous (B, nv) array's .T is the column-major (nv, B) Pinocchio reads, and
    the output lands in the caller's array (written in place)."""
    m = two_link.model
    rng = np.random.default_rng(0)
    Q, V, U = (rng.standard_normal((5, 2)) for _ in range(3))
    A = np.zeros((5, 2))
    for X in (Q, V, U, A):
        assert X.flags.c_contiguous and X.T.flags.f_contiguous and np.shares_memory(X, X.T)
    pin.abaInParallel(1, pin.ModelPool(m, 1), Q.T, V.T, U.T, A.T)
    d = m.createData()
    want = np.array([pin.aba(m, d, Q[b], V[b], U[b], pin.Convention.WORLD) for b in range(5)])
    np.testing.assert_array_equal(A, want)


def test_model_groups(two_link):
    heavy = two_link.with_payload(0.5)
    plants = [Plant(two_link), Plant(heavy), Plant(two_link), Plant(heavy)]
    assert model_groups(plants) == [[0, 2], [1, 3]]


def test_seeds_and_validation(two_link):
    plant, ref = Plant(two_link), Step(QF)
    c = build("pd", nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0)
    a = simulate_batch(plant, c, ref, T=T, duration=0.01, B=3, seeds=7)
    b = simulate_batch(plant, c, ref, T=T, duration=0.01, B=3, seeds=7)
    assert [r.metadata["seed"] for r in a] == [r.metadata["seed"] for r in b]
    assert len({r.metadata["seed"] for r in a}) == 3
    with pytest.raises(ConfigError, match="B: give the batch size"):
        simulate_batch(plant, c, ref, T=T, duration=0.01)
    with pytest.raises(ShapeError, match="disagree"):
        simulate_batch([plant, plant], c, [ref, ref, ref], T=T, duration=0.01)
    with pytest.raises(ShapeError, match="q0"):
        simulate_batch(plant, c, ref, T=T, duration=0.01, B=3, q0=np.zeros((3, 3)))
    with pytest.raises(ConfigError, match="seeds"):
        simulate_batch(plant, c, ref, T=T, duration=0.01, B=2, seeds=[1])
    with pytest.raises(ConfigError, match="threads"):
        simulate_batch(plant, c, ref, T=T, duration=0.01, B=2, threads=0)


def test_batch_result_to_dataframe_and_plot(two_link, tmp_path):
    plant = Plant(two_link, friction=Friction(Fc=5.0, Fv=3.0, smooth_velocity=0.5))
    ctrls = [build("pd", nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0),
             build("stddob", nv=2, Mhat=MHAT, T=T, Kp=100.0, Kd=20.0, D=10.0)]
    br = simulate_batch(plant, ctrls, Step(QF), T=T, duration=0.1, q0=Q0, seeds=[0, 0])
    df = br.to_dataframe()
    assert df["arm"].tolist() == [0] * len(br[0]) + [1] * len(br[1])
    np.testing.assert_array_equal(df[df["arm"] == 1]["theta[joint2] [rad]"], br[1].theta[:, 1])
    assert df.attrs["units"]["t [s]"] == "s"
    fig = br.plot(tmp_path / "batch.png")
    assert len(fig.axes) == 2 and len(fig.axes[0].lines) == 2
    assert (tmp_path / "batch.png").read_bytes()[:4] == b"\x89PNG"
    assert br.to_dict()["arms"][0]["verdict"] in ("settling", "oscillating")


def test_an_arm_with_a_mimic_joint_batches_arm_by_arm_and_equals_single_runs():
    """Pinocchio's ABA (and abaInParallel) has no mimic joint: such a group is stepped arm by
    arm with CRBA and a solve, and each arm still equals simulate of it alone."""
    from pathlib import Path

    from tddob.model.robot import Robot

    robot = Robot.from_urdf(Path(__file__).parent / "data" / "hostile_urdf" / "joint_mimic.urdf")
    assert robot.nv == 1 and robot.mimic_joints == {"j2": "j1"}
    plants = [Plant(robot), Plant(robot, friction=Friction(Fc=0.2, Fv=0.1))]
    refs = [Quintic([0.0], [0.3], 0.2), Step([0.3])]

    def make():
        return [build("stddob", nv=1, Mhat=np.eye(1) * 0.05, T=T, Kp=100.0, Kd=20.0)
                for _ in plants]

    br = simulate_batch(plants, make(), refs, T=T, duration=0.1, q0=[0.0], check_reference="ignore",
                        loop="python")  # (the kernel's own: tests/test_kernel.py)
    assert br[0].metadata["loop"] == "batched"
    for b, c in enumerate(make()):
        single = simulate(plants[b], c, refs[b], T=T, duration=0.1, q0=[0.0],
                          check_reference="ignore", substeps=br[b].metadata["substeps"])
        assert single.diverged_at is None  # completed (success: the verdict too)
        assert_same(single, br[b])


def test_rows_fold_is_the_reduction_over_rows():
    """outcome._rows_fold (max / min over each arm's rows, k rows at a time) is op.reduce
    over the rows axis exactly, for row counts below, at and above multiples of k, with a
    NaN and -0.0 / 0.0 columns."""
    from tddob.loop.outcome import _rows_fold

    rng = np.random.default_rng(5)
    for n in (1, 3, 64, 65, 200, 3001):
        x = rng.standard_normal((3, n, 7))
        x[1, :, 2] = -0.0
        x[1, n // 2, 3] = np.nan
        x[2, :, 4] = 0.0
        for op in (np.maximum, np.minimum):
            for k in (1, 4, 64):
                got, want = _rows_fold(op, x, k), op.reduce(x, axis=1)
                np.testing.assert_array_equal(got, want)
                assert np.array_equal(np.signbit(got), np.signbit(want))
