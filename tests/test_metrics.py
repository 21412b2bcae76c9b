"""Metrics against closed-form signals (each expected value derived in the test)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tddob.metrics import joint_metrics, metrics_table, to_csv, to_dataframe, to_markdown
from tddob.result import Result


def _result(t, theta, q_ref, tau):
    t = np.asarray(t, dtype=float)
    theta = np.asarray(theta, dtype=float).reshape(t.size, -1)
    n = theta.shape[1]
    z = np.zeros_like(theta)
    return Result(t=t, q=theta, theta=theta, v=z, a=z, tau_cmd=np.asarray(tau).reshape(t.size, n),
                  tau_applied=np.asarray(tau, dtype=float).reshape(t.size, n),
                  q_ref=np.asarray(q_ref, dtype=float).reshape(t.size, n), v_ref=z, a_ref=z,
                  friction=z, disturbance=z, metadata={"joint_names": [f"j{i}" for i in range(n)]})


def test_first_order_step():
    # theta = 1 - exp(-t / tau_c): enters the 2 % band at t = tau_c ln 50, never overshoots
    tau_c, dt = 0.2, 1e-4
    t = np.arange(0, 3 + dt / 2, dt)
    theta = 1 - np.exp(-t / tau_c)
    (row,) = joint_metrics(_result(t, theta, np.ones_like(t), np.zeros_like(t)))
    assert row["settling_time"] == pytest.approx(tau_c * math.log(50), abs=2 * dt)
    assert row["overshoot_pct"] == 0.0
    assert row["max_abs_error"] == pytest.approx(1.0)
    # RMS of exp(-t/tau_c) over [0, 3]: sqrt(tau_c (1 - exp(-6/tau_c)) / 2 / 3)
    assert row["rms_error"] == pytest.approx(math.sqrt(tau_c / 6), rel=1e-3)
    # mean error over the last 0.5 s: tau_c (exp(-2.5/tau_c) - exp(-3/tau_c)) / 0.5
    ss = tau_c * (math.exp(-2.5 / tau_c) - math.exp(-3 / tau_c)) / 0.5
    assert row["ss_error"] == pytest.approx(ss, rel=1e-2)


def test_second_order_overshoot():
    # unit step of w^2 / (s^2 + 2 z w s + w^2): overshoot 100 exp(-z pi / sqrt(1 - z^2)) %
    z, w, dt = 0.3, 10.0, 1e-4
    t = np.arange(0, 5, dt)
    wd = w * math.sqrt(1 - z * z)
    theta = 1 - np.exp(-z * w * t) * (np.cos(wd * t) + z / math.sqrt(1 - z * z) * np.sin(wd * t))
    (row,) = joint_metrics(_result(t, theta, np.ones_like(t), np.zeros_like(t)))
    want = 100 * math.exp(-z * math.pi / math.sqrt(1 - z * z))
    assert row["overshoot_pct"] == pytest.approx(want, rel=1e-3)
    assert 0 < row["settling_time"] < 4.0 / (z * w) * 1.2  # the usual 4 / (z w) estimate


def test_negative_move_and_t_start():
    t = np.linspace(0, 1, 101)
    theta = np.where(t < 0.5, 1.0 - 2.4 * t, -0.2)  # overshoots the goal 0 by 0.2 of a 1 move
    (row,) = joint_metrics(_result(t, theta, np.zeros_like(t), np.zeros_like(t)), t_start=0.6)
    assert row["overshoot_pct"] == pytest.approx(20.0)
    assert row["max_abs_error"] == pytest.approx(0.2)
    assert math.isnan(row["settling_time"])  # stays outside the 2 % band


def test_effort_peak_and_rate():
    t = np.linspace(0, 2, 2001)
    tau = np.stack([np.full_like(t, 3.0), 5.0 * t], axis=1)  # constant; ramp of 5 N m/s
    theta = np.zeros_like(tau)
    rows = joint_metrics(_result(t, theta, theta, tau))
    assert rows[0]["effort"] == pytest.approx(9.0 * 2.0)  # held torque: sum tau_k^2 T
    assert rows[0]["peak_torque"] == 3.0 and rows[0]["torque_rate_rms"] == 0.0
    assert rows[1]["peak_torque"] == pytest.approx(10.0)
    assert rows[1]["torque_rate_rms"] == pytest.approx(5.0)
    assert math.isnan(rows[0]["settling_time"])  # no move


def test_tables():
    t = np.linspace(0, 1, 11)
    a = _result(t, np.zeros_like(t), np.ones_like(t), np.ones_like(t))
    b = _result(t, np.ones_like(t), np.ones_like(t), np.ones_like(t))
    rows = metrics_table({"a": a, "b": b})
    assert [r["run"] for r in rows] == ["a", "b"]
    assert rows[0]["rms_error"] == 1.0 and rows[1]["rms_error"] == 0.0
    md = to_markdown(rows)
    assert md.splitlines()[0].startswith("| run | success | verdict | joint |")
    assert to_csv(rows).count("\n") == 3
    assert list(to_dataframe(rows)["run"]) == ["a", "b"]
    assert metrics_table(a)[0]["run"] == "run"


def test_metrics_are_plain_floats_and_tables_carry_units():
    t = np.linspace(0, 1, 11)
    a = _result(t, np.linspace(0, 1.2, 11), np.ones_like(t), np.ones_like(t))
    rows = joint_metrics(a)
    assert all(type(v) is float for k, v in rows[0].items() if k != "joint")
    assert "np.float64" not in repr(rows)
    head = to_markdown(metrics_table(a)).splitlines()[0]
    assert "effort [N^2 m^2 s]" in head and "rms_error [rad]" in head


def test_to_dataframe_takes_results_directly():
    """metrics.to_dataframe({label: Result}) used to return one column of labels."""
    t = np.linspace(0, 1, 11)
    a = _result(t, np.zeros_like(t), np.ones_like(t), np.ones_like(t))
    df = to_dataframe({"a": a, "b": a})
    assert list(df["run"]) == ["a", "b"] and "rms_error" in df.columns
    assert df.attrs["units"]["effort"] == "N^2 m^2 s"
    assert list(to_dataframe(a)["run"]) == ["run"]


def test_settling_band_is_two_percent_of_the_move_not_of_the_goal():
    # a first-order move from 1.0 to 1.1: the band is 0.02 * 0.1 (the move), entered at
    # tau_c ln(1 / 0.02) = tau_c ln 50; a band of 2 % of |goal| = 0.022 would be entered at
    # tau_c ln(0.1 / 0.022), 0.48 s earlier
    tau_c, dt = 0.2, 1e-4
    t = np.arange(0, 3 + dt / 2, dt)
    theta = 1.0 + 0.1 * (1 - np.exp(-t / tau_c))
    (row,) = joint_metrics(_result(t, theta, np.full_like(t, 1.1), np.zeros_like(t)))
    assert row["settling_time"] == pytest.approx(tau_c * math.log(50), abs=2 * dt)
    assert abs(row["settling_time"] - tau_c * math.log(0.1 / 0.022)) > 0.4
