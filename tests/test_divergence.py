"""Divergence is always detected and reported with its time; random parameters never crash.

* every registered controller with an unstable gain (Kd T = 5: the discrete loop's
  velocity feedback overshoots) diverges, and ``diverged_at`` is exactly the first
  sampling instant whose state leaves the bounds: checked independently by re-running
  with bounds of 1e150 and finding that instant in the logged state;
* the same on both strategies of ``simulate`` (fused and reference), with decimated
  logging, sub-steps and RK4; a controller or a disturbance that turns NaN / inf
  mid-run; a start outside the bounds (diverged at t = 0, no rows);
* the report: ``success`` False, the message says "diverged at t = ...", the arrays hold
  only finite rows before it, save/load keeps it, ``tddob simulate`` exits 1 with the
  time in its JSON;
* sweeps (:mod:`tddob.sweep`, when present): a diverging case is a row with status
  "diverged" and the same time as ``simulate``;
* hypothesis: mutated T, substeps, gains, K, D, friction, durations, q0 (inside and
  outside the limits) give a Result (success, or a clean divergence) or a TddobError,
  never another exception, never NaN in a Result, never a hang.
"""

from __future__ import annotations

import functools
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tddob import metrics
from tddob.controllers import CONTROLLERS, build
from tddob.errors import TddobError
from tddob.loop import simulate
from tddob.model import inertia
from tddob.model.robot import Robot
from tddob.plant import Friction, Plant
from tddob.references import Step
from tddob.result import ARRAY_FIELDS, Result

_simulate = simulate

Q0 = np.array([0.7854, -0.7854])
QD = np.array([1.355, 0.7854])  # the paper's move
T = 1e-3
UNSTABLE = {"Kp": 80.0, "Kd": 5000.0}  # Kd T = 5: the sampled velocity loop overshoots
FREE = 1e150  # bounds that never trigger before the state overflows


def Unlimited(robot: Robot, **kw: object) -> Plant:
    """A Plant with the torque limits off: these loops must be free to diverge (with the
    URDF's limits, on by default, they saturate instead)."""
    return Plant(robot, tau_limit=None, **kw)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot.from_name("two_link")


@pytest.fixture(scope="module")
def mhat(robot: Robot) -> np.ndarray:
    return inertia.constant_part(robot)


def controller(name: str, robot: Robot, mhat: np.ndarray, **kw: Any) -> Any:
    args: dict[str, Any] = {"nv": 2, "T": T, **UNSTABLE}
    if CONTROLLERS[name].needs_robot:
        args["robot"] = robot
    else:
        args["Mhat"] = mhat
    args.update(kw)
    return build(name, **args)


def first_violation(res: Result, q_bound: float, v_bound: float) -> float | None:
    """The first logged instant with |theta| > q_bound or |v| > v_bound (independent)."""
    bad = (np.abs(res.theta) > q_bound).any(axis=1) | (np.abs(res.v) > v_bound).any(axis=1)
    idx = np.flatnonzero(bad)
    return float(res.t[idx[0]]) if idx.size else None


def assert_clean(res: Result, *, skip: tuple[str, ...] = ()) -> None:
    """A Result with only finite values, whose flags agree with each other."""
    for name in ARRAY_FIELDS:
        if name in skip:
            continue
        arr = getattr(res, name)
        if arr is not None:
            assert np.all(np.isfinite(arr)), f"{name} holds non-finite values"
            assert arr.shape[0] == len(res)
    if res.success:
        assert res.diverged_at is None
    if res.diverged_at is not None:  # (a completed loop that misbehaves is no success)
        assert not res.success and math.isfinite(res.diverged_at)
        assert f"diverged at t = {res.diverged_at:.6g} s" in res.message
        assert "\n" not in res.message
        if len(res):
            assert res.t[-1] < res.diverged_at


@pytest.fixture(params=["auto", "reference"])
def path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Both strategies of simulate: "auto" (the fused loop for every controller with a
    LinearLaw) and the reference protocol loop, chosen by ``loop=``."""
    monkeypatch.setitem(globals(), "simulate", functools.partial(_simulate,
                                                                 loop=request.param))
    return str(request.param)


# ------------------------------------------------------------- detection and its time
@pytest.mark.timeout(120)
@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_every_controller_diverges_at_the_first_violating_instant(
        name: str, path: str, robot: Robot, mhat: np.ndarray) -> None:
    plant = Unlimited(robot, friction=Friction.paper())
    ref = Step(QD)
    res = simulate(plant, controller(name, robot, mhat), ref, T=T, duration=1.0, q0=Q0,
                   v0=np.zeros(2), seed=0)
    assert not res.success, f"{name}: expected the Kd T = 5 loop to diverge"
    assert_clean(res)
    # independent: the same run with bounds that never trigger before overflow
    free = simulate(plant, controller(name, robot, mhat), ref, T=T, duration=1.0, q0=Q0,
                    v0=np.zeros(2), seed=0, q_bound=FREE, v_bound=FREE)
    expected = first_violation(free, 1e3, 1e4)
    assert expected is not None
    assert res.diverged_at == pytest.approx(expected, abs=1e-12)
    # the rows before it are the same rows (the detection does not change the run)
    k = len(res)
    assert k == round(expected / T)
    np.testing.assert_array_equal(res.theta, free.theta[:k])
    np.testing.assert_array_equal(res.tau_applied, free.tau_applied[:k])


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name", ["pd", "stddob", "tddob"])
def test_decimated_logging_keeps_the_time_resolution_T(name: str, path: str, robot: Robot,
                                                       mhat: np.ndarray) -> None:
    plant = Unlimited(robot)
    full = simulate(plant, controller(name, robot, mhat), Step(QD), T=T, duration=1.0, q0=Q0)
    dec = simulate(plant, controller(name, robot, mhat), Step(QD), T=T, duration=1.0, q0=Q0,
                   log_every=7)
    assert not full.success and not dec.success
    assert dec.diverged_at == full.diverged_at
    assert_clean(dec)
    np.testing.assert_allclose(dec.t, full.t[::7])


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("integrator", "substeps"), [("euler", 4), ("rk4", 1), ("rk4", 3)])
def test_substeps_and_rk4_detect_at_a_sampling_instant(integrator: str, substeps: int,
                                                       robot: Robot, mhat: np.ndarray) -> None:
    kw: dict[str, Any] = {"T": T, "duration": 1.0, "q0": Q0, "integrator": integrator,
                          "substeps": substeps}
    res = simulate(Unlimited(robot), controller("pd", robot, mhat), Step(QD), **kw)
    assert not res.success and res.diverged_at is not None
    assert_clean(res)
    k = res.diverged_at / T
    assert k == pytest.approx(round(k), abs=1e-9) and round(k) == len(res)
    free = simulate(Unlimited(robot), controller("pd", robot, mhat), Step(QD), q_bound=FREE,
                    v_bound=FREE, **kw)
    assert res.diverged_at == pytest.approx(first_violation(free, 1e3, 1e4), abs=1e-12)


class TurnsBad:
    """A protocol controller: PD, then from step ``k_bad`` on a non-finite torque."""

    acceleration: Any = None
    ideal_gain = None
    disturbance_estimate = None

    def __init__(self, k_bad: int, value: float) -> None:
        self.nv = 2
        self.k_bad = k_bad
        self.value = value
        self.k = 0

    def reset(self, q0: Any, v0: Any) -> None:
        self.k = 0

    def step(self, meas: Any, ref: Any) -> np.ndarray:
        self.k += 1
        if self.k > self.k_bad:
            return np.array([self.value, 0.0])
        return 80.0 * (ref.q - meas.q) - 40.0 * meas.v

    def commit(self, tau: Any) -> None:
        pass


@pytest.mark.timeout(60)
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, 1e200])
@pytest.mark.parametrize("substeps", [1, 3])
def test_a_controller_that_turns_non_finite_is_caught_next_instant(value: float, substeps: int,
                                                                   robot: Robot) -> None:
    res = simulate(Unlimited(robot), TurnsBad(5, value), Step(QD), T=T, duration=0.05, q0=Q0,
                   substeps=substeps)
    assert not res.success
    assert res.diverged_at == pytest.approx(6 * T)  # torque of step 5 acts over [5T, 6T)
    assert_clean(res)
    assert len(res) <= 6


@pytest.mark.timeout(60)
def test_a_disturbance_that_turns_nan_is_caught(robot: Robot, mhat: np.ndarray) -> None:
    def d(t: float) -> np.ndarray:
        return np.array([math.nan if t >= 3 * T - 1e-12 else 0.0, 0.0])

    for name in ("stddob", "tddob", "dob"):
        ok = controller(name, robot, mhat, Kd=40.0)
        res = simulate(Unlimited(robot, disturbance=d), ok, Step(QD), T=T, duration=0.02, q0=Q0)
        assert not res.success, name
        assert res.diverged_at == pytest.approx(4 * T), name
        assert_clean(res)


@pytest.mark.parametrize("start", [{"q0": [2e3, 0.0]}, {"v0": [0.0, -2e4]},
                                   {"q_bound": 0.5}])
def test_a_start_outside_the_bounds_diverges_at_zero(start: dict[str, Any], robot: Robot,
                                                     mhat: np.ndarray) -> None:
    start = dict(start)
    start.setdefault("q0", Q0)
    res = simulate(Unlimited(robot), controller("pd", robot, mhat, Kd=40.0), Step(QD), T=T,
                   duration=0.01, **start)
    assert not res.success and res.diverged_at == 0.0 and len(res) == 0
    assert_clean(res)
    rows = metrics.joint_metrics(res)
    assert len(rows) == 2 and all(math.isnan(r["rms_error"]) for r in rows)


def test_huge_finite_bounds_are_accepted(path: str, robot: Robot, mhat: np.ndarray) -> None:
    # bounds above ~1.3e154 once overflowed min(q_bound, v_bound) ** 2 in the generic loop
    res = simulate(Unlimited(robot), controller("pd", robot, mhat), Step(QD), T=T, duration=1.0,
                   q0=Q0, q_bound=1e300, v_bound=1e300)
    assert not res.success  # overflows to inf, then caught as a non-finite state
    assert_clean(res)


def test_a_stable_run_is_not_reported_as_diverged(robot: Robot, mhat: np.ndarray) -> None:
    res = simulate(Unlimited(robot, friction=Friction.paper()),
                   controller("stddob", robot, mhat, Kd=40.0), Step(QD), T=T, duration=0.5,
                   q0=Q0)
    assert res.diverged_at is None and res.message.startswith("completed")
    assert len(res) == 501


def test_divergence_survives_save_and_load(tmp_path: Path, robot: Robot,
                                           mhat: np.ndarray) -> None:
    res = simulate(Unlimited(robot), controller("pd", robot, mhat), Step(QD), T=T, duration=1.0,
                   q0=Q0)
    assert not res.success
    back = Result.load(res.save(tmp_path / "div.npz"))
    assert back.equals(res)
    meta = json.loads((tmp_path / "div.json").read_text())
    assert meta["diverged_at"] == res.diverged_at and meta["success"] is False


@pytest.mark.timeout(120)
def test_cli_simulate_reports_the_divergence_time(tmp_path: Path) -> None:
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "tddob", "simulate", "two_link", "--Kd", "5000",
                        "--duration", "1", "--out", str(out), "--no-plots", "--json",
                        "--tau-limit", "none"],
                       capture_output=True, text=True, timeout=110)
    assert p.returncode == 1, p.stderr
    summary = json.loads(p.stdout)
    assert summary["success"] is False
    assert isinstance(summary["diverged_at"], float) and 0 < summary["diverged_at"] < 1
    assert f"{summary['diverged_at']:.6g}" in summary["message"]
    assert Result.load(out / "result.npz").diverged_at == summary["diverged_at"]


# ----------------------------------------------------------------------------- sweeps
@pytest.mark.timeout(180)
def test_sweep_rows_report_divergence_with_its_time(robot: Robot) -> None:
    sweep = pytest.importorskip("tddob.sweep")
    pytest.importorskip("pyarrow")
    cases = [sweep.normalise_case({"robot": "two_link", "controller": c, "Kd": kd,
                                   "duration": 0.4, "tau_limit": "none"})
             for c, kd in [("pd", 5000.0), ("stddob", 5000.0), ("pd", 40.0)]]
    ids = [sweep.case_id(c) for c in cases]
    rows = sweep.run_batch(cases, ids, list(range(len(cases))), analysis=False)
    assert [r["status"] for r in rows] == ["diverged", "diverged", "ok"]
    for case, row in zip(cases, rows, strict=True):
        b = sweep.build_case(case)
        res = simulate(b.plant, b.controller, b.reference, **b.sim_kwargs)
        if res.success:
            assert math.isnan(row["diverged_at"])
        else:
            assert row["diverged_at"] == res.diverged_at
            assert row["success"] is False or row["success"] == 0


BATCH_SPECS = [("pd", 40.0), ("pd", 5000.0), ("stddob", 40.0), ("stddob", 5000.0),
               ("dob", 5000.0), ("ct", 5000.0)]  # one acceleration input (None) per batch


def _batch_and_alone(robot: Robot, mhat: np.ndarray) -> list[tuple[Result, Result]]:
    batch = pytest.importorskip("tddob.loop.batched")
    plant = Unlimited(robot, friction=Friction.paper())
    ctrls = [controller(n, robot, mhat, Kd=kd) for n, kd in BATCH_SPECS]
    out = batch.simulate_batch(plant, ctrls, Step(QD), T=T, duration=0.6, q0=Q0,
                               v0=np.zeros(2), seeds=[0] * len(BATCH_SPECS))
    assert len(out) == len(BATCH_SPECS)
    return [(res, simulate(plant, controller(n, robot, mhat, Kd=kd), Step(QD), T=T,
                           duration=0.6, q0=Q0, v0=np.zeros(2), seed=0))
            for (n, kd), res in zip(BATCH_SPECS, out, strict=True)]


@pytest.mark.timeout(120)
def test_batched_rollout_reports_divergence_per_arm(robot: Robot, mhat: np.ndarray) -> None:
    """Arms that diverge stop at their own time (equal to simulate's); the others go on."""
    for (n, kd), (res, alone) in zip(BATCH_SPECS, _batch_and_alone(robot, mhat), strict=True):
        assert_clean(res)
        assert (res.diverged_at is None) == (alone.diverged_at is None) == (kd < 100), (n, kd)
        assert res.diverged_at == alone.diverged_at, (n, kd)
        assert res.message == alone.message, (n, kd)


@pytest.mark.timeout(120)
def test_batched_diverged_arm_keeps_its_rows_before_the_divergence(robot: Robot,
                                                                   mhat: np.ndarray) -> None:
    for (n, kd), (res, alone) in zip(BATCH_SPECS, _batch_and_alone(robot, mhat), strict=True):
        assert len(res) == len(alone), (n, kd)
        np.testing.assert_allclose(res.theta, alone.theta, rtol=0, atol=1e-9)


def test_batched_arm_without_an_estimate_has_no_d_hat(robot: Robot, mhat: np.ndarray) -> None:
    batch = pytest.importorskip("tddob.loop.batched")
    ctrls = [controller("pd", robot, mhat, Kd=40.0), controller("stddob", robot, mhat, Kd=40.0)]
    out = batch.simulate_batch(Unlimited(robot), ctrls, Step(QD), T=T, duration=0.05, q0=Q0,
                               seeds=[0, 0])
    assert out[0].d_hat is None
    assert out[1].d_hat is not None and np.all(np.isfinite(out[1].d_hat))


@pytest.mark.timeout(120)
def test_batched_controller_with_per_arm_mhat_diverges_per_arm(robot: Robot,
                                                               mhat: np.ndarray) -> None:
    batch = pytest.importorskip("tddob.loop.batched")
    stack = np.stack([mhat, 150.0 * mhat])  # arm 1: 150 x the gain, Kd T = 6
    ctl = build("pd", nv=2, Mhat=stack, T=T, Kp=80.0, Kd=40.0)
    out = batch.simulate_batch(Unlimited(robot), ctl, Step(QD), T=T, duration=0.4, q0=Q0,
                               B=2, seeds=[0, 0])
    assert out[0].success and not out[1].success
    for b, res in enumerate(out):
        assert_clean(res)
        alone = simulate(Unlimited(robot), build("pd", nv=2, Mhat=stack[b], T=T, Kp=80.0,
                                             Kd=40.0), Step(QD), T=T, duration=0.4, q0=Q0,
                         seed=0)
        assert res.diverged_at == alone.diverged_at


# ------------------------------------------------------------------------- hypothesis
BAD_FLOATS = [math.nan, math.inf, -math.inf, -1.0, 0.0]


def mostly(good: st.SearchStrategy[Any], bad: st.SearchStrategy[Any]) -> st.SearchStrategy[Any]:
    """``good`` 12 times in 13, else ``bad`` (so that about a third of the examples are
    valid throughout and reach the loop; the rest test the validation)."""
    return st.integers(0, 12).flatmap(lambda i: bad if i == 12 else good)


def _num(lo: float, hi: float) -> st.SearchStrategy[Any]:
    return mostly(st.floats(lo, hi, allow_nan=False, allow_infinity=False),
                  st.sampled_from(BAD_FLOATS))


@st.composite
def scenario(draw: st.DrawFn) -> dict[str, Any]:
    Ts = draw(mostly(st.floats(2e-5, 0.1), st.sampled_from([*BAD_FLOATS, "1ms", None, True])))
    raw = st.one_of(st.floats(-0.1, 0.2), st.sampled_from(BAD_FLOATS))
    if isinstance(Ts, float) and math.isfinite(Ts) and Ts > 0:
        duration: Any = draw(mostly(st.integers(1, 120).map(lambda n: n * Ts), raw))
    else:
        duration = draw(raw)
    return {
        "controller": draw(st.sampled_from(list(CONTROLLERS))),
        "T": Ts, "duration": duration,
        "substeps": draw(mostly(st.integers(1, 4), st.sampled_from([0, -1, 2.0, True, "2"]))),
        "integrator": draw(mostly(st.sampled_from(["euler", "rk4"]), st.just("rk45"))),
        "log_every": draw(mostly(st.integers(1, 4), st.sampled_from([0, False]))),
        "Kp": draw(_num(1e-3, 1e7)), "Kd": draw(_num(0.0, 1e5)),
        "K": draw(_num(0.0, 10.0)), "D": draw(_num(0.0, 100.0)),
        "Fc": draw(_num(0.0, 50.0)), "Fv": draw(_num(0.0, 50.0)),
        "q0": draw(mostly(st.one_of(
            st.lists(st.floats(-3.1, 3.1), min_size=2, max_size=2),  # inside the limits
            st.lists(st.floats(-50.0, 50.0), min_size=2, max_size=2)),  # and outside
            st.sampled_from([[math.nan, 0.0], [0.0]]))),
        "goal": draw(st.lists(st.floats(-3.1, 3.1), min_size=2, max_size=2)),
    }


OUTCOMES = {"error": 0, "ok": 0, "diverged": 0}


@pytest.mark.timeout(600)
@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(s=scenario())
def test_mutated_parameters_give_a_result_or_a_tddob_error(s: dict[str, Any], robot: Robot,
                                                           mhat: np.ndarray) -> None:
    try:
        params = {k: s[k] for k in ("K", "D") if k in CONTROLLERS[s["controller"]].params}
        ctl = controller(s["controller"], robot, mhat, T=s["T"], Kp=s["Kp"], Kd=s["Kd"],
                         **params)
        plant = Unlimited(robot, friction=Friction(Fc=s["Fc"], Fv=s["Fv"]))
        res = simulate(plant, ctl, Step(s["goal"]), T=s["T"], duration=s["duration"],
                       q0=s["q0"], substeps=s["substeps"], integrator=s["integrator"],
                       log_every=s["log_every"], seed=0)
    except TddobError as e:
        assert str(e) and "\n" not in str(e)
        OUTCOMES["error"] += 1
        return
    OUTCOMES["ok" if res.success else "diverged"] += 1
    assert isinstance(res, Result)
    assert_clean(res)
    if res.success:
        n = res.metadata["n_steps"]
        assert len(res) == n // s["log_every"] + 1


def test_the_mutations_reached_the_loop() -> None:
    """The hypothesis test above ran first (file order): some examples must have been
    valid and simulated, some diverged, some refused (else it tested too little)."""
    if sum(OUTCOMES.values()) == 0:
        pytest.skip("the hypothesis test did not run in this session")
    assert OUTCOMES["error"] >= 5 and OUTCOMES["ok"] >= 3 and OUTCOMES["diverged"] >= 3, OUTCOMES
