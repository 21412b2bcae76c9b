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


def _row(law: str, sweep: str, level: object, e: float, c: float, *, step: str = "h",
         drift: float = 1.0) -> dict:
    """One run's measures; ``drift``: the ratio of the window's second half to its first."""
    return {"law": law, "sweep": sweep, "level": level, "seed": 0, "step": step, "error": e,
            "chatter": c, "error_first": e, "error_second": e * drift, "chatter_first": c,
            "chatter_second": c * drift, "transient_error": 0.3, "transient_peak_chatter": 5.0}


def _study(td: dict[float, tuple[float, float]], std: tuple[float, float], *,
           damped: tuple[float, float] | None = None,
           exact: dict[str, tuple[float, float]] | None = None, drift: float = 1.0,
           half: dict[float, tuple[float, float]] | None = None) -> ns.NoiseStudy:
    """TD DOB's (error, chatter) per density, the paper's STD DOB's (and the damped one's,
    default the same) at the base encoder, and each law's noise-free run (default: TD DOB
    1e-7 rad / 1e-8 N m, the STD DOBs 1e-5 rad / 0.02 N m: TD DOB wins without noise)."""
    exact = {"tddob_accel": (1e-7, 1e-8), "stddob_k1": (1e-5, 0.02),
             "stddob_damped": (1e-5, 0.02), **(exact or {})}
    rows = [_row("tddob_accel", "accel", d, e, c, drift=drift) for d, (e, c) in td.items()]
    for law, v in (("stddob_k1", std), ("stddob_damped", damped or std)):
        rows.append(_row(law, "encoder", ns.BASE_COUNTS, *v))
    rows += [_row(law, "exact", None, *v) for law, v in exact.items()]
    if half is not None:  # the same at h / 2, TD DOB's values replaced
        rows += [dict(r, step="h/2") for r in rows if r["sweep"] != "accel"]
        rows += [_row("tddob_accel", "accel", d, e, c, step="h/2") for d, (e, c) in half.items()]
    return ns.NoiseStudy(T=1e-3, rows=rows, densities=tuple(td), counts=(ns.BASE_COUNTS,),
                         seeds=(0,))


TD = {0.0: (0.005, 0.01), 1e-3: (0.006, 0.1), 1e-2: (0.02, 2.0), 1.0: (0.1, 100.0)}


def test_noise_verdict_follows_its_stated_criterion() -> None:
    def verdict(*a: object, **kw: object) -> str:
        return ns.evaluate_noise_claim(_study(*a, **kw))["verdict"]  # type: ignore[arg-type]

    # TD DOB degrades 100x; STD DOB (0.01 rad, 1 N m) beats it from 1e-2 on: reproduced
    assert verdict(TD, (0.01, 1.0)) == report.REPRODUCED
    # STD DOB only better at the top level: only at unrealistic noise
    assert verdict(TD, (0.05, 50.0)) == ns.ONLY_UNREALISTIC
    # the paper's STD DOB never better, the damped one from the start: the damped reading
    assert verdict(TD, (1.0, 500.0), damped=(1e-3, 0.005)) == ns.DAMPED_ONLY
    # never better: not reproduced
    assert verdict(TD, (1.0, 500.0)) == report.NOT_REPRODUCED
    # TD DOB not degraded (< 2x): not reproduced even if STD DOB is better
    flat = {d: (0.1, 10.0) for d in TD}
    assert verdict(flat, (0.01, 1.0)) == report.NOT_REPRODUCED


def test_noise_criterion_fails_its_negative_control() -> None:
    # the same numbers, but STD DOB already beats TD DOB with exact sensors: its win is not
    # attributable to noise, so the claim is not reproduced
    study = _study(TD, (0.01, 1.0), exact={"tddob_accel": (1e-3, 2.0)})
    c = ns.evaluate_noise_claim(study)
    assert c["verdict"] == report.NOT_REPRODUCED
    assert c["numbers"]["paper_stddob_beats_tddob_without_noise"] is True
    # and the criterion applied to the noise-free runs themselves fails, as it must
    ok = ns.evaluate_noise_claim(_study(TD, (0.01, 1.0)))
    assert ok["numbers"]["negative_control_verdict"] == report.NOT_REPRODUCED
    assert ok["numbers"]["negative_control_fails"] is True
    free = ns.noise_free_control(_study(TD, (0.01, 1.0)))
    assert {r["error"] for r in free.select(law="tddob_accel", sweep="accel")} == {1e-7}


def test_noise_criterion_refuses_a_window_that_has_not_settled() -> None:
    # a transient (the window's second half 3x below its first, as over [2, 3] s of TD DOB's
    # -2.1 1/s pole) is not a steady state: not reproduced, and the numbers say why
    c = ns.evaluate_noise_claim(_study(TD, (0.01, 1.0), drift=1 / 3))
    assert c["verdict"] == report.NOT_REPRODUCED
    assert c["numbers"]["tddob_settled"] is False
    assert c["numbers"]["tddob_accel_rho0"]["stationarity"] == pytest.approx(3.0)


def test_noise_verdict_must_survive_half_the_plant_step() -> None:
    # at h / 2 TD DOB is no longer degraded: the verdict belongs to the integrator
    flat = {d: (0.1, 10.0) for d in TD}
    c = ns.evaluate_noise_claim(_study(TD, (0.01, 1.0), half=flat))
    assert c["numbers"]["verdict_at_h"] == report.REPRODUCED
    assert c["numbers"]["verdict_at_half_step"] == report.NOT_REPRODUCED
    assert c["verdict"] == ns.UNCONVERGED
    same = ns.evaluate_noise_claim(_study(TD, (0.01, 1.0), half=TD))
    assert same["verdict"] == report.REPRODUCED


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
    """The parts of a Result that the Section VI criterion reads: an exponential settle of
    ``scale`` x the move, an optional static error (a law without integral action) and white
    torque noise of std ``chatter`` [N m]."""

    def __init__(self, scale: float, diverged_at: float | None = None, *,
                 static: float = 0.0, chatter: float = 0.0) -> None:
        self.t = np.arange(0, 5.0, 1e-3)
        move = np.array([0.785, -0.52])
        self.error = (scale * np.exp(-2.0 * self.t)[:, None] + static) * move
        self.v = np.zeros_like(self.error)
        rng = np.random.default_rng(0)
        self.tau_applied = 1.0 + chatter * rng.standard_normal(self.error.shape)
        self.diverged_at = diverged_at


def _c8(**runs: list) -> dict:
    from tddob.paper import section6

    growth = runs.pop("growth", None)
    return section6.evaluate_section6(runs, 1e-3, growth=growth)  # type: ignore[arg-type]


def test_section6_criterion() -> None:
    assert _c8(tddob=[_Run(1.0)], stddob=[_Run(1.5)])["verdict"] == report.REPRODUCED
    assert _c8(tddob=[_Run(1.0)], stddob=[_Run(2.5)])["verdict"] == report.NOT_REPRODUCED  # RMS
    bad = _c8(tddob=[_Run(1.0)], stddob=[_Run(1.0, diverged_at=2.0)])
    assert bad["verdict"] == report.NOT_REPRODUCED
    assert _c8(tddob=[_Run(400.0)], stddob=[_Run(400.0)])["verdict"] == report.NOT_REPRODUCED


def test_section6_criterion_has_teeth() -> None:
    # plain PD (a static friction error of 5 % of the move) is the negative control: it fails
    c = _c8(tddob=[_Run(1.0)], stddob=[_Run(1.2)], pd=[_Run(1.0, static=0.05)])
    assert c["verdict"] == report.REPRODUCED
    assert c["numbers"]["pd_control_fails"] is True
    assert "0.5% of the move" in c["numbers"]["pd_control_why_not"]
    # a control that passes means the criterion cannot tell a DOB from no DOB: not reproduced
    c = _c8(tddob=[_Run(1.0)], stddob=[_Run(1.2)], pd=[_Run(1.1)])
    assert c["verdict"] == report.NOT_REPRODUCED and c["numbers"]["pd_control_fails"] is False
    # a chattering law does not track, however small its error
    c = _c8(tddob=[_Run(1.0)], stddob=[_Run(1.0, chatter=1.0)])
    assert c["verdict"] == report.NOT_REPRODUCED
    assert "chatters above 1% of the effort limit" in c["numbers"]["why_not"]["stddob"]
    # a slow linear growth that a 5 s run cannot show: the analysis decides
    c = _c8(tddob=[_Run(1.0)], stddob=[_Run(1.0)], growth={"tddob": -2.1, "stddob": 0.09,
                                                          "pd": -1.8})
    assert c["verdict"] == report.NOT_REPRODUCED


def test_section6_settling_time_is_when_the_error_stays_in_the_band() -> None:
    from tddob.paper import section6

    r = _Run(1.0)
    st = section6._settling_time(r, 0.02 * np.array([0.785, 0.52]))
    assert st == pytest.approx([math.log(50) / 2.0] * 2, abs=2e-3)  # exp(-2 t) = 0.02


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
