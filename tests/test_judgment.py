"""The judgment of a run (issue 19): each case of the issue's "Why", and one case of every
verdict kind, is a run whose verdict and analysis agree.

Oracles: the synthetic envelopes are built with known rates (by construction); the runs'
predictions are the exact discrete closed loops of tddob.analysis (an independent
eigen-analysis); the noise floors are checked against the run's own steady RMS; the
remedies are verified by linearising the loop again at the remedied value.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from tddob.analysis import LinearPlant, linearize
from tddob.analysis.spec import spec_from
from tddob.judgment.verdict import envelope_verdict
from tddob.loop.outcome import position_violations
from tddob.scenario import Scenario

T = 1e-3
t = np.arange(0.0, 4.0 + T / 2, T)


def _col(x: np.ndarray) -> np.ndarray:
    return x.reshape(-1, 1)


# ------------------------------------------------------------- the run's evidence alone
def test_a_slow_growth_under_a_decaying_transient_is_growing():
    """A 0.5 rad transient decaying at -1.5 1/s over a mode growing at +1.2 1/s from 1e-4:
    over [2, 4] s the all-pieces |e| fit is dominated by the transient (it decays); the
    worst evidence (|ė| over the last half of the pieces) is the growth. The old rule (the
    smaller of the |e| and |ė| fits) called it settling."""
    e = 0.5 * np.exp(-1.5 * t) * np.cos(2 * np.pi * 2 * t) + 1e-4 * np.exp(1.2 * t) * np.sin(
        2 * np.pi * 9 * t)
    v = envelope_verdict(t, _col(e), _col(np.gradient(e, T)), start=t.size // 2)
    assert v.kind == "growing", v.text()
    assert v.rate > 0.3 and v.rates["error_rate_late"] == pytest.approx(1.2, rel=0.25)
    assert min(v.rates["error"], v.rates["error_rate"]) < 0  # the old rule: settling


def test_a_bounded_noisy_floor_is_settling_not_growing():
    """White noise of 1e-4 rad whose std creeps up by 30 % over the window (a noisy
    steady state): above the legacy floor it reads growing; under the loop's floor it
    is bounded noise."""
    rng = np.random.default_rng(0)
    e = 1e-4 * (1 + 0.3 * t / t[-1]) * rng.standard_normal(t.size)
    de = np.gradient(e, T)
    assert envelope_verdict(t, _col(e), _col(de), start=t.size // 2).kind == "growing"
    v = envelope_verdict(t, _col(e), _col(de), start=t.size // 2, floor=5 * 1.3e-4)
    assert v.kind == "settling" and v.stable


def test_a_torque_chattering_between_its_limits_is_chattering_and_pinned_is_saturated():
    """The error settles; the torque alternates +-600 N m every sample against a 1000 N m
    limit (a step of 1200 N m per sample = 120 % of the limit): chattering. The same torque
    clipped at the limit at every sample: saturated."""
    e = 0.1 * np.exp(-2 * t)
    tau = 600.0 * (-1.0) ** np.arange(t.size)
    v = envelope_verdict(t, _col(e), _col(np.gradient(e, T)), tau=_col(tau),
                         tau_cmd=_col(tau), tau_limit=[1000.0])
    assert v.kind == "chattering" and not v.stable
    assert v.torque["chatter"] == pytest.approx(1.2, rel=1e-3)
    assert "stepping 1.2e+03 N m per sample" in v.text()
    pinned = np.full(t.size, 1000.0)
    s = envelope_verdict(t, _col(e), _col(np.gradient(e, T)), tau=_col(pinned),
                         tau_cmd=_col(pinned * 3), tau_limit=[1000.0])
    assert s.kind == "saturated" and s.saturated == 1.0 and s.cause == "actuator"


def test_a_limit_cycle_gives_its_amplitude_and_frequency():
    e = 0.02 * np.sin(2 * np.pi * 5 * t)
    v = envelope_verdict(t, _col(e), _col(np.gradient(e, T)))
    assert v.kind == "oscillating"
    assert v.amplitude == pytest.approx(0.02, rel=1e-3) and v.freq == pytest.approx(5, rel=0.1)
    assert "a limit cycle of amplitude 0.02 at 5" in v.text()


def test_position_violations_name_the_joint_the_value_and_the_range():
    tt = np.arange(4) * 0.1
    th = np.array([[0, 0], [1, 0], [-9.5, 0.2], [0, 0]], float)
    out = position_violations(tt, th, np.array([-3.05, -1.0]), np.array([3.05, 1.0]), ["a", "b"])
    assert out["exceeded"] and out["joints"] == ["a"] and out["samples"] == 1
    assert out["worst"]["a"]["value"] == -9.5
    assert "a reaches -9.5 against [-3.05, 3.05]" in out["text"]


# ------------------------------------------------------------------ the runs
def _lin(sc: Scenario):
    b = sc.build()
    fr = b.plant.friction
    lp = LinearPlant.from_robot(b.robot, b.q_goal, viscous=0.0 if fr is None else fr.Fv,
                                gravity="linearised")
    return linearize(spec_from(b.controller), lp)


def test_torque_ignored_the_default_std_dob_chatters_at_its_limits():
    """`tddob simulate two_link --controller stddob`: the torque swings limit to limit
    (stepping ~100 N m per sample). The analysis: unstable (+1 1/s); the limits bound it."""
    sc = Scenario(robot="two_link", controller="stddob")
    r = sc.run()
    v = r.verdict
    assert v.kind == "chattering" and not r.success and "CHATTERING" in r.message
    assert v.torque["chatter"] > 0.05 and v.torque["at_limit"] > 0
    lin = _lin(sc)
    assert not lin.stable and v.predicted["growth"] == pytest.approx(lin.growth)
    assert v.agrees is True and v.cause == "actuator"


def test_torque_ignored_the_damped_std_dob_rings_and_the_analysis_says_why():
    """`stddob:K=2,D=10`: the torque swings +-700 N m without reaching the limit: the
    ringing of a mode the analysis predicts (stable, ~35 Hz, time constant ~7.6 s, longer
    than the 3 s run)."""
    sc = Scenario(robot="two_link", controller="stddob", params={"K": 2.0, "D": 10.0})
    r = sc.run()
    v = r.verdict
    assert v.kind == "chattering" and v.torque["at_limit"] == 0 and not r.success
    lin = _lin(sc)
    assert lin.stable and -1 / lin.growth > 3.0  # the slowest mode outlasts the run
    assert v.agrees is True and "ringing of the loop's slowest mode" in v.text()


def _std_dob_growth(D: float, duration: float) -> Scenario:
    return Scenario(robot="two_link", controller="stddob", params={"D": D}, friction="paper",
                    tau_limit="none", reference="paper", duration=duration)


def test_growth_hidden_a_slow_predicted_growth_is_undetermined_with_the_run_it_needs():
    """STD DOB, paper friction, D = 4.5: the analysis predicts +0.085 1/s; over 5 s the run
    cannot show it: undetermined, with the length that would."""
    sc = _std_dob_growth(4.5, 5.0)
    r = sc.run()
    v = r.verdict
    g = v.predicted["integrated"]["growth"]  # the loop as integrated (Euler at h = T)
    assert g == pytest.approx(_lin(sc).growth, rel=0.05) and 0.02 < g < 0.2
    assert v.kind == "undetermined" and math.isfinite(v.needs) and v.needs > 5.0
    assert f"the analysis predicts {g:+.3g} 1/s; run >= " in v.text()
    assert "UNDETERMINED" in r.message


def test_growth_shown_over_a_long_enough_run_is_growing_at_the_predicted_rate():
    """D = 2 (+0.39 1/s) over 20 s: growing, at a rate within 35 % of the prediction (the
    Coulomb friction the analysis leaves out makes the difference)."""
    sc = _std_dob_growth(2.0, 20.0)
    g = _lin(sc).growth
    v = sc.run().verdict
    assert v.kind == "growing" and v.agrees is True
    assert v.rate == pytest.approx(g, rel=0.35)


@pytest.mark.parametrize("noise,params,rtol", [
    ({"acceleration": 1e-2, "counts_per_rev": 65536}, {}, 0.15),
    ({"counts_per_rev": 65536}, {"accel": "estimated"}, 1.5),
    ({"acceleration": 1e-2}, {}, 0.15),
])
def test_noise_a_bounded_floor_is_settling_and_the_floor_is_the_loops(noise, params, rtol):
    """TD DOB (alpha M̂) with an accelerometer and a 2^16 encoder, with q̈ from the encoder,
    with accelerometer noise 1e-2: the steady state is a floor, not growth; the predicted
    torque RMS matches the run's over its last 4 s to 15 %. With q̈ the second difference
    of the encoder, the quantisation is not the white noise the linear model takes (the run
    is 2x the prediction): the floor is an order of magnitude, checked to a factor 2.5."""
    sc = Scenario(robot="two_link", controller="tddob", params=params, mhat_scale="tde_safe",
                  noise=noise, duration=8.0, tau_limit="none")
    r = sc.run()
    v = r.verdict
    assert v.kind == "settling" and v.agrees is True and r.success, v.text()
    assert v.floor["source"] == "analysis"
    w = r.t > 4.0
    run_rms = (r.tau_applied[w] - r.tau_applied[w].mean(axis=0)).std(axis=0)
    np.testing.assert_allclose(run_rms, v.floor["torque_rms"], rtol=rtol)


@pytest.mark.slow
def test_the_integrator_s_instability_is_named_and_never_blamed_on_the_controller():
    """Panda, PD, Fv = 20: at h = T semi-implicit Euler is unstable on the wrist; the exact
    ZOH loop is stable. The message says it is the integrator's; the default step settles."""
    sc = Scenario(robot="panda", controller="pd", friction={"Fv": 20.0}, duration=0.5)
    r = sc.replace(substeps=1).run()
    v = r.verdict
    assert not r.success and v.kind == "diverged" and v.cause == "integrator"
    assert v.predicted["stable"] and not v.predicted["integrated"]["stable"]
    assert "the integrator's, not the controller's" in r.message
    assert "likely cause" not in r.message  # nothing blames the controller
    auto = sc.run()
    assert auto.verdict.predicted["integrated"]["stable"] and auto.verdict.agrees is not False


@pytest.mark.slow
def test_joint_range_a_td_dob_driving_a_joint_out_of_its_range_is_flagged():
    """TD DOB with the constant-part M̂ on the Panda: unstable (the analysis: +2.96e3 1/s),
    held by the torque limits, drives joints past the URDF's range: flagged, not a success."""
    sc = Scenario(robot="panda", controller="tddob", duration=1.0)
    r = sc.run()
    pl = r.metadata["position_limit"]
    assert pl["exceeded"] and "position range exceeded" in r.message and not r.success
    assert r.verdict.kind == "saturated" and r.verdict.agrees is True
    assert not _lin(sc).stable


def test_wrong_cause_k_1e12_names_k_and_a_verified_remedy():
    """`stddob:K=1e12` fails; the diagnosis names K first (not D) and gives a remedy the
    analysis verifies: linearising again at the remedy is stable. The reference loop (the
    oracle) and the compiled kernel hold it at the torque limits (saturated); the fused
    loop's state overflows within 7 ms (diverged): the diagnosis is the same on every loop."""
    sc = Scenario(robot="two_link", controller="stddob", params={"K": 1e12})
    r = sc.run()
    assert not r.success and (r.diverged_at is not None or r.verdict.kind == "saturated")
    oracle = sc.replace(loop="reference").run()
    assert oracle.verdict.kind == "saturated" and oracle.diverged_at is None
    assert oracle.message.split("likely cause: ")[1] == r.message.split("likely cause: ")[1]
    cause = r.message.split("likely cause: ")[1]
    assert cause.split("most: ")[1].startswith("K = 1e+12")
    m = re.search(r"remedy K = ([0-9.e+-]+), D = ([0-9.e+-]+) \(verified", cause)
    assert m, cause
    fixed = sc.replace(params={"K": float(m.group(1)), "D": float(m.group(2))})
    assert _lin(fixed).stable


def test_every_verdict_kind_of_a_run_is_reachable_and_stable_kinds_are_successes():
    from tddob.judgment.verdict import KINDS

    settle = Scenario(robot="two_link", controller="pd").run()
    assert settle.verdict.kind == "settling" and settle.success and settle.message == "completed"
    assert settle.verdict.agrees is True
    assert set(KINDS) == {"settling", "growing", "oscillating", "saturated", "chattering",
                          "diverged", "undetermined"}
