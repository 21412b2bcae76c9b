"""The gain rule (tddob.gains): its formulas, its bounds, and stability of what it gives.

Golden numbers: Kp = omega^2, Kd = 2 zeta omega and the bounds are the rule's own
definitions (docs/larger_arms.md); Kp = 80, Kd = 40 are the paper's (Section V).
Stability is checked with the exact discrete loops of tddob.analysis, an independent
module.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tddob.analysis import closed_forms
from tddob.errors import ConfigError
from tddob.gains import Gains, gain_rule, paper_gains, verify, viscous_ratio
from tddob.model import inertia

T = 1e-3


def test_sampling_bound_alone_gives_the_textbook_pd() -> None:
    Mh = np.diag([2.0, 0.5])
    g = gain_rule(Mh, T, N=40, zeta=0.7)
    w = 2 * math.pi / (40 * T)
    np.testing.assert_allclose(g.omega, [w, w])
    np.testing.assert_allclose(g.Kp, [w * w, w * w])
    np.testing.assert_allclose(g.Kd, [2 * 0.7 * w, 2 * 0.7 * w])
    assert g.bound == ("sampling", "sampling")


def test_effort_bound_keeps_a_step_within_the_effort_fraction() -> None:
    Mh = np.diag([2.0, 0.5])
    g = gain_rule(Mh, T, effort=[10.0, 1e6], step=0.2, effort_fraction=0.5)
    assert g.bound == ("effort", "sampling")
    # M̂_ii Kp_i step = effort_fraction tau_max_i on the effort-bound joint
    assert 2.0 * g.Kp[0] * 0.2 == pytest.approx(0.5 * 10.0)
    # a user omega below both bounds wins
    g2 = gain_rule(Mh, T, effort=[10.0, 1e6], omega=[1.0, 3.0])
    np.testing.assert_allclose(g2.Kp, [1.0, 9.0])
    assert g2.bound == ("user", "user")


def test_the_paper_gains_are_the_rule_at_the_papers_omega_and_zeta(two_link) -> None:
    # Kp = 80, Kd = 40 <=> omega = sqrt(80), zeta = 40 / (2 sqrt(80)) = sqrt(5)
    g = gain_rule(two_link, T, omega=math.sqrt(80.0), zeta=math.sqrt(5.0))
    np.testing.assert_allclose(g.Kp, [80.0, 80.0])
    np.testing.assert_allclose(g.Kd, [40.0, 40.0])
    p = paper_gains(2)
    np.testing.assert_allclose(p.zeta, math.sqrt(5.0))
    # the rule's default is faster than the paper on its own arm (effort 1000 N m)
    default = gain_rule(two_link, T)
    assert np.all(default.omega > math.sqrt(80.0))
    assert default.bound == ("effort", "effort")


def test_tddob_law_caps_kd_by_the_tde_fast_mode() -> None:
    g = gain_rule(np.eye(2), T, law="tddob", pencil=(0.01, 1.0), margin=0.5)
    cap = 0.5 * -math.log(1 - 0.01) / T  # z_fast ~ (1 - gamma)(1 + Kd T)
    np.testing.assert_allclose(g.Kd, cap)
    np.testing.assert_allclose(g.Kp, (cap / 2) ** 2)  # zeta = 1 kept
    assert set(g.bound) == {"tde_lower"}
    with pytest.raises(ConfigError, match="tde_safe"):
        gain_rule(np.eye(2), T, law="tddob", pencil=(0.5, 2.5))


def test_stddob_law_needs_viscous_friction_and_meets_the_routh_condition() -> None:
    with pytest.raises(ConfigError, match="viscous"):
        gain_rule(np.eye(1), T, law="stddob")
    m, b = 1.5, 2.0
    g = gain_rule(np.array([[m]]), T, law="stddob", viscous=b, K=3.0)
    assert g.Kp[0] / g.Kd[0] == pytest.approx(0.5 * b / m)
    for k in (1.0, 2.0, 3.0):  # the exact scalar conditions (analysis.closed_forms)
        c = closed_forms.stddob_conditions(m, b, m, T, g.Kp[0], g.Kd[0], k)
        assert c["stable"], c
    # the PD law's gains break the STD DOB's condition m Kp < b Kd
    pdg = gain_rule(np.array([[m]]), T)
    c = closed_forms.stddob_conditions(m, b, m, T, pdg.Kp[0], pdg.Kd[0], 1.0)
    assert not c["damping_dominates"]


def test_rule_gains_are_stable_on_two_link_with_payload(two_link) -> None:
    Mh = inertia.constant_part(two_link)
    rep = inertia.tde_condition(two_link, Mh)
    alpha = inertia.tde_safe(rep, side="both")
    b = np.array([2.0, 0.8])
    plant = two_link.with_payload(1.0)
    rng = np.random.default_rng(3)
    qs = [two_link.random_coordinates(rng) for _ in range(5)]
    pd = gain_rule(two_link, T)
    assert verify(plant, "pd", Mh, pd, T, configurations=qs, viscous=b)["stable"]
    td = gain_rule(two_link, T, law="tddob", Mhat=alpha * Mh,
                   pencil=(alpha * rep.lambda_min, alpha * rep.lambda_max))
    for accel in ("sensor", "estimated"):
        assert verify(plant, "tddob", alpha * Mh, td, T, configurations=qs, viscous=b,
                      accel=accel)["stable"]
    st = gain_rule(two_link, T, law="stddob", viscous=b, K=3.0,
                   pencil=(rep.lambda_min, rep.lambda_max))
    assert np.ptp(st.Kd) == 0  # one Kd for all joints
    assert st.Kp[0] / st.Kd[0] == pytest.approx(0.5 * viscous_ratio(two_link, b))
    for k in (1.0, 2.0, 3.0):
        v = verify(plant, "stddob", Mh, st, T, configurations=qs, viscous=b, K=k)
        assert v["stable"], (k, v)
    # and the same STD DOB with the PD rule's gains is not
    assert not verify(plant, "stddob", Mh, pd, T, configurations=qs, viscous=b, K=1.0)["stable"]


def test_gains_validation_and_json() -> None:
    g = Gains.from_omega([2.0, 3.0], 0.5)
    np.testing.assert_allclose(g.Kd, [2.0, 3.0])
    d = g.to_dict()
    assert d["Kp"] == [4.0, 9.0] and d["law"] == "user"
    with pytest.raises(ConfigError):
        gain_rule(np.eye(2), -1.0)
    with pytest.raises(ConfigError, match="law"):
        gain_rule(np.eye(2), T, law="lqr")
    with pytest.raises(ConfigError, match="margin"):
        gain_rule(np.eye(2), T, margin=1.5)


def test_check_backs_off_until_the_sampled_loops_are_stable(two_link) -> None:
    Mh = inertia.constant_part(two_link)
    # omega T = 1.5 is far past the sampling bound: the PD loop is unstable, the check
    # multiplies omega by 0.7 until it is stable at the sampled configurations
    g = gain_rule(two_link, T, omega=1500.0, N=1.0, effort=[1e12, 1e12], check=4)
    assert g.info["verified"] and g.info["backoff"] > 0
    assert set(g.bound) == {"verified"}
    np.testing.assert_allclose(g.Kd, 2 * g.omega)
    assert verify(two_link, "pd", Mh, g, T, n=4, seed=1)["stable"]
    assert gain_rule(two_link, T, check=4).info["backoff"] == 0


def test_stddob_law_is_honest_about_what_it_sets() -> None:
    """omega is sqrt(Kp) for every law (the fast pair is in info), and the controller's D
    damps like viscous friction: with D alone the rule works and its gains verify."""
    m = 1.5
    g = gain_rule(np.array([[m]]), T, law="stddob", viscous=2.0, K=3.0)
    np.testing.assert_allclose(g.omega, np.sqrt(g.Kp))
    np.testing.assert_allclose(g.zeta, g.Kd / (2 * np.sqrt(g.Kp)))
    assert g.info["fast_pair_omega"][0] > 10 * g.omega[0]
    with_d = gain_rule(np.array([[m]]), T, law="stddob", D=2.0, K=3.0)
    np.testing.assert_allclose(with_d.Kp, g.Kp)  # b + D: the same damping, the same gains
    assert with_d.info["D"] == [2.0] and "D = [2.0]" in with_d.info["serves"]
    for k in (1.0, 3.0):  # the plant without friction, the controller's D instead
        c = closed_forms.stddob_conditions(m, 2.0, m, T, g.Kp[0], g.Kd[0], k)
        assert c["stable"], c
    with pytest.raises(ConfigError, match="viscous.*D"):
        gain_rule(np.eye(2), T, law="stddob", viscous=[1.0, 0.0])


def test_stddob_rule_with_damping_verifies_on_two_link(two_link) -> None:
    g = gain_rule(two_link, T, law="stddob", D=5.0, K=2.0, check=4)
    assert g.info["verified"] is True
    v = verify(two_link, "stddob", inertia.constant_part(two_link), g, T, n=4, K=2.0, D=5.0)
    assert v["stable"]
