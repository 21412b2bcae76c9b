"""tddob.scenario: one frozen, serialisable description of a run, one set of defaults."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from tddob.errors import ConfigError, ReferenceLimitError
from tddob.model.robot import Robot
from tddob.references import ReferenceLimitWarning
from tddob.scenario import DEFAULTS, Scenario, default_goal, default_start
from tddob.sweep import build_case, normalise_case


def test_defaults_are_the_dataclass_fields_and_the_sweep_case_keys() -> None:
    from tddob.sweep import CASE_KEYS

    assert CASE_KEYS is DEFAULTS
    s = Scenario("two_link")
    for key, value in DEFAULTS.items():
        if key not in ("robot", "params", "metrics", "reference"):  # tables: completed
            assert s.to_dict()[key] == json.loads(json.dumps(value)), key
    assert s.check_reference == "error" and s.duration == 3.0 and s.T == 1e-3


def test_round_trips_through_dict_json_and_files(tmp_path) -> None:
    s = Scenario.from_dict({"robot": "two_link", "controller": "stddob", "K": 2,
                            "friction": "paper", "reference": {"kind": "quintic"},
                            "noise": {"counts_per_rev": 4096, "position": 1e-4}})
    assert s.params["K"] == 2.0 and s.friction["Fc"] == 5.0
    assert Scenario.from_dict(s.to_dict()) == s
    assert Scenario.from_json(s.to_json()) == s
    assert Scenario.load(s.save(tmp_path / "s.json")) == s
    toml = tmp_path / "s.toml"
    toml.write_text('robot = "two_link"\ncontroller = "stddob"\nK = 2\nfriction = "paper"\n'
                    '[reference]\nkind = "quintic"\n[noise]\ncounts_per_rev = 4096\n'
                    'position = 1e-4\n')
    assert Scenario.load(toml) == s
    assert None not in json.loads(json.dumps(s.to_dict(drop_none=True))).values()
    assert Scenario.from_dict(s.to_dict(drop_none=True)) == s
    off = Scenario("two_link", tau_limit=None)  # limits off survives TOML's missing null
    assert off.tau_limit == "none" and Scenario.from_dict(off.to_dict(drop_none=True)) == off
    # the same run written differently: the same id; a different run: another
    assert Scenario("two_link", T=0.001, Kp=80) .id == Scenario("two_link").id
    assert Scenario("two_link", T=0.002).id != Scenario("two_link").id
    assert s.replace(K=3).params["K"] == 3.0 and s.params["K"] == 2.0
    assert hash(s) == hash(Scenario.from_dict(s.to_dict()))


def test_structure_errors_name_the_key() -> None:
    with pytest.raises(ConfigError, match="dureation: unknown key.*duration"):
        Scenario.from_dict({"robot": "two_link", "dureation": 1.0})
    with pytest.raises(ConfigError, match="check_reference: expected one of error, warn"):
        Scenario("two_link", check_reference="loud")
    with pytest.raises(ConfigError, match="locked_joints: expected a list of strings"):
        Scenario("two_link", locked_joints=[1])


def test_default_start_and_goal_stay_inside_the_limits() -> None:
    robot = Robot.from_name("two_link")
    lo, hi = robot.position_limits
    q = default_start(robot)
    assert np.all((q >= lo) & (q <= hi))
    near_top = hi - 0.1  # + 0.5 would leave the range: - 0.5 instead
    np.testing.assert_allclose(default_goal(robot, near_top), near_top - 0.5)
    b = Scenario("two_link", reference={"kind": "step", "q_start": list(near_top)}).build()
    np.testing.assert_allclose(b.q_goal, near_top - 0.5)
    assert np.all(b.q_goal <= hi)


def test_a_given_start_outside_the_limits_is_refused_or_warned_never_moved() -> None:
    robot = Robot.from_name("two_link")
    lo, _ = robot.position_limits
    start = [0.0, float(lo[1]) - 0.5]
    ref = {"kind": "step", "q_start": start, "q_goal": [0.0, 0.0]}
    with pytest.raises(ReferenceLimitError, match="reference.q_start: joint 'joint2'"):
        Scenario("two_link", reference=ref).build()
    with pytest.warns(ReferenceLimitWarning, match="joint2"):
        b = Scenario("two_link", reference=ref, check_reference="warn").build()
    np.testing.assert_array_equal(b.q0, start)  # not clamped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Scenario("two_link", reference=ref, check_reference="ignore").build()


def test_run_equals_simulate_of_build_and_carries_the_scenario() -> None:
    from tddob.loop import simulate

    s = Scenario("two_link", controller="stddob", params={"K": 1}, friction="paper",
                 duration=0.2, reference="paper", noise={"counts_per_rev": 2 ** 14}, seed=3)
    res = s.run()
    b = s.build()
    ref = simulate(b.plant, b.controller, b.reference, **b.sim_kwargs)
    np.testing.assert_array_equal(res.q, ref.q)
    assert Scenario.from_dict(res.metadata["scenario"]) == s


def test_a_sweep_case_is_a_scenario() -> None:
    case = normalise_case({"robot": "two_link", "controller": "stddob", "K": 2,
                           "duration": 0.1})
    assert case == Scenario.from_dict(case).to_dict()
    built = build_case(case)
    mine = Scenario.from_dict(case).build()
    np.testing.assert_array_equal(built.controller.spec.Mhat, mine.controller.spec.Mhat)
    assert built.sim_kwargs.keys() == mine.sim_kwargs.keys()


def test_one_out_of_limit_policy_in_python_too() -> None:
    """simulate() and simulate_batch() refuse an out-of-limit reference by default, as the
    CLI (tests/test_cli_errors.py: sim-q-goal-outside) and a Scenario do."""
    import tddob

    robot = Robot.from_name("two_link")
    plant = tddob.Plant(robot)
    ctrl = tddob.build("pd", nv=2, Mhat=np.eye(2), T=1e-3, Kp=80.0, Kd=40.0)
    far = tddob.Step([9.0, 0.0])
    with pytest.raises(ReferenceLimitError, match="joint1"):
        tddob.simulate(plant, ctrl, far, T=1e-3, duration=0.01)
    with pytest.raises(ReferenceLimitError, match="joint1"):
        tddob.simulate_batch(plant, ctrl, far, T=1e-3, duration=0.01, B=2)
    with pytest.raises(ReferenceLimitError, match="joint1"):
        Scenario("two_link", reference={"kind": "step", "q_goal": [9.0, 0.0]},
                 duration=0.01).run()
    with pytest.warns(ReferenceLimitWarning):
        tddob.simulate(plant, ctrl, far, T=1e-3, duration=0.01, check_reference="warn")


def test_controller_spelling_round_trips() -> None:
    from tddob.scenario import controller_label, parse_controller

    assert parse_controller("stddob:K=2,D=10") == ("stddob", {"K": 2, "D": 10})
    assert parse_controller("tddob:accel=sensor") == ("tddob", {"accel": "sensor"})
    assert controller_label("stddob", {"D": 10.0, "K": 2.0}) == "stddob:K=2,D=10"
    s = Scenario.from_dict({"robot": "two_link", "controller": "stddob:K=2,D=10"})
    assert (s.controller, s.params["K"], s.params["D"]) == ("stddob", 2.0, 10.0)
    assert s.label == "stddob:K=2,D=10" and Scenario("two_link").label == "pd"
    with pytest.raises(ConfigError, match="K: given both"):
        Scenario.from_dict({"robot": "two_link", "controller": "stddob:K=2", "K": 3})
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        parse_controller("stddob:K")


def test_the_loop_strategy_is_a_scenario_field_and_a_cli_flag(tmp_path) -> None:
    """``loop`` reaches simulate(): both strategies run the same law to ~1e-12, and the
    Result says which ran; the CLI's --loop sets it; a bad value is refused by name."""
    from tddob.cli import main

    base = dict(robot="two_link", controller="stddob:K=1,D=10", friction="paper",
                duration=0.3, reference="paper")
    runs = {lp: Scenario(**base, loop=lp).run() for lp in ("fused", "reference")}
    assert {lp: r.metadata["loop"] for lp, r in runs.items()} == {
        "fused": "fused", "reference": "reference"}
    np.testing.assert_allclose(runs["fused"].q, runs["reference"].q, rtol=0, atol=1e-12)
    assert Scenario(**base).loop == "auto"
    assert Scenario(**base).run().metadata["loop"] in ("kernel", "fused")
    with pytest.raises(ConfigError, match="loop: expected one of auto, reference, fused"):
        Scenario("two_link", loop="fast")
    assert main(["simulate", "two_link", "--controller", "pd", "--duration", "0.1",
                 "--loop", "reference", "--out", str(tmp_path / "r"), "--json"]) == 0
    meta = json.loads((tmp_path / "r" / "result.json").read_text())
    assert meta["metadata"]["loop"] == "reference"
