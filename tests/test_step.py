"""The default plant step (tddob.loop.step, tddob.analysis.integrators) and the convergence
check (tddob.loop.convergence).

Oracles: the integrator's linear map is checked against stepping the linear plant by hand
(semi-implicit Euler, RK4) and against the exact ZOH map as h -> 0; the integrator-only
instability of the Panda with Fv = 20 is the issue's case (h b / m ~ 3 > 2 on the wrist)
and is checked against a run at h = T (diverges) and at the chosen step (settles).
"""

from __future__ import annotations

import numpy as np
import pytest

from tddob.analysis.integrators import integrator_loop, integrator_map
from tddob.analysis.loops import LinearPlant, discretize
from tddob.errors import ConfigError
from tddob.loop import check_convergence
from tddob.scenario import Scenario


def _plant() -> LinearPlant:
    M = np.array([[2.0, 0.3], [0.3, 0.5]])
    return LinearPlant(M, np.diag([3.0, 1.0]), np.array([[4.0, 1.0], [1.0, 2.0]]))


def test_euler_map_is_the_hand_stepped_plant():
    p, T, s = _plant(), 1e-3, 3
    Ad, Bd = integrator_map(p, T, "euler", s)
    rng = np.random.default_rng(0)
    y, v, u = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)
    x0 = np.concatenate([y, v])
    h = T / s
    for _ in range(s):
        a = np.linalg.solve(p.M, u - p.B @ v - p.Kg @ y)
        v = v + h * a
        y = y + h * v
    np.testing.assert_allclose(Ad @ x0 + Bd @ u, np.concatenate([y, v]), rtol=1e-12)


def test_rk4_map_is_the_hand_stepped_plant_and_both_converge_to_zoh():
    p, T = _plant(), 1e-2
    rng = np.random.default_rng(1)
    y, v, u = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)
    x0 = np.concatenate([y, v])

    def f(x):
        return np.concatenate([x[2:], np.linalg.solve(p.M, u - p.B @ x[2:] - p.Kg @ x[:2])])

    x = x0.copy()
    k1 = f(x); k2 = f(x + T / 2 * k1); k3 = f(x + T / 2 * k2); k4 = f(x + T * k3)  # noqa: E702
    x = x + T / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    Ad, Bd = integrator_map(p, T, "rk4", 1)
    np.testing.assert_allclose(Ad @ x0 + Bd @ u, x, rtol=1e-12)
    Ae, Be = discretize(p, 0.5)
    for integ, order in (("euler", 1), ("rk4", 4)):
        errs = [np.abs(np.hstack(integrator_map(p, 0.5, integ, s)) - np.hstack([Ae, Be])).max()
                for s in (8, 16)]
        assert errs[1] < errs[0] * 0.6 ** order  # the map converges at the method's order


def test_the_default_step_is_chosen_and_reported():
    r = Scenario(robot="two_link", controller="pd", duration=0.2).run()
    step = r.metadata["step"]
    assert step["rule"] == "modes" and step["converged"] and step["mode_error"] <= 0.01
    assert r.metadata["substeps"] == step["substeps"] == 1
    given = Scenario(robot="two_link", controller="pd", duration=0.2, substeps=3).run()
    assert given.metadata["step"]["rule"] == "given" and given.metadata["substeps"] == 3


@pytest.mark.slow
def test_panda_viscous_friction_is_integrated_stably_by_default():
    # the case: PD, Fv = 20 N m s/rad. At h = T semi-implicit Euler is unstable on
    # the light wrist (the run diverges) while the exact ZOH loop is stable
    base = Scenario(robot="panda", controller="pd", friction={"Fv": 20.0}, duration=0.5)
    at_T = base.replace(substeps=1).run()
    assert not at_T.success and "v_bound" in at_T.message
    auto = base.run()
    assert auto.success and auto.metadata["substeps"] >= 8, auto.metadata["step"]
    assert auto.metadata["step"]["converged"]
    b = base.build()
    from tddob.analysis.spec import spec_from

    lp = LinearPlant.from_robot(b.robot, b.q_goal, viscous=20.0, gravity="linearised")
    il = integrator_loop(spec_from(b.controller), lp, "euler", 1)
    assert il["exact"]["stable"] and not il["integrated"]["stable"] and il["integrator_only"]


def test_check_convergence_compares_the_run_at_half_the_step():
    sc = Scenario(robot="two_link", controller="pd", duration=0.3)
    c = check_convergence(sc)
    assert c.substeps == (1, 2) and c.kinds[0] == c.kinds[1]
    assert c.converged and 0 < c.error_diff < 0.01, c.text
    assert c.text.startswith("converged: h = 0.001 s vs 0.0005 s")
    r = sc.run()
    assert check_convergence(r, factor=4).substeps == (1, 4)
    with pytest.raises(ConfigError, match="factor: expected an integer >= 2, got 1"):
        check_convergence(sc, factor=1)
    with pytest.raises(ConfigError, match="what: expected a Scenario or a Result, got int"):
        check_convergence(3)


def test_check_convergence_takes_a_fine_run_the_caller_already_has():
    # the paper's reproduction judges its claims on the fine runs and passes them in
    sc = Scenario(robot="two_link", controller="pd", duration=0.3)
    coarse, fine = sc.run(), sc.replace(substeps=2).run()
    given = check_convergence(coarse, fine=fine)
    assert given == check_convergence(coarse)  # the same as running it itself
    with pytest.raises(ConfigError, match=r"fine: expected a run at 2 sub-steps \(2 x the "
                                          r"coarse run's 1\), got 4"):
        check_convergence(coarse, fine=sc.replace(substeps=4).run())
