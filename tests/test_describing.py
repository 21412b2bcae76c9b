"""tddob.analysis.describing: limit cycles from saturation and Coulomb friction.

Oracles: python-control's saturation describing function (the biased one reduces to it at
zero bias; a bias only lowers the first harmonic); and simulation: the paper's STD DOB
k = 1 on its arm (M̂ eq. 24, friction eq. 22, the URDF's 1000 N m limits on) settles into a
26 Hz cycle of 0.0092 rad on joint 0, which the harmonic balance must find within 15 % in
frequency and 30 % in amplitude, as a *stable* cycle.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tddob.analysis import LinearPlant, spec_from
from tddob.analysis.describing import _BiasedSaturation, limit_cycles


def test_biased_saturation_reduces_to_python_control_and_bias_lowers_the_gain():
    import control

    ref = control.saturation_nonlinearity(2.0)
    for a in (0.5, 2.0, 3.0, 10.0, 100.0):
        assert _BiasedSaturation(2.0, 0.0).describing_function(a) == pytest.approx(
            ref.describing_function(a), rel=1e-4)
        lo = _BiasedSaturation(2.0, 1.0).describing_function(a)
        assert lo == pytest.approx(_BiasedSaturation(2.0, -1.0).describing_function(a))
        assert lo <= ref.describing_function(a) + 1e-12


@pytest.fixture(scope="module")
def paper_stddob():
    from tddob.paper import runs

    robot = runs.paper_robot()
    run = next(r for r in runs.RUNS if r.key == "stddob_k1")
    plant = LinearPlant.from_robot(robot, list(runs.Q_GOAL), viscous=runs.FV,
                                   gravity="linearised")
    return robot, run, spec_from(runs.build_run(run, robot, 1e-3)), plant


def test_no_cycle_without_a_nonlinearity(paper_stddob):
    _, _, spec, plant = paper_stddob
    d = limit_cycles(spec, plant, amplitudes=np.geomspace(1e-4, 1.0, 5))
    assert d["cycles"] == [] and d["verdict"].startswith("none predicted: the loop is unstable")


def test_saturation_cycle_of_the_paper_stddob_matches_the_simulation(paper_stddob):
    from tddob.loop import simulate
    from tddob.paper import runs
    from tddob.plant import Friction, Plant
    from tddob.references import Step

    robot, run, spec, plant = paper_stddob
    g = robot.gravity(robot.configuration(list(runs.Q_GOAL)))
    d = limit_cycles(spec, plant, tau_limit=robot.effort_limits, tau_bias=g)
    c = d["stable_cycle"]
    assert c is not None, d["verdict"]
    res = simulate(Plant(robot, friction=Friction(Fc=runs.FC, Fv=runs.FV), tau_limit="urdf"),
                   runs.build_run(run, robot, 1e-3), Step(list(runs.Q_GOAL)), T=1e-3,
                   duration=12.0, q0=np.array(runs.Q0), substeps=runs.default_substeps(1e-3))
    m = res.t >= res.t[-1] - 4.0
    e = res.error[m] - res.error[m].mean(axis=0)
    amp = float(np.max(np.abs(e[:, 0])))
    spec_ = np.abs(np.fft.rfft(e[:, 0]))
    f_sim = float(np.fft.rfftfreq(e.shape[0], 1e-3)[1 + int(np.argmax(spec_[1:]))])
    assert c["frequency_hz"] == pytest.approx(f_sim, rel=0.15)
    assert c["amplitudes_rad"][0] == pytest.approx(amp, rel=0.30)
    assert math.isclose(c["frequency_hz"], 26.0, rel_tol=0.02)  # what the runs measured
