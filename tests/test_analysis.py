"""tddob.analysis: the discrete closed loops, their closed forms, and agreement with simulation.

Golden values come from independent derivations (stated per test): the ZOH of a double
integrator, the two_link gravity formula of the URDF, Jury's test, the hand-derived
characteristic polynomials of docs/analysis.md, and the paper's eq. (23)-(24).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from law_oracle import LawController  # tests/law_oracle.py (the slow readable oracle)
from tddob.analysis import (
    LinearPlant,
    LoopSpec,
    closed_forms,
    discretize,
    gravity_stiffness,
    linearize,
    linearize_scalar,
    measure_growth,
    simulate_linear,
    spec_from,
    stability_map,
)
from tddob.controllers import build
from tddob.errors import ConfigError, ShapeError, UnknownNameError
from tddob.model import inertia
from tddob.model.robot import Robot
from tddob.paper.loops import paper_loops

MH24 = np.array([[2.4, 0.8], [0.8, 0.8]])  # the paper's eq. (24)
GOAL = np.array([1.355, 0.7854])


@pytest.fixture(scope="module")
def two_link() -> Robot:
    return Robot.from_name("two_link")


# ------------------------------------------------------------------------- the plant
def test_discretize_double_integrator_and_viscous_closed_form() -> None:
    # ZOH of 1/(m s^2): Ad = [[1, T], [0, 1]], Bd = [T^2/(2m), T/m] (textbook)
    m, T = 2.0, 0.01
    Ad, Bd = discretize(LinearPlant.scalar(m), T)
    np.testing.assert_allclose(Ad, [[1, T], [0, 1]], atol=1e-15)
    np.testing.assert_allclose(Bd[:, 0], [T * T / (2 * m), T / m], rtol=1e-12)
    # with viscous b: v+ = E v + (1 - E)/b u, y+ = y + (1-E)/alpha v + c3/m u
    b = 3.0
    E, c1, _, c3 = closed_forms.plant_coefficients(m, b, T)
    Ad, Bd = discretize(LinearPlant.scalar(m, b), T)
    np.testing.assert_allclose(Ad, [[1, c1], [0, E]], rtol=1e-12)
    np.testing.assert_allclose(Bd[:, 0], [c3 / m, (1 - E) / b], rtol=1e-12)


def test_discretize_a_coupled_plant_against_expm_and_the_zoh_integral() -> None:
    """A non-diagonal M, B and Kg (M^-1 Kg is not symmetric, so a transposed product
    shows): Ad = expm(Ac T) with Ac = [[0, I], [-M^-1 Kg, -M^-1 B]] (scipy.linalg.expm),
    Bd = int_0^T expm(Ac s) ds Bc with Bc = [0; M^-1] (scipy's quad_vec, not the
    augmented-matrix exponential discretize uses)."""
    from scipy.integrate import quad_vec
    from scipy.linalg import expm

    M = np.array([[2.0, 0.7, 0.1], [0.7, 1.2, 0.3], [0.1, 0.3, 0.5]])
    B = np.array([[3.0, 0.5, 0.0], [0.5, 2.0, 0.2], [0.0, 0.2, 1.0]])
    Kg = np.array([[-20.0, -6.0, 1.0], [-6.0, -9.0, 2.0], [1.0, 2.0, -4.0]])
    T, n = 0.02, 3
    Minv = np.linalg.inv(M)
    assert not np.allclose(Minv @ Kg, (Minv @ Kg).T)
    Ac = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ Kg, -Minv @ B]])
    Bc = np.vstack([np.zeros((n, n)), Minv])
    Bd_ref = quad_vec(lambda s: expm(Ac * s) @ Bc, 0.0, T, epsabs=1e-15, epsrel=1e-12)[0]
    Ad, Bd = discretize(LinearPlant(M, B, Kg), T)
    np.testing.assert_allclose(Ad, expm(Ac * T), rtol=0, atol=1e-13)
    np.testing.assert_allclose(Bd, Bd_ref, rtol=0, atol=1e-13)


def test_gravity_stiffness_matches_formula_and_fd(two_link: Robot) -> None:
    # URDF comment: G = [(m1+m2) g l1 c1 + m2 g l2 c12, m2 g l2 c12], m = 5, l = 0.4
    g0 = 9.81
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = rng.uniform(-3, 3, 2)
        s1, s12 = math.sin(q[0]), math.sin(q[0] + q[1])
        K = np.array([[-10 * g0 * 0.4 * s1 - 5 * g0 * 0.4 * s12, -5 * g0 * 0.4 * s12],
                      [-5 * g0 * 0.4 * s12, -5 * g0 * 0.4 * s12]])
        Ka = gravity_stiffness(two_link, q)
        np.testing.assert_allclose(Ka, K, rtol=2e-3)  # g = 9.81 vs Pinocchio's 9.81
        np.testing.assert_allclose(Ka, gravity_stiffness(two_link, q, method="fd"),
                                   atol=1e-6)


# ---------------------------------------------------------------- the closed forms
def _random_params(rng: np.random.Generator) -> dict[str, float]:
    return {"m": rng.uniform(0.2, 5), "b": rng.uniform(0, 10) * rng.integers(0, 2),
            "ratio": rng.uniform(0.05, 3), "T": 10 ** rng.uniform(-4, -1.5),
            "kp": rng.uniform(1, 200), "kd": rng.uniform(1, 80), "k": rng.uniform(0.2, 5),
            "D": rng.uniform(0, 5) * rng.integers(0, 2)}


def test_characteristic_polynomials_equal_the_loop_matrices() -> None:
    # docs/analysis.md derives P(z) by hand; det(zI - A) of the assembled matrix must agree
    rng = np.random.default_rng(0)
    for _ in range(200):
        p = _random_params(rng)
        mh = p["m"] * p["ratio"]
        L = linearize_scalar("stddob", m=p["m"], mhat=mh, T=p["T"], kp=p["kp"], kd=p["kd"],
                             b=p["b"], K=p["k"], D=p["D"])
        P = closed_forms.stddob_polynomial(p["m"], p["b"], mh, p["T"], p["kp"], p["kd"],
                                           p["k"], p["D"])
        np.testing.assert_allclose(np.poly(L.A), P, atol=1e-9)
        L2 = linearize_scalar("tddob", m=p["m"], mhat=mh, T=p["T"], kp=p["kp"], kd=p["kd"],
                              b=p["b"])
        P2 = closed_forms.tddob_sensor_polynomial(p["m"], p["b"], mh, p["T"], p["kp"], p["kd"])
        np.testing.assert_allclose(np.poly(L2.A), P2, atol=1e-9)


def test_jury_and_stddob_conditions_agree_with_eigenvalues() -> None:
    rng = np.random.default_rng(1)
    seen = {True: 0, False: 0}
    for _ in range(600):
        p = _random_params(rng)
        p["b"] = max(p["b"], 0.1)
        mh = p["m"] * p["ratio"]
        L = linearize_scalar("stddob", m=p["m"], mhat=mh, T=p["T"], kp=p["kp"], kd=p["kd"],
                             b=p["b"], K=p["k"])
        if abs(L.rho - 1) < 1e-9:
            continue
        P = closed_forms.stddob_polynomial(p["m"], p["b"], mh, p["T"], p["kp"], p["kd"], p["k"])
        assert all(closed_forms.jury_cubic(P).values()) == L.stable
        c = closed_forms.stddob_conditions(p["m"], p["b"], mh, p["T"], p["kp"], p["kd"], p["k"])
        assert c["stable"] == L.stable, (p, c, L.rho)
        seen[L.stable] += 1
    assert min(seen.values()) > 50  # both verdicts exercised


def test_stddob_needs_damping_exactly_m_kp_lt_b_kd() -> None:
    # the Jury split: m kp < b kd is necessary at every T and gamma (docs/analysis.md)
    m, kp, kd, T = 1.0, 80.0, 40.0, 1e-3
    for b in (1.9, 2.1):  # boundary b = m kp / kd = 2
        L = linearize_scalar("stddob", m=m, mhat=1.0, T=T, kp=kp, kd=kd, b=b)
        assert L.stable == (b > 2.0)
    # without viscous friction det(A) = 1: never asymptotically stable
    L = linearize_scalar("stddob", m=m, mhat=1.0, T=T, kp=kp, kd=kd, b=0.0)
    assert np.prod(np.abs(L.eigenvalues)) == pytest.approx(1.0, abs=1e-9)
    assert not L.stable


def test_stddob_fast_sampling_limit_growth() -> None:
    # T -> 0: growth -> max(kp/(2kd) - (b+D)/(2m), -kp/kd), any k and m̂
    for m, b, D, k, ratio in [(3.5, 3.0, 0.0, 1.0, 0.7), (0.8, 3.0, 0.0, 2.0, 1.3),
                              (2.0, 1.0, 2.0, 3.0, 1.0), (1.0, 0.0, 0.0, 1.0, 1.0)]:
        L = linearize_scalar("stddob", m=m, mhat=ratio * m, T=1e-5, kp=80, kd=40, b=b, K=k, D=D)
        assert L.growth == pytest.approx(closed_forms.stddob_limit_growth(m, b, 80, 40, D),
                                         abs=0.01)


def test_mimo_fast_mode_closed_forms_on_two_link(two_link: Robot) -> None:
    for q2 in (0.3, 0.7854, 1.5, 2.5):
        P = LinearPlant.from_robot(two_link, [1.355, q2], viscous=3.0)
        g_std = closed_forms.stddob_fast_growth_mimo(P.M, MH24, P.B, 80, 40)
        L = linearize(LoopSpec("stddob", MH24, 1e-4), P)
        assert L.growth == pytest.approx(max(g_std[0], -2.0), abs=2e-3)
        # exact inertia (M̂ = M): the degenerate pencil, eigenvalues of M^-1 B
        g_ex = closed_forms.stddob_fast_growth_mimo(P.M, P.M, P.B, 80, 40)
        L = linearize(LoopSpec("stddob_exact", None, 1e-4, njoints=2), P)
        assert L.growth == pytest.approx(max(g_ex[0], -2.0), abs=2e-3)
        # sensor TD DOB: ln|1 - lambda|/T + kd - x^T B x
        T = 1e-4
        g_td = closed_forms.tddob_sensor_fast_growth_mimo(P.M, MH24, P.B, T, 40)
        L = linearize(LoopSpec("tddob", MH24, T), P)
        ev = np.sort(np.log(np.abs(L.eigenvalues)) / T)
        for g in g_td:
            assert np.min(np.abs(ev - g)) < 1e-3 * max(1.0, abs(g)) + 0.2


def test_tddob_sensor_tde_limit_and_delay_bound() -> None:
    # T -> 0: stable iff 0 < m̂/m < 2 (the TDE condition); fast eigenvalue -> 1 - gamma
    m = 1.0
    for gamma, stable in [(0.3, True), (1.0, True), (1.9, True), (2.1, False), (3.0, False)]:
        L = linearize_scalar("tddob", m=m, mhat=gamma, T=1e-5, b=0.0)
        assert L.stable == stable
        if gamma > 1.5:
            assert np.min(np.abs(L.eigenvalues - (1 - gamma))) < 1e-3
    # what the delay adds (b = 0): P(-1) < 0 <=> gamma < 4/(2 + kd T); bisection on rho
    kd, T = 40.0, 5e-3
    lo, hi = 1.0, 2.5
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if linearize_scalar("tddob", m=m, mhat=mid, T=T, kd=kd).stable \
            else (lo, mid)
    assert lo == pytest.approx(4 / (2 + kd * T), rel=1e-6)
    # first order fast mode: (1 - gamma)(1 + (kd - b/m) T)
    L = linearize_scalar("tddob", m=2.0, mhat=3.8, T=1e-4, b=3.0, kd=kd)
    pred = closed_forms.tddob_sensor_fast_growth(2.0, 3.0, 3.8, 1e-4, kd)
    assert np.min(np.abs(np.log(np.abs(L.eigenvalues)) / 1e-4 - pred)) < 0.5


def test_ideal_tddob_fast_mode_is_m_over_m_plus_mhat() -> None:
    # the algebraic loop: u_k (1 + m̂/m) = u_{k-1} + ... -> z = m/(m + m̂), stable for any m̂
    for ratio in (0.2, 1.0, 5.0, 50.0):
        L = linearize_scalar("tddob", m=1.0, mhat=ratio, T=1e-5, accel="ideal")
        assert L.stable
        assert np.min(np.abs(L.eigenvalues - 1 / (1 + ratio))) < 1e-3


# ------------------------------------------------- the matrices are the controllers
CASES = [
    ("pd", {}), ("tddob", {"accel": "sensor"}), ("tddob", {"accel": "ideal"}),
    ("tddob", {"accel": "estimated", "estimator": "velocity", "accel_cutoff": 300.0}),
    ("tddob", {"accel": "estimated", "estimator": "position", "accel_cutoff": None}),
    ("stddob", {"K": 2.0}), ("stddob", {"K": [1.0, 3.0], "D": [1.0, 0.5]}),
    ("stddob", {"K": [1.0, 3.0], "K_side": "right"}), ("dob", {"g": [80.0, 150.0]}),
]


@pytest.mark.parametrize(("name", "params"), CASES)
def test_loop_matrix_reproduces_the_real_controller(two_link: Robot, name: str,
                                                    params: dict) -> None:
    # z_k = A^k z_0 must be the trajectory of tddob.controllers' class on the exact plant
    P = LinearPlant.from_robot(two_link, GOAL, viscous=[3.0, 2.0], gravity="linearised")
    T, r = 2e-3, np.array([0.01, -0.02])
    ctrl = build(name, nv=2, Mhat=0.9 * MH24, T=T, Kp=[80, 60], Kd=[40, 30], **params)
    L = linearize(ctrl, P)
    # regulation to 0 from y0 = -r (with Kg != 0 a shifted target is not the same loop
    # for PD, which leaves a gravity offset)
    run = simulate_linear(ctrl, P, T=T, steps=300, target=0.0, y0=-r)
    z = np.zeros(L.A.shape[0])
    z[:2] = -r
    for i, nm in enumerate(L.layout):  # position history starts at y0 (the arm was at rest)
        if nm.startswith(("y_prev", "q_prev")):  # the law names it q_prev, q_prev2
            z[i] = -r[int(nm[-2])]
    ys = []
    for _ in range(len(run.t)):
        ys.append(z[:2].copy())
        z = L.A @ z
    np.testing.assert_allclose(np.array(ys), run.y, atol=1e-11)
    # and the imperative transcription of docs/analysis.md agrees with both
    run2 = simulate_linear(LawController(spec_from(ctrl), P), P, T=T, steps=300, target=0.0,
                           y0=-r)
    np.testing.assert_allclose(run2.y, run.y, atol=1e-11)


def test_oracles_linearise_with_M_q0(two_link: Robot) -> None:
    P = LinearPlant.from_robot(two_link, GOAL, viscous=3.0, gravity="linearised")
    for name, params in [("ct", {}), ("stddob_exact", {"K": 2.0})]:
        spec = spec_from(build(name, nv=2, T=1e-3, Kp=80, Kd=40, robot=two_link, **params))
        L = linearize(spec, P)
        run = simulate_linear(LawController(spec, P), P, T=1e-3, steps=200, target=0.0,
                              y0=-0.01)
        z = np.zeros(L.A.shape[0])
        z[:2] = -0.01
        for k in range(len(run.t)):
            np.testing.assert_allclose(z[:2], run.y[k], atol=1e-12)
            z = L.A @ z


# ------------------------------------------------ agreement with simulation (issue)
GRID = [  # (controller, params, m, b, mhat, T): growth clearly away from zero
    ("stddob", {}, 3.5, 3.0, 2.4, 1e-3), ("stddob", {}, 0.8, 3.0, 0.8, 1e-3),
    ("stddob", {"K": 3.0}, 1.0, 0.5, 1.0, 2e-3), ("stddob", {"D": 3.0}, 1.0, 0.0, 1.0, 1e-3),
    ("stddob", {"K": 2.0}, 0.5, 3.0, 0.4, 5e-3), ("stddob", {"D": 4.0}, 2.0, 1.0, 1.5, 1e-3),
    ("stddob", {"K": 8.0}, 0.5, 4.0, 0.5, 1e-2),
    ("tddob", {}, 1.0, 0.5, 2.1, 1e-3), ("tddob", {}, 1.0, 0.5, 1.5, 2e-3),
    ("tddob", {}, 1.0, 3.0, 1.99, 1e-3), ("tddob", {}, 2.0, 0.0, 3.8, 5e-3),
    ("tddob", {}, 1.0, 0.0, 0.05, 1e-3), ("tddob", {"accel": "ideal"}, 1.0, 0.5, 5.0, 2e-3),
    ("tddob", {"accel": "estimated", "accel_cutoff": 300.0}, 1.0, 0.5, 1.5, 2e-3),
    ("tddob", {"accel": "estimated", "accel_cutoff": 2000.0}, 1.0, 0.5, 1.9, 1e-3),
    ("tddob", {"accel": "estimated", "estimator": "position", "accel_cutoff": None},
     1.0, 0.5, 1.5, 2e-3),
    ("dob", {"g": 200.0}, 1.0, 0.5, 1.5, 2e-3), ("dob", {"g": 2000.0}, 1.0, 0.5, 3.5, 2e-3),
    ("dob", {"g": 50.0}, 1.0, 0.5, 0.5, 1e-3),
    ("pd", {}, 1.0, 0.5, 1.5, 2e-3), ("pd", {}, 2.0, 1.0, 0.5, 5e-3),
    ("pd", {}, 0.5, 0.0, 2.0, 2e-2),
]


def test_growth_rates_agree_with_linear_simulation() -> None:
    # the real controller classes stepped against the exact ZOH plant; the envelope's rate
    # is measured from the error alone (no model) and compared with ln(rho)/T
    assert len(GRID) >= 20
    checked = 0
    for name, params, m, b, mh, T in GRID:
        P = LinearPlant.scalar(m, b)
        ctrl = build(name, nv=1, Mhat=[[mh]], T=T, Kp=80.0, Kd=40.0, **params)
        L = linearize(ctrl, P)
        assert abs(L.growth) > 0.1, (name, params, L.growth)
        horizon = 25.0 if L.growth > 0 else 10.0  # growing modes may start tiny
        steps = int(min(40_000, max(400, horizon / abs(L.growth) / T)))
        run = simulate_linear(ctrl, P, T=T, steps=steps, target=0.01, stop_at=1e9)
        g = measure_growth(run.t, run.e)
        env = np.max(np.abs(run.e), axis=1)
        half = len(env) // 2
        # predicted growth -> the envelope's second half ends above its start; decay -> below
        assert (env[-10:].max() > env[half:half + 10].max()) == (L.growth > 0), (name, params)
        assert g == pytest.approx(L.growth, rel=0.2), (name, params, m, b, mh, T, g)
        checked += 1
    assert checked >= 20


def test_growth_rates_agree_with_nonlinear_two_link_simulation(two_link: Robot) -> None:
    # tddob.simulate on the nonlinear arm (M(q), Coriolis, gravity, viscous friction), a
    # 1 urad step into the goal (fit while |e| < 100 urad); gravity is on and a constant
    # external torque G(q_goal) holds the arm there: the "linearised" plant about the goal
    from tddob.loop import simulate
    from tddob.plant import Friction, Plant
    from tddob.references import Step

    G0 = two_link.gravity(two_link.configuration(GOAL))
    plant = Plant(two_link, friction=Friction(Fv=3.0), disturbance=lambda t: G0)
    P = LinearPlant.from_robot(two_link, GOAL, viscous=3.0, gravity="linearised")
    safe = inertia.tde_safe(two_link, MH24)
    T = 1e-3
    cases = [("stddob", {}, MH24), ("stddob", {"D": 9.0}, MH24), ("tddob", {}, 1.005 * MH24),
             ("tddob", {}, safe * MH24), ("dob", {}, MH24)]
    for name, params, Mh in cases:
        ctrl = build(name, nv=2, Mhat=Mh, T=T, Kp=80.0, Kd=40.0, **params)
        L = linearize(ctrl, P)
        dur = 0.6 if L.growth > 20 else min(8.0, 6 / abs(L.growth))
        res = simulate(plant, ctrl, Step(GOAL), T=T, duration=dur, q0=GOAL - 1e-6,
                       v0=np.zeros(2), substeps=2, integrator="rk4")
        # the velocity error: for the sampled TD DOB's Nyquist mode the position footprint
        # of the alternating torque is ~(T/2)^2 smaller than that of Coriolis rectification
        # (v^2), which then grows at twice the rate; e_dot shows the mode itself
        e_dot = res.v_ref - res.v
        small = (np.max(np.abs(res.q_ref - res.theta), axis=1) < 1e-4) & (
            np.max(np.abs(e_dot), axis=1) < 0.05)  # stay in the linear regime
        n = int(np.argmin(small)) if not small.all() else len(small)
        g = measure_growth(res.t[:n], e_dot[:n], fit_from=0.5)
        assert g == pytest.approx(L.growth, rel=0.2), (name, params, g, L.growth)


def test_tddob_sensor_agrees_with_workspace_tde_condition(two_link: Robot) -> None:
    rep = inertia.tde_condition(two_link, MH24)
    assert not rep.satisfied
    P = LinearPlant.from_robot(two_link, rep.worst_q, viscous=3.0)
    assert not linearize(LoopSpec("tddob", MH24, 1e-4), P).stable
    Ms = inertia.tde_safe(two_link, MH24) * MH24
    assert inertia.tde_condition(two_link, Ms).satisfied
    for q2 in np.linspace(-math.pi, math.pi, 25):
        for T in (1e-4, 1e-3):
            P = LinearPlant.from_robot(two_link, [0.3, q2], viscous=3.0)
            assert linearize(LoopSpec("tddob", Ms, T), P).stable


def test_paper_configurations_sit_on_the_tde_boundary(two_link: Robot) -> None:
    # eq. (23)-(24) by hand: det(M̂ - 2 M(q)) = 1.28 - 2.56 cos^2 q2 = 0 at q2 = ±pi/4, so the
    # pencil eigenvalue is 2 and |1 - lambda| = 1 at the paper's initial and goal q; the
    # sampled-data correction (kd - x^T B x) T then decides: the sensor loop grows
    for q in ([0.7854, -0.7854], GOAL):
        M = two_link.mass_matrix(two_link.configuration(q))
        lam = np.linalg.eigvals(np.linalg.solve(M, MH24)).real.max()
        assert lam == pytest.approx(2.0, abs=1e-4)
    rows = paper_loops(1e-3, n_q2=13)
    keys = {"controller", "figure", "where", "q", "T", "rho", "growth", "freq", "stable"}
    assert all(keys <= set(r) for r in rows)
    by = {(r["figure"], r["where"]): r for r in rows}
    assert not by[("Fig. 8", "goal")]["stable"]
    assert by[("Fig. 8 (idealisation)", "goal")]["stable"]
    assert by[("Fig. 7", "goal")]["stable"]
    P = LinearPlant.from_robot(two_link, GOAL, viscous=3.0)
    g_lim = closed_forms.stddob_fast_growth_mimo(P.M, MH24, P.B, 80, 40)[0]
    for fig in ("Fig. 10", "Fig. 11", "Sec. V k=3"):
        assert by[(fig, "goal")]["growth"] == pytest.approx(g_lim, abs=0.02)
    json.dumps(rows)


# ------------------------------------------------------------------------ maps, API
def test_stability_map_boundary_and_plot(tmp_path) -> None:  # type: ignore[no-untyped-def]
    P = LinearPlant.scalar(1.0, 1.0)
    spec = LoopSpec("stddob", [[1.0]], 1e-4)
    bs, kps = np.linspace(0.5, 6, 12), np.linspace(10, 200, 11)
    m = stability_map(spec, P, ("b", bs), ("Kp", kps))
    assert m.rho.shape == (11, 12)
    np.testing.assert_array_equal(m.stable, m.rho < 1)
    expected = kps[:, None] * 1.0 < bs[None, :] * 40.0  # m kp < b kd (closed form)
    margin = np.abs(kps[:, None] - bs[None, :] * 40.0) > 2.0
    np.testing.assert_array_equal(m.stable[margin], expected[margin])
    m.plot(tmp_path / "map.png")
    assert (tmp_path / "map.png").stat().st_size > 1000
    json.dumps(m.to_dict())
    m2 = stability_map(LoopSpec("tddob", [[1.0]], 1e-3), P, ("T", [1e-4, 1e-3]),
                       ("alpha", [0.5, 1.5, 2.5]))
    assert m2.stable[:, 0].tolist() == [True, True, False]


def test_validation_errors() -> None:
    with pytest.raises(UnknownNameError, match="stddob"):
        LoopSpec("stdob", [[1.0]], 1e-3)
    with pytest.raises(ConfigError, match="T"):
        LoopSpec("pd", [[1.0]], 0.0)
    with pytest.raises(ShapeError):
        LoopSpec("pd", np.ones((2, 2, 2)), 1e-3)
    with pytest.raises(ConfigError, match="Mhat"):
        LoopSpec("pd", None, 1e-3, njoints=2)
    with pytest.raises(ConfigError, match="joints"):
        linearize(LoopSpec("pd", np.eye(2), 1e-3), LinearPlant.scalar(1.0))
    with pytest.raises(ConfigError, match="parameter"):
        stability_map(LoopSpec("pd", [[1.0]], 1e-3), LinearPlant.scalar(1.0),
                      ("Q", [1.0]), ("T", [1e-3]))
    with pytest.raises(ConfigError):
        LinearPlant.scalar(-1.0)


def test_cli_analyze(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from tddob.cli import main

    assert main(["analyze", "two_link", "--T", "1e-3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {r["figure"] for r in out["paper"]} >= {"Fig. 7", "Fig. 8", "Fig. 10", "Fig. 11"}
    assert main(["analyze", "--m", "1", "--b", "3", "--mhat-scalar", "1", "--controller",
                 "stddob", "--param", "K=2", "--map", "T,K", "--n", "6",
                 "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "rho =" in text and "stable" in text
    assert (tmp_path / "map_stddob_T_K.png").exists()
    assert (tmp_path / "analysis.json").exists()
    assert main(["analyze", "--controller", "pd"]) == 2  # scalar form without --m
