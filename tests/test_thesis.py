"""The new claims' criteria (C7 noise, C8 Section VI) and their building blocks, fast."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tddob.model.robot import Robot, reflected_inertias
from tddob.paper import large_amplitude as la
from tddob.paper import noise_study as ns
from tddob.paper import report


def test_chatter_is_the_std_of_white_torque_noise_and_zero_for_smooth_torque() -> None:
    rng = np.random.default_rng(0)
    tau = 3.0 * rng.standard_normal((200_000, 2)) + np.linspace(0, 1, 200_000)[:, None]
    assert ns.chatter(tau) == pytest.approx([3.0, 3.0], rel=0.01)
    assert np.all(ns.chatter(np.linspace(0, 10, 1000)[:, None]) < 0.01)


def test_accelerometer_sigma_is_density_over_the_nyquist_band() -> None:
    assert ns.accel_sigma(0.01, 1e-3) == pytest.approx(0.01 * math.sqrt(500.0))
    assert ns.accel_sigma(0.0, 1e-3) == 0.0


def _study(td: dict[float, tuple[float, float]], std: tuple[float, float]) -> ns.NoiseStudy:
    rows = [{"law": "tddob_accel", "sweep": "accel", "level": d, "seed": 0, "error": e,
             "chatter": c} for d, (e, c) in td.items()]
    for law in ("stddob_k1", "stddob_damped"):
        rows.append({"law": law, "sweep": "encoder", "level": ns.BASE_COUNTS, "seed": 0,
                     "error": std[0], "chatter": std[1]})
    return ns.NoiseStudy(T=1e-3, rows=rows, densities=tuple(td), counts=(ns.BASE_COUNTS,),
                         seeds=(0,))


def test_noise_verdict_follows_its_stated_criterion() -> None:
    # TD DOB degrades 100x; STD DOB (0.01 rad, 1 N m) beats it from 1e-2 on: reproduced
    td = {0.0: (0.005, 0.01), 1e-3: (0.006, 0.1), 1e-2: (0.02, 2.0), 1.0: (0.1, 100.0)}
    assert ns.evaluate_noise_claim(_study(td, (0.01, 1.0)))["verdict"] == report.REPRODUCED
    # STD DOB only better at the top level: only at unrealistic noise
    v = ns.evaluate_noise_claim(_study(td, (0.05, 50.0)))["verdict"]
    assert v == ns.ONLY_UNREALISTIC
    # never better: not reproduced
    assert ns.evaluate_noise_claim(_study(td, (1.0, 500.0)))["verdict"] == report.NOT_REPRODUCED
    # TD DOB not degraded (< 2x): not reproduced even if STD DOB is better
    flat = {d: (0.1, 10.0) for d in td}
    assert ns.evaluate_noise_claim(_study(flat, (0.01, 1.0)))["verdict"] == report.NOT_REPRODUCED


def test_desktop_arm_inertia_from_its_stated_derivation() -> None:
    # independent derivation (the URDF's comment): link terms + N^2 Jm on the diagonal
    m1, c1, I1, m2, c2, I2, l1 = 0.80, 0.175, 2.44e-3, 0.40, 0.1219, 8.58e-4, 0.20
    r1, r2 = 2.3e-5 * 100**2, 1.9e-5 * 160**2
    robot = Robot.from_name("desktop_two_link")
    for q2 in (0.0, -math.radians(30)):
        M22 = I2 + m2 * c2**2
        M12 = M22 + m2 * l1 * c2 * math.cos(q2)
        M11 = I1 + m1 * c1**2 + m2 * l1**2 + 2 * m2 * l1 * c2 * math.cos(q2) + M22
        want = np.array([[M11 + r1, M12], [M12, M22 + r2]])
        assert np.allclose(robot.mass_matrix(np.array([0.3, q2])), want, atol=1e-12)
    assert np.allclose(np.diag(robot.mass_matrix(np.zeros(2))), [0.3, 0.5], atol=0.01)
    assert np.allclose(robot.model.armature, [r1, r2])


def test_reflected_inertia_is_read_from_drakes_transmission_extension() -> None:
    xml = ('<robot name="r" xmlns:drake="http://drake.mit.edu"><transmission name="t">'
           '<joint name="j"/><actuator name="a"><drake:rotor_inertia value="2e-5"/>'
           '<drake:gear_ratio value="50"/></actuator></transmission></robot>')
    assert reflected_inertias(xml) == {"j": pytest.approx(0.05)}
    assert reflected_inertias('<robot name="r"/>') == {}


def test_growth_fit_recovers_an_exponential_envelope() -> None:
    t = np.arange(0.05, 10, 0.1)
    env = np.where(t < 2, np.exp(-2 * t), np.exp(-4) * np.exp(0.6 * (t - 2)))
    assert la.fit_growth(t, np.minimum(env, 1.0), lo=1e-6, hi=0.1) == pytest.approx(0.6, rel=1e-6)


class _Run:
    """The parts of a Result that the Section VI criterion reads."""

    def __init__(self, scale: float, diverged_at: float | None = None) -> None:
        self.t = np.arange(0, 5.0, 1e-3)
        self.error = scale * np.exp(-2.0 * self.t)[:, None] * np.array([0.785, -0.52])
        self.v = np.zeros_like(self.error)
        self.tau_applied = np.ones_like(self.error)
        self.diverged_at = diverged_at


def test_section6_comparable_criterion() -> None:
    from tddob.paper import section6

    def verdict(td: _Run, st: _Run) -> str:
        return section6.evaluate_section6({"tddob": [td], "stddob": [st]}, 1e-3)["verdict"]

    assert verdict(_Run(1.0), _Run(1.5)) == report.REPRODUCED
    assert verdict(_Run(1.0), _Run(2.5)) == report.NOT_REPRODUCED  # RMS ratio > 2
    assert verdict(_Run(1.0), _Run(1.0, diverged_at=2.0)) == report.NOT_REPRODUCED
    assert verdict(_Run(400.0), _Run(400.0)) == report.NOT_REPRODUCED  # not settled


def test_fast_oscillation_is_drawn_as_an_envelope_and_a_slow_one_as_a_line() -> None:
    from matplotlib.figure import Figure

    t = np.linspace(0, 5, 5001)
    ax = Figure().subplots()
    report._envelope_or_line(ax, t, np.sin(2 * np.pi * 26 * t), report._STYLES[0], "fast")
    assert len(ax.collections) == 1  # the min-max band
    ax = Figure().subplots()
    report._envelope_or_line(ax, t, np.exp(-t), report._STYLES[0], "slow")
    assert not ax.collections and len(ax.lines) == 1


def test_armature_reaches_every_loop_path() -> None:
    # the single-arm and the batched loop give the same run on desktop_two_link, and it
    # differs from the same URDF without its transmissions (no reflected rotor inertia)
    import re

    from tddob.controllers import build
    from tddob.loop import simulate
    from tddob.loop.batched import simulate_batch
    from tddob.plant import Plant
    from tddob.references import Step

    robot = Robot.from_name("desktop_two_link")
    bare = Robot.from_urdf(re.sub(r"<transmission name=.*?</transmission>", "", robot.source.xml,
                                  flags=re.S))
    assert np.allclose(bare.model.armature, 0.0)

    def run(rb: Robot) -> np.ndarray:
        c = build("pd", nv=2, Mhat=np.diag([0.3, 0.5]), T=1e-3, Kp=80.0, Kd=40.0)
        return simulate(Plant(rb, tau_limit=None), c, Step([0.01, -0.01]), T=1e-3,
                        duration=0.2, q0=np.zeros(2), substeps=2).theta

    c = build("pd", nv=2, Mhat=np.diag([0.3, 0.5]), T=1e-3, Kp=80.0, Kd=40.0)
    two = simulate_batch([Plant(robot, tau_limit=None)] * 2, c, Step([0.01, -0.01]), T=1e-3,
                         duration=0.2, q0=np.zeros(2), substeps=2, seeds=[0, 1])
    one = run(robot)
    assert np.allclose(two[1].theta, one, atol=1e-13)
    other = run(bare)
    n = min(len(other), len(one))
    assert np.max(np.abs(other[:n] - one[:n])) > 1e-6


def test_peak_chatter_is_not_diluted_by_a_calm_tail() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(0, 20, 1e-3)
    tau = np.where(t[:, None] < 0.5, 50.0 * rng.standard_normal((t.size, 1)), 0.0)
    assert ns.chatter(tau)[0] < 12.0  # the whole-run RMS hides it
    assert ns.peak_chatter(t, tau)[0] == pytest.approx(50.0, rel=0.1)
