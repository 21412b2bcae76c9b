"""tddob.judgment.verdict: settling / growing / oscillating / saturated from the error envelope,
and the analysis' prediction at the run's configuration."""

from __future__ import annotations

import math

import numpy as np
import pytest

import tddob
from tddob.judgment.verdict import Verdict, envelope_verdict, fit_window

T = 1e-3
t = np.arange(0.0, 4.0 + T / 2, T)


def _col(x: np.ndarray) -> np.ndarray:
    return x.reshape(-1, 1)


@pytest.mark.parametrize("r", [0.3, 0.63, 2.0])
def test_a_growing_sinusoid_is_growing_at_its_rate(r):
    """e = 0.01 exp(r t) sin(2 pi 7 t): the fitted rate is r (by construction) to 5 %."""
    e = 0.01 * np.exp(r * t) * np.sin(2 * np.pi * 7 * t)
    de = np.gradient(e, T)
    v = envelope_verdict(t, _col(e), _col(de))
    assert v.kind == "growing" and not v.stable
    assert v.rate == pytest.approx(r, rel=0.05)
    assert "doubling every" in v.text()


def test_a_decaying_sinusoid_is_settling():
    e = 0.1 * np.exp(-1.5 * t) * np.sin(2 * np.pi * 3 * t)
    v = envelope_verdict(t, _col(e), _col(np.gradient(e, T)))
    assert v.kind == "settling" and v.stable and v.rate == pytest.approx(-1.5, rel=0.05)


def test_a_sustained_oscillation_is_oscillating_with_its_frequency():
    e = 0.02 * np.sin(2 * np.pi * 5 * t)
    v = envelope_verdict(t, _col(e), _col(np.gradient(e, T)))
    assert v.kind == "oscillating" and v.stable
    assert v.freq == pytest.approx(5.0, rel=0.1)


def test_an_error_creeping_to_a_steady_offset_is_not_growing():
    """PD under gravity: |e| rises to its offset while |ė| decays: settling."""
    e = 0.05 * (1 - np.exp(-2.0 * t))
    v = envelope_verdict(t, _col(e), _col(np.gradient(e, T)))
    assert v.kind == "settling"
    # without the error rate the same envelope reads as growing: the rule needs ė
    assert envelope_verdict(t[:800], _col(e[:800])).kind == "growing"


def test_zero_error_short_runs_and_saturation():
    z = np.zeros((t.size, 2))
    assert envelope_verdict(t, z, z).kind == "settling"
    assert envelope_verdict(t[:10], z[:10]).kind == "undetermined"
    assert envelope_verdict(t[:10], z[:10], diverged=True).kind == "diverged"
    clipped = np.ones(t.size, bool)
    v = envelope_verdict(t, z + 1.0, z, clipped=clipped)
    assert v.kind == "saturated" and v.saturated == 1.0 and not v.stable


def test_the_fit_window_is_the_second_half_of_the_rest():
    vr = np.zeros((t.size, 1))
    vr[:1000] = 1.0  # moving for 1 s of 4
    assert fit_window(t, vr, np.zeros_like(vr)) == (1000 + (t.size - 1000) // 2, t.size)
    assert fit_window(t, np.ones_like(vr), vr)[0] == t.size // 2  # moves to the end


def test_verdict_dict_round_trip():
    v = Verdict("growing", 0.6, (2.5, 5.0), (0.03, 0.11), math.nan, 0.0, {"stable": False,
                                                                         "rho": 1.0006,
                                                                         "growth": 0.63},
                "n")
    w = Verdict.from_dict(v.to_dict())
    assert w.kind == v.kind and w.rate == v.rate and math.isnan(w.freq)
    assert w.predicted == v.predicted and w.agrees is True


def _readme_run(D: float):
    robot = tddob.Robot.from_name("two_link")
    Mhat = tddob.model.inertia.constant_part(robot)
    plant = tddob.Plant(robot, friction=tddob.Friction(Fc=5.0, Fv=3.0), tau_limit=None)
    ctrl = tddob.build("stddob", nv=2, Mhat=Mhat, T=1e-3, Kp=80.0, Kd=40.0, K=2.0, D=D)
    return tddob.simulate(plant, ctrl, tddob.Step([1.355, 0.7854]), T=1e-3, duration=5.0,
                          q0=np.array([0.7854, -0.7854]))


def test_the_old_readme_example_is_growing_as_the_analysis_predicts(tmp_path):
    """STD DOB k = 2, no damping (the README's old example): completed but growing, so not
    a success; the envelope rate (simulation) and the analysis' growth (eigenvalues of the
    linearised loop, an independent computation) agree to 10 %."""
    res = _readme_run(0.0)
    v = res.verdict
    assert not res.success and res.diverged_at is None and not res.stable
    assert v.kind == "growing"
    assert "GROWING" in res.message
    assert v.predicted is not None and v.predicted["stable"] is False
    assert v.rate == pytest.approx(v.predicted["growth"], rel=0.1)
    assert v.agrees is True
    loaded = tddob.Result.load(res.save(tmp_path / "r.npz"))
    assert loaded.equals(res) and loaded.verdict == v


def test_damping_makes_it_settle_and_the_prediction_agrees():
    res = _readme_run(10.0)
    v = res.verdict
    assert res.stable and v.kind == "settling" and v.rate < 0
    assert v.predicted["stable"] is True and v.agrees is True
    assert res.message == "completed"


def test_a_result_without_a_stored_verdict_computes_one():
    res = _readme_run(0.0)
    md = dict(res.metadata)
    md.pop("verdict")
    old = tddob.Result(**{f: getattr(res, f) for f in tddob.result.ARRAY_FIELDS},
                       metadata=md, success=True)
    assert old.verdict.kind == "growing" and old.verdict.predicted is None


def test_velocity_violations_name_the_joints_the_peak_and_the_first_instant():
    from tddob.loop.contract import velocity_violations

    tt = np.arange(5) * 0.1
    v = np.array([[0, 0], [1, 0], [3, -1], [1, -4], [0, 0]], float)
    out = velocity_violations(tt, v, np.array([2.0, np.inf]), ["a", "b"])
    assert out["exceeded"] and out["joints"] == ["a"] and out["samples"] == 1
    assert out["first_t"] == pytest.approx(0.2) and out["max_ratio"] == pytest.approx(1.5)
    assert not velocity_violations(tt, v, np.array([np.inf, np.inf]), ["a", "b"])["exceeded"]


def test_velocity_violations_peak_is_the_max_of_abs_v_over_the_limit():
    """max_ratio is max over rows and joints of |v| / limit bit for bit (read without |v|'s
    copy), for all-negative, all-zero (-0.0) and NaN columns too."""
    from tddob.loop.contract import velocity_violations

    rng = np.random.default_rng(3)
    lim = np.array([2.0, 1.0, np.inf, 3.0])
    for k in range(300):
        v = rng.standard_normal((int(rng.integers(1, 40)), 4)) * 0.5
        v[:, 1] = -np.abs(v[:, 1]) if k % 2 else -0.0
        if k % 5 == 0:
            v[int(rng.integers(0, len(v))), 3] = np.nan
        out = velocity_violations(np.arange(len(v)) * 0.1, v, lim, list("abcd"))
        want = float((np.abs(v).max(axis=0)[[0, 1, 3]] / lim[[0, 1, 3]]).max())
        assert (np.isnan(out["max_ratio"]) and np.isnan(want)) or out["max_ratio"] == want
        assert math.copysign(1.0, out["max_ratio"]) == math.copysign(1.0, want)


def test_the_robot_facts_a_result_reads_follow_the_model():
    """tddob.loop.outcome.robot_facts is computed once per Robot and again when its model's
    limits change; its arrays are read only (shared by every Result of the Robot)."""
    from tddob.loop.outcome import robot_facts
    from tddob.model.robot import Robot

    robot = Robot.from_name("two_link")
    f = robot_facts(robot)
    assert robot_facts(robot) is f and f["joint_names"] == robot.joint_names
    assert np.array_equal(f["velocity_limits"], robot.velocity_limits)
    with pytest.raises(ValueError):
        f["velocity_limits"][0] = 0.0
    v = robot.model.velocityLimit.copy()
    v[0] = 2.5
    robot.model.velocityLimit = v
    g = robot_facts(robot)
    assert g is not f and g["velocity_limits"][0] == 2.5
    assert np.array_equal(g["position_limits"][1], robot.position_limits[1])


def test_a_run_over_the_urdf_velocity_limit_says_so():
    """two_link's URDF allows 10 rad/s; a stiff PD across 1.5 rad passes it."""
    robot = tddob.Robot.from_name("two_link")
    ctrl = tddob.build("pd", nv=2, Mhat=tddob.model.inertia.constant_part(robot), T=1e-3,
                       Kp=2500.0, Kd=20.0)
    res = tddob.simulate(tddob.Plant(robot), ctrl, tddob.Step([1.5, 0.0]), T=1e-3,
                         duration=0.5, q0=np.zeros(2))
    vl = res.metadata["velocity_limit"]
    assert vl["exceeded"] and vl["max_ratio"] > 1 and "velocity limit exceeded" in res.message
    assert np.max(np.abs(res.v)) == pytest.approx(10.0 * vl["max_ratio"])


def test_a_growing_std_dob_names_its_parameters_and_a_remedy_that_works():
    """The old README run: the message names the parameters that move the unstable
    eigenvalue (sensitivities) and a remedy; the loop at that remedy is stable by the
    eigenvalues of the linearised loop (linearised again, independently of the scan)."""
    import re

    from tddob.analysis import LinearPlant, linearize

    res = _readme_run(0.0)
    cause = res.message.split("likely cause: ")[1]
    assert "the parameters that move its unstable eigenvalue most" in cause
    name, value = re.search(r"remedy (Kd|Kp|D|K) = ([0-9.e+-]+) \(verified", cause).groups()
    robot = tddob.Robot.from_name("two_link")
    kw = {"Kp": 80.0, "Kd": 40.0, "K": 2.0, "D": 0.0, name: float(value)}
    ctrl = tddob.build("stddob", nv=2, Mhat=tddob.model.inertia.constant_part(robot), T=1e-3,
                       **kw)
    lin = linearize(ctrl, LinearPlant.from_robot(robot, [1.355, 0.7854], viscous=3.0,
                                                 gravity="linearised"))
    assert lin.stable


def test_a_diverging_td_dob_names_the_tde_condition():
    """TD DOB (sensor) with eq. (24)'s M̂ on the paper's move: the TDE condition fails
    (worst 1 + sqrt 2 on the workspace) and the run diverges; the message says so."""
    robot = tddob.Robot.from_name("two_link")
    ctrl = tddob.build("tddob", nv=2, Mhat=tddob.model.inertia.constant_part(robot), T=1e-3,
                       Kp=80.0, Kd=40.0, accel="sensor")
    res = tddob.simulate(tddob.Plant(robot, friction=tddob.Friction(Fc=5.0, Fv=3.0),
                                     tau_limit=None),
                         ctrl, tddob.Step([1.355, 0.7854]), T=1e-3, duration=2.0,
                         q0=np.array([0.7854, -0.7854]))
    assert not res.success
    assert "the TDE condition rho(I - M(q)^-1 M̂) < 1 fails" in res.message
    assert "remedy alpha = " in res.message  # the scale of M̂, verified by the analysis


def test_compare_table_marks_unverified_gains():
    from tddob.compare import CompareResult

    row = {"controller": "pd", "move": "quintic", "rms_error": 1.0, "max_error": 2.0,
           "ss_error": 0.1, "diverged": True, "diverged_at": 0.5, "saturated": 0.0,
           "growth_lin": 1.0, "verdict": "diverged", "gains_verified": False}
    table = CompareResult("x", [row, {**row, "gains_verified": True}], {}).table()
    assert "UNVERIFIED" in table and "| verified |" in table and "verdict" in table


def test_a_chatter_far_below_the_runs_error_is_settling_not_oscillating():
    """A 10 nrad sustained oscillation after an error of 0.5 rad: below REL_OSCILLATION of
    the run's largest error, so settled (as compare's TD DOB rows on two_link are)."""
    e = 1e-8 * np.sin(2 * np.pi * 50 * t)
    e[:100] = 0.5
    assert envelope_verdict(t, _col(e), _col(np.gradient(e, T)), start=t.size // 2
                            ).kind == "settling"
    e[:100] = 1e-7  # the same chatter after a small move is an oscillation
    assert envelope_verdict(t, _col(e), _col(np.gradient(e, T)), start=t.size // 2
                            ).kind == "oscillating"


def test_a_remembered_prediction_is_asked_by_content_and_handed_out_as_a_copy():
    """tddob.judgment.prediction.predict remembers its answer per model, spec, plant, q and
    law: the same question gets an equal answer that the caller may change without changing
    the next one; a spec that differs in one number of M̂ is analysed anew."""
    from tddob.judgment.prediction import predict

    res = _readme_run(10.0)
    md = res.metadata
    q = md["verdict"]["predicted"]["q"]
    a = predict(tddob.Robot.from_name("two_link"), md["controller"], md["plant"], q)[0]
    robot = tddob.Robot.from_name("two_link")
    first = predict(robot, md["controller"], md["plant"], q)[0]
    again = predict(robot, md["controller"], md["plant"], q)[0]
    assert first == again == a and first is not again
    again["rho"] = -1.0
    again["q"][0] = 99.0  # a nested list: the copy is deep
    assert predict(robot, md["controller"], md["plant"], q)[0] == first
    other = {**md["controller"], "Mhat": [[2 * x for x in row] for row in md["controller"]["Mhat"]]}
    assert predict(robot, other, md["plant"], q)[0]["rho"] != first["rho"]


def _same_evidence(a, b) -> None:
    assert (a is None) == (b is None)
    if a is None:
        return
    for name in ("start", "window", "span", "freq", "amplitude", "swing_peak", "crossings",
                 "e_peak"):
        x, y = getattr(a, name), getattr(b, name)
        assert x == y or (x != x and y != y), name  # (NaN: no frequency)
    for name in ("edges", "centres", "env", "env_d"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    ta, tb = a.torque, b.torque
    assert (ta.at_limit, ta.at_limit_last) == (tb.at_limit, tb.at_limit_last)
    for name in ("step", "span", "var", "tau"):
        assert np.array_equal(getattr(ta, name), getattr(tb, name)), name


def test_batch_evidence_is_each_run_s_evidence_bit_for_bit():
    """batch_evidence over stacked (B, N, nv) arrays gives each run's evidence() exactly
    (growing, decaying, clipped and ringing runs; one with a NaN in its window: None, its
    own evidence decides; one whose NaN is before the window), and fit_starts is each
    run's fit_window start."""
    from tddob.judgment.verdict import batch_evidence, evidence, fit_starts

    rng = np.random.default_rng(3)
    B, N, nv = 6, 1201, 3
    tt = np.arange(N) * 1e-3
    growth = np.array([2.0, -1.0, 0.0, 0.5, -3.0, 1.0])[:, None, None]
    e = 0.01 * np.exp(growth * tt[None, :, None]) * np.sin(
        2 * np.pi * rng.uniform(3, 30, (B, 1, nv)) * tt[None, :, None])
    e += 1e-6 * rng.standard_normal((B, N, nv))
    de = np.gradient(e, axis=1) / 1e-3
    tau_cmd = 50 * rng.standard_normal((B, N, nv)) + 20 * e
    tau = tau_cmd.copy()
    tau[2] = np.clip(tau_cmd[2], -40.0, 40.0)  # clipped
    tau[3, -50:, 1] = tau_cmd[3, -50:, 1] * 0.5  # clipped in the last piece only
    e[4, 900, 2] = np.nan  # in the window: that run's own path
    e[5, 10, 0] = np.nan  # before it
    for start in (0, 600, N - 25):
        got = batch_evidence(tt, e, de, tau, tau_cmd, start)
        for b in range(B):
            _same_evidence(got[b], evidence(tt, e[b], de[b], start=start, tau=tau[b],
                                             tau_cmd=tau_cmd[b]))
        assert (got[4] is None) == (start <= 900)
    assert batch_evidence(tt, e, de, tau, tau_cmd, N - 10) == [None] * B  # too few rows
    v_ref = np.zeros((B, N, nv))
    v_ref[1, :300] = 1.0
    v_ref[2, :1100, 2] = 1.0  # moving to within a fifth of the end: the second half
    a_ref = np.zeros((B, N, nv))
    a_ref[3, 700, 0] = np.nan
    starts = fit_starts(v_ref, a_ref)
    assert starts.tolist() == [fit_window(tt, v_ref[b], a_ref[b])[0] for b in range(B)]
    assert len(set(starts.tolist())) == 3  # (the run moving to near its end: the default)
