"""tddob.analysis.disk: disk margins, one joint at a time and all joints at once.

Oracles, independent of the frequency responses the margins are read from:

* the eigenvalues of the closed loop with a *complex* actuator factor f on the disk's
  boundary at the worst frequency: one of them must sit on the unit circle there;
* uniform real actuator gains inside the disk gain range keep the loop stable
  (``closed_loop``'s eigenvalues with M, B, Kg divided by the gain: a gain on the torque);
* mu of a rank-one matrix u v^H over scalar complex blocks is sum |u_i| |v_i| (exact), of a
  diagonal matrix its largest |entry|; a decoupled arm's multi-loop margin is its worst
  loop's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tddob.analysis import LinearPlant, LoopSpec, linearize
from tddob.analysis.disk import disk_gain_phase, disk_margins, mu_bounds
from tddob.analysis.frequency import _joint_loop, loop_io
from tddob.model import inertia


@pytest.fixture(scope="module")
def paper_loop(two_link):
    plant = LinearPlant.from_robot(two_link, [1.355, 0.7854], viscous=3.0,
                                   gravity="linearised")
    spec = LoopSpec("pd", inertia.constant_part(two_link), 1e-3)
    return spec, plant


def test_rank_one_and_diagonal_mu_are_exact():
    rng = np.random.default_rng(0)
    u = rng.normal(size=3) + 1j * rng.normal(size=3)
    v = rng.normal(size=3) + 1j * rng.normal(size=3)
    lo, up = mu_bounds(np.outer(u, v.conj()), refine=True)
    exact = float(np.sum(np.abs(u) * np.abs(v)))
    assert up == pytest.approx(exact, rel=1e-3) and lo <= up + 1e-12
    d = np.diag([0.3, -2.0 + 1j, 0.5])
    assert mu_bounds(d) == pytest.approx((abs(-2 + 1j), abs(-2 + 1j)))
    M = rng.normal(size=(4, 4)) + 1j * rng.normal(size=(4, 4))
    lo, up = mu_bounds(M, refine=True)
    assert lo <= up <= np.linalg.norm(M, 2) + 1e-12


def test_disk_gain_phase_of_python_control_siso_formulas():
    # alpha = 2 (skew 0): gamma in [0, inf), a 90 deg disk phase margin
    gmin, gmax, dgm, dpm = disk_gain_phase(2.0)
    assert gmin == 0 and math.isinf(gmax) and dpm == 90.0
    gmin, gmax, dgm, dpm = disk_gain_phase(0.5)
    assert gmin == pytest.approx(0.6) and gmax == pytest.approx(1 / 0.6)
    assert dgm == pytest.approx(20 * math.log10(1 / 0.6))


def _complex_gain_loop(io, f: np.ndarray) -> np.ndarray:
    """The closed loop with tau_in = diag(f) tau_cmd (no feed-through here)."""
    assert not np.any(io.D_open)
    return io.A_open + io.B_open @ np.diag(f) @ io.C_open


def test_per_joint_disk_margin_puts_a_pole_on_the_unit_circle(paper_loop):
    spec, plant = paper_loop
    io = loop_io(spec, plant)
    d = disk_margins(io, plant)
    assert d["closed_loop_stable"]
    for row in d["loops"]:
        j, alpha, w = row["joint"], row["alpha"], 2 * math.pi * row["peak_hz"]
        Aj, Bj, Cj, Dj = _joint_loop(io, j)
        # L_j at the peak, and the factor on the disk boundary that makes 1 + f L = 0
        z = np.exp(1j * w * io.T)
        L = -(Cj @ np.linalg.solve(z * np.eye(len(Aj)) - Aj, Bj) + Dj)[0, 0]
        f = -1.0 / L
        delta = 2 * (f - 1) / (f + 1)  # f = (1 + delta/2) / (1 - delta/2)
        assert abs(delta) == pytest.approx(alpha, rel=2e-3)
        fs = np.ones(io.nv, dtype=complex)
        fs[j] = f
        lam = np.linalg.eigvals(_complex_gain_loop(io, fs))
        k = np.argmin(np.abs(lam - z))
        assert abs(lam[k] - z) < 1e-6


def test_multiloop_margin_is_no_larger_than_any_joint_and_uniform_gains_inside_are_stable(
        paper_loop):
    spec, plant = paper_loop
    d = disk_margins(spec, plant)
    m = d["multiloop"]
    assert m["alpha"] <= min(x["alpha"] for x in d["loops"]) * (1 + 1e-6)
    assert m["alpha"] <= m["alpha_upper"] * (1 + 1e-9)
    gmin, gmax = m["gamma"]
    for g in (gmin * 1.001, 0.5 * (gmin + gmax), min(gmax, 1e6) * 0.999):
        # a gain g on every actuator = the plant with M, B, Kg divided by g
        scaled = LinearPlant(plant.M / g, plant.B / g, plant.Kg / g, q0=plant.q0)
        assert linearize(spec, scaled).stable, g


def test_decoupled_arm_multiloop_equals_its_worst_loop():
    M = np.diag([1.5, 0.4])
    plant = LinearPlant(M, np.diag([3.0, 1.0]), np.zeros((2, 2)))
    spec = LoopSpec("stddob", np.diag([1.0, 0.5]), 1e-3, K=1.0, D=5.0)
    d = disk_margins(spec, plant)
    worst = min(x["alpha"] for x in d["loops"])
    assert d["multiloop"]["alpha"] == pytest.approx(worst, rel=1e-3)
    assert d["multiloop"]["alpha_upper"] == pytest.approx(worst, rel=1e-3)
