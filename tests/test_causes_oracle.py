"""The diagnosis' fast form (tddob.judgment.causes: lazy scans, each loop evaluated once,
boundaries sought only for the rows the text names) against its slow readable oracle
(tests/causes_oracle.py: every parameter's whole scan and boundary, the second
parameter's search over every row again): the same text, character for character, and
the same rows, on failing runs of every path of the text and on loops built directly."""

from __future__ import annotations

import numpy as np
import pytest

import causes_oracle as oracle  # tests/causes_oracle.py
from tddob.analysis import LinearPlant, LoopSpec
from tddob.judgment import causes
from tddob.model.robot import Robot
from tddob.scenario import Scenario


@pytest.fixture(autouse=True)
def _fresh():
    """Each test diagnoses anew (a remembered text would hide the fast form's own)."""
    causes._CAUSES.clear()
    yield
    causes._CAUSES.clear()


#: failing runs: saturated with a combined remedy (K = 1e12), chattering with the
#: nearest remedy beyond the top three (K = 3), diverged TD DOB (eq. 24's M̂, with the
#: TDE condition over the run's configurations), growing without limits (D, b at zero),
#: the Panda pinned by a torque-rate limit
RUNS = [
    {"robot": "two_link", "controller": "stddob", "params": {"K": 1e12}, "duration": 0.5},
    {"robot": "two_link", "controller": "stddob", "params": {"K": 3.0}, "duration": 1.0},
    {"robot": "two_link", "controller": "tddob", "params": {"accel": "sensor"},
     "mhat": "constant_part", "friction": {"Fc": [0.1, 0.1], "Fv": [0.2, 0.2]},
     "tau_limit": "none", "substeps": 10, "duration": 1.0},
    {"robot": "two_link", "controller": "stddob", "tau_limit": "none", "duration": 3.0},
    {"robot": "panda", "controller": "stddob", "tau_rate_limit": 60.0, "duration": 0.5},
]


def _run_qs(r):
    """The configurations _explain hands the diagnosis (its rows and the final reference)."""
    theta = r.metadata["verdict"]["predicted"]
    rows = r.theta[:: max(1, len(r.theta) // 50)]
    return np.vstack([rows, [theta["q"]]])


@pytest.mark.parametrize("case", RUNS, ids=lambda c: f"{c['robot']}-{c['controller']}-"
                         f"{c.get('params', {})}-{c.get('tau_rate_limit', '')}")
def test_a_failing_run_s_likely_cause_is_the_oracle_s(case):
    sc = Scenario.from_dict(case)
    b = sc.build()
    r = sc.run()
    assert not r.success and "likely cause: " in r.message, r.message
    md = r.metadata
    want = oracle.diagnose(b.robot, md["controller"], md["plant"], _run_qs(r),
                           md["verdict"]["predicted"], b.controller)
    assert want and r.message.split("likely cause: ")[1] == want


def _loops():
    arm = Robot.from_name("two_link")
    q = np.array([0.5, -0.3])
    Mh = np.array([[2.4, 0.8], [0.8, 0.8]])
    lp = LinearPlant.from_robot(arm, q, viscous=0.2, gravity="linearised")
    bare = LinearPlant.from_robot(arm, q, gravity="linearised")
    return [
        (LoopSpec("stddob", Mh, 1e-3, K=1e12), lp),
        (LoopSpec("stddob", Mh, 1e-3, K=3.0), bare),
        (LoopSpec("stddob", Mh, 1e-3, K=2.0, D=0.5), lp),
        (LoopSpec("tddob", Mh, 1e-3, accel="sensor"), lp),
        (LoopSpec("tddob", Mh, 1e-3, accel="estimated", accel_cutoff=2000.0), bare),
        (LoopSpec("dob", 3.0 * Mh, 1e-3, g=2000.0), lp),
        (LoopSpec("pd", Mh, 2e-2, Kp=400.0, Kd=150.0), lp),
        (LoopSpec("pd", Mh, 1e-3), lp),  # a stable loop: no cause
    ]


@pytest.mark.parametrize("i", range(len(_loops())))
def test_causes_and_sensitivities_equal_the_oracle_s(i):
    spec, plant = _loops()[i]
    assert causes.causes(spec, plant) == oracle.causes(spec, plant)
    # every row with its boundary (repr: NaN equals NaN, floats to the last bit)
    assert repr(causes.sensitivities(spec, plant)) == repr(oracle.sensitivities(spec, plant))


def _fields(spec):
    from dataclasses import fields

    return repr([(f.name, getattr(spec, f.name)) for f in fields(spec)])


@pytest.mark.parametrize("name,value", [
    ("Kp", np.array([3.0, 4.0])), ("Kd", np.array([0.0, 2.0])), ("K", 5.0),
    ("D", np.array([0.5, 0.0])), ("accel_cutoff", 30.0), ("g", np.array([7.0, 8.0])),
    ("T", 2e-3), ("accel_cutoff", None), ("Mhat", np.array([[3.0, 0.5], [0.5, 1.0]])),
    ("Mhat", np.array([[3.0, 0.5], [0.5 + 1e-12, 1.0]]))])
def test_with_field_is_replace(name, value):
    """LoopSpec.with_field (one field validated) gives replace's spec, field for field."""
    from dataclasses import replace

    Mh = np.array([[2.4, 0.8], [0.8, 0.8]])
    for spec in (LoopSpec("tddob", Mh, 1e-3, accel="estimated"),
                 LoopSpec("stddob", Mh, 1e-3, K=2.0, D=0.1)):
        assert _fields(spec.with_field(name, value)) == _fields(replace(spec, **{name: value}))


@pytest.mark.parametrize("name,value", [("Kp", np.array([0.0, 1.0])), ("K", -1.0),
                                        ("T", 1e-12), ("g", np.array([np.nan, 1.0])),
                                        ("D", np.array([1.0, 2.0, 3.0])),
                                        ("Mhat", -np.eye(2)), ("Mhat", np.eye(3)),
                                        ("Mhat", np.ones((2, 2, 2))),
                                        ("Mhat", [[1.0, np.inf], [np.inf, 1.0]])])
def test_with_field_refuses_what_replace_refuses(name, value):
    from dataclasses import replace

    from tddob.errors import TddobError

    spec = LoopSpec("stddob", np.array([[2.4, 0.8], [0.8, 0.8]]), 1e-3)
    with pytest.raises(TddobError) as fast:
        spec.with_field(name, value)
    with pytest.raises(TddobError) as slow:
        replace(spec, **{name: value})
    assert type(fast.value) is type(slow.value) and str(fast.value) == str(slow.value)


def test_with_field_on_an_mhat_its_check_would_change_is_replace():
    """An M̂ with a subnormal entry, which the symmetrisation 0.5 M + 0.5 M^T rounds:
    with_field takes the whole replace, whose check rounds it as a new spec's would."""
    from dataclasses import replace

    Mh = np.array([[2.0, 5e-324], [5e-324, 1.0]])
    spec = LoopSpec("stddob", Mh, 1e-3)
    object.__setattr__(spec, "Mhat", Mh)  # stored as given (its check would round it)
    assert (0.5 * Mh + 0.5 * Mh.T).tobytes() != Mh.tobytes()
    assert _fields(spec.with_field("Kp", 3.0)) == _fields(replace(spec, Kp=3.0))


def test_a_diagnosis_is_remembered_by_its_loop_s_content(monkeypatch):
    """The same loop (a new but equal spec and plant, another q0 and label) is diagnosed
    once; a plant with other viscous friction, or the registry holding another entry for
    the controller, is diagnosed again; every text is the oracle's."""
    from dataclasses import replace

    from tddob.controllers import CONTROLLERS

    causes._CAUSES.clear()
    calls = []
    real = causes._causes
    monkeypatch.setattr(causes, "_causes", lambda *a: calls.append(a) or real(*a))
    spec, plant = _loops()[1]
    first = causes.causes(spec, plant)
    again = causes.causes(replace(spec), replace(plant, q0=np.zeros(2), label="other"))
    assert first == again == oracle.causes(spec, plant) and len(calls) == 1
    other = plant.with_viscous(0.3)
    assert causes.causes(spec, other) == oracle.causes(spec, other) != first
    assert len(calls) == 2
    monkeypatch.setitem(CONTROLLERS, "stddob", replace(CONTROLLERS["stddob"]))
    assert causes.causes(spec, plant) == first and len(calls) == 3


def test_the_scan_s_first_stable_value_in_distance_order_is_the_whole_scan_s_pick():
    """The lazy scan's pick (the first stable candidate in the order of the whole scan's
    distances |ln(c / value)|, ties to the lower index) is the old pick (argmin of the
    distances over the stable candidates only), for any set of stable candidates: the
    distance of a candidate does not depend on which others are in the array."""
    rng = np.random.default_rng(0)
    for trial in range(3000):
        value = float(10 ** rng.uniform(-14, 14)) if trial % 3 else float(
            rng.choice([1.0, 80.0, 40.0, 1e-3, 1e12, 2.0, 3.0]))
        cands = value * causes._FACTORS
        if trial % 5 == 0:
            cands = cands[cands <= value * 10]
        ok = np.sort(rng.choice(cands.size, size=rng.integers(1, cands.size + 1),
                                replace=False))
        old = ok[np.argmin(np.abs(np.log(cands[ok] / value)))]
        order = np.argsort(np.abs(np.log(cands / value)), kind="stable")
        assert next(int(j) for j in order if j in set(ok.tolist())) == old


@pytest.mark.parametrize("b", [0.0, 0.3, np.array([0.1, 2.0]), 1e149])
def test_with_viscous_is_replace(b):
    """LinearPlant.with_viscous (B's check alone) gives replace's plant, field for field."""
    from dataclasses import replace

    from tddob import _validate as val

    plant = LinearPlant.from_robot(Robot.from_name("two_link"), [0.5, -0.3], viscous=0.2,
                                   gravity="linearised")
    slow = replace(plant, B=np.diag(val.joint_vector("b", b, 2, minimum=0.0)))
    assert _fields(plant.with_viscous(b)) == _fields(slow)


@pytest.mark.parametrize("b", [-1.0, 1e200, np.nan, np.array([1.0, 2.0, 3.0])])
def test_with_viscous_refuses_what_replace_refuses(b):
    from dataclasses import replace

    from tddob import _validate as val
    from tddob.errors import TddobError

    plant = LinearPlant.from_robot(Robot.from_name("two_link"), [0.5, -0.3])
    with pytest.raises(TddobError) as fast:
        plant.with_viscous(b)
    with pytest.raises(TddobError) as slow:
        replace(plant, B=np.diag(val.joint_vector("b", b, 2, minimum=0.0)))
    assert type(fast.value) is type(slow.value) and str(fast.value) == str(slow.value)
