"""MuJoCo as an independent plant: its own URDF compiler and its own dynamics.

UR5 and Panda (example-robot-data, through ``tddob.model.catalog``; and the desktop arm, for
its armature) are compiled by MuJoCo from
the same URDF that Pinocchio reads, made to mean the same rigid-body model:

* ``<visual>`` / ``<collision>`` removed (no meshes are needed: contacts are off and the
  inertia comes from ``<inertial>``; ``inertiafromgeom="false"``), ``balanceinertia`` off,
  ``fusestatic`` off (fusing would be exact too, but keeps nothing to compare);
* the joints tddob locks (the Panda's fingers, at their neutral value 0) become ``fixed``;
* URDF ``<dynamics>`` dropped, damping and frictionloss zeroed, armature copied from
  Pinocchio's model (tddob's reflected rotor inertia; zero for these two); joint limits
  (``mjDSBL_LIMIT``), contacts and frictionloss constraints disabled; gravity copied from
  Pinocchio's model.

Tolerances, and why: ``qacc`` and ``pin.aba`` compute the same rigid-body dynamics by
different algorithms (MuJoCo: CRB + sparse LTDL factorisation of M; Pinocchio: ABA), so
they differ by floating-point rounding only; MuJoCo also diagonalises each link's inertia
tensor at compile time (a principal-axes rotation), another rounding. Measured: ~1e-14
relative; asserted 1e-10 relative to max(1, |qacc|). The UR5 replay uses MuJoCo's "Euler"
integrator, which is the same semi-implicit Euler as ``tddob.simulate`` (v += h a,
q += h v_new; with zero damping MuJoCo's implicit-damping term vanishes), the logged
applied torque held over each period, and the logged friction f(v_k) (substeps = 1,
where tddob holds it over the period too): the two trajectories differ by accumulated
rounding only, amplified by the open-loop dynamics over 1 s. The Panda run uses RK4
(2 sub-steps, no friction: tddob re-evaluates friction at each stage, MuJoCo's applied
force is held) against MuJoCo's RK4. Measured (seeded): qacc 8e-15 (UR5) and 2e-14
(Panda) relative; replay 2e-14 rad / 4e-14 rad/s (UR5, Euler, Coulomb + viscous
friction) and 3e-13 rad / 4e-12 rad/s (Panda, RK4); asserted 1e-10 rad and 1e-9 rad/s.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

import tddob
from tddob.model import catalog
from tddob.model.robot import Robot

mujoco = pytest.importorskip("mujoco")


def mujoco_model(name: str, robot: Robot):  # type: ignore[no-untyped-def]
    """The catalog robot ``name`` compiled by MuJoCo to match ``robot`` (see module)."""
    entry = catalog.entry(name)
    root = ET.parse(entry.path()).getroot()
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for el in list(link.findall(tag)):
                link.remove(el)
    for joint in root.iter("joint"):
        if joint.get("name") in robot.locked_joints:
            joint.set("type", "fixed")
        for el in list(joint.findall("dynamics")):
            joint.remove(el)
    ext = ET.SubElement(root, "mujoco")
    ET.SubElement(ext, "compiler", {"discardvisual": "true", "fusestatic": "false",
                                    "inertiafromgeom": "false", "balanceinertia": "false"})
    m = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    off = mujoco.mjtDisableBit
    m.opt.disableflags |= int(off.mjDSBL_CONTACT) | int(off.mjDSBL_LIMIT) | int(
        off.mjDSBL_FRICTIONLOSS)
    m.dof_armature[:] = robot.model.armature  # the URDF's reflected rotor inertia (0 here)
    m.dof_damping[:] = 0.0
    m.dof_frictionloss[:] = 0.0
    m.opt.gravity[:] = robot.model.gravity.linear
    m.opt.integrator = int(mujoco.mjtIntegrator.mjINT_EULER)
    return m


def _check_same_model(m, robot: Robot) -> None:  # type: ignore[no-untyped-def]
    names = [m.joint(i).name for i in range(m.njnt)]
    assert names == list(robot.model.names)[1:], names  # same joints, same order
    assert m.nq == m.nv == robot.nv == robot.nq
    assert float(np.sum(m.body_mass)) == pytest.approx(
        sum(inertia.mass for inertia in robot.model.inertias), rel=1e-12)
    # tddob locks joints at pin.neutral, which is 0 for revolute / prismatic joints: the
    # URDF joint origin, i.e. what MuJoCo's fixed joint keeps
    assert np.all(pin.neutral(robot.model) == 0)


def _check_qacc(m, robot: Robot, mid: np.ndarray, span: np.ndarray,  # type: ignore[no-untyped-def]
                tau_max: float, n: int = 50) -> None:
    d = mujoco.MjData(m)
    rng = np.random.default_rng(11)
    data = robot.model.createData()
    for _ in range(n):
        q = mid + rng.uniform(-0.45, 0.45, robot.nv) * span
        v = rng.uniform(-2.0, 2.0, robot.nv)
        tau = rng.uniform(-tau_max, tau_max, robot.nv)
        d.qpos[:], d.qvel[:], d.qfrc_applied[:] = q, v, tau
        mujoco.mj_forward(m, d)
        a = pin.aba(robot.model, data, robot.configuration(q), v, tau)
        np.testing.assert_allclose(d.qacc, a, rtol=0, atol=1e-10 * max(1.0, np.max(np.abs(a))))


def test_mujoco_qacc_with_armature_desktop_arm() -> None:
    """The Section VI desktop arm carries reflected rotor inertias (URDF transmissions,
    Pinocchio's ``armature``); MuJoCo's ``dof_armature`` adds them to M the same way
    (measured 4e-16 relative)."""
    robot = Robot.from_name("desktop_two_link")
    assert np.all(np.asarray(robot.model.armature) > 0)
    m = mujoco_model("desktop_two_link", robot)
    _check_same_model(m, robot)
    _check_qacc(m, robot, np.zeros(2), np.full(2, 2 * np.pi), tau_max=2.0)


@pytest.mark.slow
@pytest.mark.parametrize(("name", "friction", "substeps", "integrator"), [
    ("ur5", tddob.Friction(Fc=2.0, Fv=1.5), 1, "euler"), ("panda", None, 2, "rk4")])
def test_mujoco_replays_tddob_and_its_qacc_is_pin_aba(name: str, friction, substeps: int,
                                                      integrator: str) -> None:
    robot = Robot.from_name(name)
    m = mujoco_model(name, robot)
    _check_same_model(m, robot)
    d = mujoco.MjData(m)
    n = robot.nv
    lo, hi = robot.position_limits
    mid = np.where(np.isfinite(lo) & np.isfinite(hi), (lo + hi) / 2, 0.0)
    span = np.where(np.isfinite(lo) & np.isfinite(hi), hi - lo, 2 * np.pi)

    # 1. qacc == pin.aba at random matched states (inside the joint limits)
    _check_qacc(m, robot, mid, span, tau_max=30.0)

    # 2. a tddob run (STD DOB with damping on a quintic move, 1 s at T = 1 ms) replayed
    #    open-loop: MuJoCo gets the logged applied torque minus the logged friction
    T = 1e-3
    q0 = mid + 0.1 * span * np.linspace(-1, 1, n)
    ref = tddob.Quintic(q0, q0 + 0.08 * span, 0.8)
    ctrl = tddob.build("stddob", nv=n, Mhat=tddob.model.inertia.constant_part(robot), T=T,
                       Kp=25.0, Kd=10.0, K=1.0, D=5.0)
    res = tddob.simulate(tddob.Plant(robot, friction=friction), ctrl, ref, T=T,
                         duration=1.0, q0=q0, substeps=substeps, integrator=integrator)
    assert res.diverged_at is None, res.message  # completed (its verdict is the loop's)
    assert np.ptp(res.q, axis=0).max() > 0.05  # it moved
    # the logged acceleration a_k^+ is MuJoCo's qacc at the logged state too
    for k in range(0, len(res.t), 100):
        d.qpos[:], d.qvel[:] = res.q[k], res.v[k]
        d.qfrc_applied[:] = res.tau_applied[k] - res.friction[k]
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.qacc, res.a[k], rtol=0,
                                   atol=1e-10 * max(1.0, np.max(np.abs(res.a[k]))))
    m.opt.timestep = T / substeps
    if integrator == "rk4":  # MuJoCo's classic RK4 with the torque held over the step
        m.opt.integrator = int(mujoco.mjtIntegrator.mjINT_RK4)
    d.qpos[:], d.qvel[:] = res.q[0], res.v[0]
    d.qfrc_applied[:] = 0.0
    mujoco.mj_forward(m, d)
    dq = dv = 0.0
    for k in range(len(res.t) - 1):
        d.qfrc_applied[:] = res.tau_applied[k] - (res.friction[k] if substeps == 1 else 0.0)
        for _ in range(substeps):
            mujoco.mj_step(m, d)
        dq = max(dq, float(np.max(np.abs(d.qpos - res.q[k + 1]))))
        dv = max(dv, float(np.max(np.abs(d.qvel - res.v[k + 1]))))
    assert dq < 1e-10 and dv < 1e-9, (dq, dv)
