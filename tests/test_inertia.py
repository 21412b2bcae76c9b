"""Constant-inertia extractors and the TDE condition."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tddob import Robot
from tddob.errors import ConfigError, ShapeError, UnknownNameError
from tddob.model import inertia

PAPER_EQ24 = np.array([[2.4, 0.8], [0.8, 0.8]])  # the paper's eq. (24)


@pytest.fixture(scope="module")
def arm() -> Robot:
    return Robot.from_name("two_link")


def test_constant_part_is_paper_eq24(arm: Robot) -> None:
    np.testing.assert_allclose(inertia.constant_part(arm), PAPER_EQ24, rtol=0, atol=1e-9)


def test_constant_part_is_exact_on_a_7dof_arm() -> None:
    # the 3-node rule is exact for degree <= 2 per joint; a 5-node rule must agree
    robot = Robot.from_name("panda")
    M3 = inertia.constant_part(robot)
    M5 = inertia.constant_part(robot, points=5)
    np.testing.assert_allclose(M3, M5, rtol=0, atol=1e-12)


def test_constant_part_matches_monte_carlo_mean() -> None:
    # an independent (slow, readable) estimate: the plain mean over uniform angles
    robot = Robot.from_name("ur5")
    rng = np.random.default_rng(0)
    n = 4000
    acc = sum(robot.mass_matrix(robot.configuration(rng.uniform(-np.pi, np.pi, 6)))
              for _ in range(n)) / n
    M = inertia.constant_part(robot)
    assert np.max(np.abs(acc - M)) < 0.05 * np.max(np.abs(M))


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_every_extractor_gives_an_spd_matrix(name: str) -> None:
    robot = Robot.from_name(name)
    for ex in inertia.EXTRACTORS:
        M = inertia.extract(ex, robot)
        assert M.shape == (robot.nv, robot.nv)
        assert np.array_equal(M, M.T)
        assert np.linalg.eigvalsh(M)[0] > 0, ex


def test_helpers_and_user_matrix(arm: Robot) -> None:
    np.testing.assert_array_equal(inertia.diagonal(PAPER_EQ24), np.diag([2.4, 0.8]))
    np.testing.assert_allclose(inertia.scaled(PAPER_EQ24, 0.5), 0.5 * PAPER_EQ24)
    np.testing.assert_array_equal(inertia.user_matrix(PAPER_EQ24, 2), PAPER_EQ24)
    with pytest.raises(ShapeError):
        inertia.user_matrix(np.eye(3), 2)
    with pytest.raises(ConfigError, match="symmetric"):
        inertia.user_matrix([[1.0, 0.5], [0.0, 1.0]], 2)
    with pytest.raises(ConfigError, match="positive-definite"):
        inertia.user_matrix([[1.0, 2.0], [2.0, 1.0]], 2)
    with pytest.raises(ConfigError, match="alpha"):
        inertia.scaled(PAPER_EQ24, -1.0)
    with pytest.raises(UnknownNameError, match="constant_part"):
        inertia.extract("constant", arm)
    np.testing.assert_allclose(inertia.at_configuration(arm, [0.0, 0.0]),
                               [[4.0, 1.6], [1.6, 0.8]], atol=1e-12)


def test_tde_condition_of_eq24_on_two_link_exact_worst_case(arm: Robot) -> None:
    # independent derivation: at q2 = 0, M = [[4, 1.6], [1.6, 0.8]] and the eigenvalues of
    # M^-1 M̂ are 2 ± sqrt(2); the radius max|1 - lambda| = 1 + sqrt(2) is the worst case
    rep = inertia.tde_condition(arm, PAPER_EQ24)
    assert rep.grid_exact
    assert not rep.satisfied
    np.testing.assert_allclose(rep.max_radius, 1 + np.sqrt(2), atol=1e-9)
    np.testing.assert_allclose([rep.lambda_min, rep.lambda_max],
                               [2 - np.sqrt(2), 2 + np.sqrt(2)], atol=1e-9)
    assert 0.0 < rep.violation_fraction < 1.0


def test_tde_condition_matches_brute_force(arm: Robot) -> None:
    rng = np.random.default_rng(3)
    radii = []
    for _ in range(300):
        q = arm.random_configuration(rng)
        lam = np.linalg.eigvals(np.linalg.solve(arm.mass_matrix(q), PAPER_EQ24))
        radii.append(np.max(np.abs(1 - lam)))
    rep = inertia.tde_condition(arm, PAPER_EQ24)
    assert max(radii) <= rep.max_radius + 1e-12


def test_tde_safe_meets_the_margin(arm: Robot) -> None:
    alpha = inertia.tde_safe(arm, PAPER_EQ24, margin=0.1)
    assert 0 < alpha < 1
    rep = inertia.tde_condition(arm, alpha * PAPER_EQ24)
    assert rep.satisfied and rep.max_radius <= 0.9 + 1e-9
    # and it is the largest such alpha: a little more breaks the margin
    assert inertia.tde_condition(arm, 1.01 * alpha * PAPER_EQ24).max_radius > 0.9


def test_tde_safe_reports_when_no_alpha_exists() -> None:
    robot = Robot.from_name("panda")
    M = inertia.constant_part(robot)
    with pytest.raises(ConfigError, match="best margin"):
        inertia.tde_safe(robot, M, margin=0.1, n=300)
    alpha = inertia.tde_safe(robot, M, margin=0.1, side="upper", n=300)
    rep = inertia.tde_condition(robot, alpha * M, n=300)
    assert rep.satisfied


def test_tde_radius_takes_both_ends_of_the_spectrum_against_the_closed_form_two_link():
    """rho(I - M(q)^-1 M̂) = max(1 - lambda_min, lambda_max - 1) (the eigenvalues are > 0).
    Independently: two_link's M(q) in closed form (point masses 5 kg, links 0.4 m:
    M11 = 2.4 + 1.6 c2, M12 = 0.8 + 0.8 c2, M22 = 0.8), the pencil by scipy's eigh over a
    fine q2 grid. With a small scale of eq. (24)'s M̂ the radius comes from lambda_min,
    which a radius from lambda_max alone (|1 - lambda_max|) misses."""
    from scipy.linalg import eigh

    robot = Robot.from_name("two_link")
    Mh = np.array([[2.4, 0.8], [0.8, 0.8]])
    for alpha in (0.2, 1.0):
        want, want_max_only = 0.0, 0.0
        for q2 in np.linspace(-np.pi, np.pi, 3601):
            c2 = math.cos(q2)
            M = np.array([[2.4 + 1.6 * c2, 0.8 + 0.8 * c2], [0.8 + 0.8 * c2, 0.8]])
            lam = eigh(alpha * Mh, M, eigvals_only=True)  # the eigenvalues of M^-1 alpha M̂
            want = max(want, 1.0 - lam[0], lam[-1] - 1.0)
            want_max_only = max(want_max_only, abs(1.0 - lam[-1]))
        rep = inertia.tde_condition(robot, alpha * Mh, grid=64)
        assert rep.max_radius == pytest.approx(want, abs=1e-6), alpha
        if alpha == 0.2:
            assert abs(want - want_max_only) > 0.05  # the test tells the two apart
            assert rep.max_radius == pytest.approx(1.0 - 0.2 * (2.0 - math.sqrt(2.0)), abs=1e-6)
