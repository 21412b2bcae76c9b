"""Claim verdict logic on synthetic metrics (no simulation)."""

from __future__ import annotations

import copy
from typing import Any

import pytest

from tddob.paper import report

STEP = (0.5, 1.5)


def rows(**kw: Any) -> list[dict[str, Any]]:
    """Two joints of metrics, every error tiny unless overridden (value or (j1, j2))."""
    base = {"rms": 0.01, "max_e_after_1s": 1e-4, "max_e_after_1.5s": 1e-4,
            "max_e_after_2s": 1e-4, "max_e_last_5s": 1e-4, "e_at_1.5s": 1e-4, "e_at_2s": 1e-4,
            "e_at_5s": 1e-4, "e_at_end": 1e-4, "ss_error": 1e-4, "settling_time": 1.0,
            "overshoot_pct": 10.0, "peak_torque": 100.0, "diverged": False, "diverged_at": None}
    out = []
    for j in range(2):
        r = dict(base, joint=j + 1)
        for k, v in kw.items():
            r[k] = v[j] if isinstance(v, tuple) else v
        out.append(r)
    return out


def good_runs() -> dict[str, list[dict[str, Any]]]:
    """Metrics under which every claim holds."""
    return {
        "pd": rows(e_at_end=0.1, rms=0.2),
        "tddob_ideal": rows(), "tddob_sensor": rows(), "tddob_safe": rows(),
        "stddob_exact": rows(rms=0.05, overshoot_pct=(12.0, 3.0)),
        "stddob_k1": rows(rms=0.04, overshoot_pct=(20.0, 5.0)),
        "stddob_k2": rows(rms=0.03, overshoot_pct=(8.0, 2.0)),
        "stddob_k3": rows(rms=0.02, overshoot_pct=(6.0, 1.0)),
    }


def verdicts(m5: Any, m20: Any, **kw: Any) -> dict[str, str]:
    kw.setdefault("gain_ratio", 500.0)
    kw.setdefault("accumulator_residual", 1e-16)
    return {c["id"]: c["verdict"] for c in report.evaluate_claims(m5, m20, step=STEP, **kw)}


def test_all_claims_hold_on_good_metrics() -> None:
    v = verdicts(good_runs(), good_runs())
    assert v == {c: report.REPRODUCED for c in ("C1", "C2", "C3", "C4", "C5", "C6")}


def test_verdict_of_table() -> None:
    assert report.verdict_of(True, True) == report.REPRODUCED
    assert report.verdict_of(True, False) == report.WINDOW_ONLY
    assert report.verdict_of(False, False, ideal_ok=True) == report.IDEAL_ONLY
    assert report.verdict_of(False, False, ideal_ok=False) == report.NOT_REPRODUCED
    assert report.verdict_of(False, True) == report.NOT_REPRODUCED


def test_c1_needs_a_clear_error_on_both_joints() -> None:
    m = good_runs()
    m["pd"] = rows(e_at_end=(0.1, 0.01))  # joint 2 below 2 % of 1.5 rad
    assert verdicts(m, m)["C1"] == report.NOT_REPRODUCED


def test_c2_sensor_divergence_with_ideal_holding_is_idealisation_only() -> None:
    m = good_runs()
    m["tddob_sensor"] = rows(diverged=True, diverged_at=0.8, e_at_end=float("nan"))
    assert verdicts(m, m)["C2"] == report.IDEAL_ONLY
    m["tddob_ideal"] = rows(e_at_end=0.05)
    assert verdicts(m, m)["C2"] == report.NOT_REPRODUCED


def test_c2_holding_in_the_window_only() -> None:
    m5, m20 = good_runs(), good_runs()
    m20["tddob_sensor"] = rows(diverged=True, diverged_at=12.0)
    assert verdicts(m5, m20)["C2"] == report.WINDOW_ONLY


def test_c3_needs_oscillation_and_following() -> None:
    m = good_runs()
    m["stddob_exact"] = rows(overshoot_pct=(1.0, 1.0), rms=0.05)
    assert verdicts(m, m)["C3"] == report.NOT_REPRODUCED
    m = good_runs()
    m["stddob_exact"] = rows(overshoot_pct=(12.0, 1.0), rms=0.05, max_e_after_2s=(0.2, 1e-4))
    assert verdicts(m, m)["C3"] == report.NOT_REPRODUCED
    m5, m20 = good_runs(), good_runs()
    m20["stddob_exact"] = rows(rms=0.05, overshoot_pct=12.0, max_e_last_5s=0.5)
    assert verdicts(m5, m20)["C3"] == report.WINDOW_ONLY


def test_c4_compares_rms_with_the_exact_inertia() -> None:
    m = good_runs()
    m["stddob_k1"] = rows(rms=(0.04, 0.06), overshoot_pct=(20.0, 5.0))
    assert verdicts(m, m)["C4"] == report.NOT_REPRODUCED


def test_c5_zero_error_after_1_5_s_and_k3_better() -> None:
    m = good_runs()
    m["stddob_k2"] = rows(rms=0.03, overshoot_pct=(8.0, 2.0), **{"max_e_after_1.5s": 0.01})
    assert verdicts(m, m)["C5"] == report.NOT_REPRODUCED  # 0.01 > 0.5 % of 0.5 rad
    m = good_runs()
    m["stddob_k3"] = rows(rms=0.05, overshoot_pct=1.0)
    assert verdicts(m, m)["C5"] == report.NOT_REPRODUCED
    m = good_runs()
    m["stddob_k2"] = rows(rms=0.03, overshoot_pct=(30.0, 2.0))  # more overshoot than k = 1
    assert verdicts(m, m)["C5"] == report.NOT_REPRODUCED


def test_c6_needs_the_accumulator_identity_and_a_high_gain() -> None:
    m = good_runs()
    assert verdicts(m, m, gain_ratio=5.0)["C6"] == report.NOT_REPRODUCED
    assert verdicts(m, m, accumulator_residual=1e-3)["C6"] == report.NOT_REPRODUCED


def test_claims_carry_criterion_numbers_and_mechanism() -> None:
    m = copy.deepcopy(good_runs())
    claims = report.evaluate_claims(m, m, step=STEP, gain_ratio=500.0,
                                    accumulator_residual=0.0, mechanisms={"C1": "because"})
    for c in claims:
        assert c["criterion"] and c["numbers"] and c["verdict"] in report.VERDICTS
    assert claims[0]["mechanism"] == "because"


@pytest.mark.parametrize("t_end", [0.5, 2.0])
def test_window_keeps_the_prefix(t_end: float) -> None:
    import numpy as np

    from tddob.result import Result

    N = 41
    t = np.linspace(0, 4, N)
    z = np.zeros((N, 2))
    res = Result(t=t, q=z, theta=z, v=z, a=z, tau_cmd=z, tau_applied=z, q_ref=z, v_ref=z,
                 a_ref=z, friction=z, disturbance=z)
    w = report.window(res, t_end)
    assert w.t[-1] == pytest.approx(t_end) and w.theta.shape == (int(t_end * 10) + 1, 2)
