"""tddob.judgment.fragility: a margin below its threshold is named in the verdict.

Thresholds (the issue's): phase margin < 10 deg, delay margin < T. The paper's damped STD
DOB (k = 2, D = 10) at the goal has a phase margin of 0.34 deg on joint 0 (the
loop-at-a-time margins of tddob.analysis.frequency, tested there against a plant whose
actuator gain is scaled onto the unit circle); PD on the same arm has none below them.
"""

from __future__ import annotations

import numpy as np
import pytest

from tddob.analysis import LinearPlant, LoopSpec
from tddob.judgment.fragility import assess, fragile_flags
from tddob.model import inertia


def test_flags_name_the_joint_and_the_threshold():
    margins = [{"joint": 0, "phase_margin_deg": 9.9, "delay_margin_s": 2e-3},
               {"joint": 1, "phase_margin_deg": 10.0, "delay_margin_s": 0.9e-3},
               {"joint": 2, "phase_margin_deg": None, "delay_margin_s": None}]
    assert fragile_flags(margins, 1e-3, ["a", "b", "c"]) == [
        "a phase margin 9.9 deg < 10", "b delay margin 0.9 ms < T"]
    assert fragile_flags(margins[2:], 1e-3) == []


@pytest.fixture(scope="module")
def goal_plant(two_link):
    return LinearPlant.from_robot(two_link, [1.355, 0.7854], viscous=3.0,
                                  gravity="linearised")


def test_paper_damped_stddob_is_fragile_pd_is_not(two_link, goal_plant):
    Mhat = inertia.constant_part(two_link)
    st = assess(LoopSpec("stddob", Mhat, 1e-3, K=2.0, D=10.0), goal_plant)
    assert st["fragile"] is True
    assert st["fragile_why"][0].startswith("joint 0 phase margin 0.339 deg")
    pd = assess(LoopSpec("pd", Mhat, 1e-3), goal_plant)
    assert pd == {"fragile": False, "fragile_why": []}


def test_unstable_loop_is_not_judged(two_link, goal_plant):
    spec = LoopSpec("stddob", inertia.constant_part(two_link), 1e-3, K=1.0)  # undamped
    assert assess(spec, goal_plant) == {"fragile": None, "fragile_why": []}


def test_verdict_of_a_run_carries_the_flag(two_link):
    import tddob

    ctrl = tddob.build("stddob", nv=2, Mhat=inertia.constant_part(two_link), T=1e-3,
                       Kp=80.0, Kd=40.0, K=2.0, D=10.0)
    res = tddob.simulate(tddob.Plant(two_link, friction=tddob.Friction.paper(),
                                     tau_limit=None), ctrl, tddob.Step([1.355, 0.7854]),
                         T=1e-3, duration=0.5, q0=np.array([1.355, 0.7854]) + 1e-3)
    assert res.verdict.predicted["fragile"] is True
    assert "FRAGILE: joint1 phase margin 0.339 deg < 10" in res.verdict.text()  # by name
