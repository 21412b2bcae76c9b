"""Any URDF from every command: --package-dir and --lock wherever a robot is loaded, and
``tddob viz result.npz`` finds the robot of a run made from a URDF path."""

from __future__ import annotations

import argparse
import json
import shutil

from tddob.cli import build_parser, main
from tddob.model import catalog


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_every_command_that_loads_a_robot_takes_package_dirs_and_locks() -> None:
    for name in ("simulate", "inspect", "viz", "analyze", "edit-urdf", "compare"):
        flags = {o for a in _subparsers()[name]._actions for o in a.option_strings}
        assert {"--package-dir", "--lock"} <= flags, name


def test_simulate_help_marks_no_required_flag_with_a_default() -> None:
    text = _subparsers()["simulate"].format_help()
    assert "(default: None)" not in text
    out_help = text[text.index("--out OUT"):].split("\n")[0:2]
    assert "default" not in " ".join(out_help)


def test_viz_finds_the_robot_of_a_result_made_from_a_urdf_path(tmp_path, capsys) -> None:
    urdf = tmp_path / "arm" / "my_arm.urdf"
    urdf.parent.mkdir()
    shutil.copy(catalog.entry("two_link").path(), urdf)
    assert main(["simulate", str(urdf), "--out", str(tmp_path / "run"), "--duration", "0.05",
                 "--no-plots", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["scenario"]["robot"] == str(urdf)
    assert main(["viz", str(tmp_path / "run" / "result.npz"), "--out",
                 str(tmp_path / "v.html"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["kind"] == "animation"


def test_one_controller_spelling_in_simulate_and_sweeps(tmp_path, capsys) -> None:
    from tddob.sweep import case_id

    runs = {}
    for name, argv in {"inline": ["--controller", "stddob:K=2"],
                       "param": ["--controller", "stddob", "--param", "K=2"]}.items():
        assert main(["simulate", "two_link", *argv, "--out", str(tmp_path / name),
                     "--duration", "0.02", "--no-plots", "--json"]) in (0, 1)
        runs[name] = json.loads(capsys.readouterr().out)["scenario"]
    assert runs["inline"] == runs["param"]
    assert runs["inline"]["controller"] == "stddob" and runs["inline"]["params"]["K"] == 2.0
    assert case_id({"robot": "two_link", "controller": "stddob:K=2"}) == case_id(
        {"robot": "two_link", "controller": "stddob", "K": 2})


def test_inspect_prints_an_unbounded_lower_limit_as_minus_inf(capsys) -> None:
    assert main(["inspect", "double_pendulum_continuous", "--samples", "10"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines()]
    joints = [r for r in rows if len(r) == 5 and r[1] == "-inf"]
    assert joints and all(r[2] == "inf" for r in joints)


def test_viz_finds_the_urdf_of_a_plain_simulate_run(tmp_path, capsys) -> None:
    """A Result from tddob.simulate (no Scenario) records where its robot came from."""
    import re

    import tddob

    text = catalog.entry("two_link").path().read_text()
    urdf = tmp_path / "my_arm.urdf"
    urdf.write_text(re.sub(r'<robot name="[^"]*"', '<robot name="my_arm"', text, count=1))
    robot = tddob.load_robot(str(urdf))
    assert robot.name == "my_arm"
    ctrl = tddob.build("pd", nv=2, Mhat=tddob.model.inertia.constant_part(robot), T=1e-3,
                       Kp=80.0, Kd=40.0)
    res = tddob.simulate(tddob.Plant(robot), ctrl, tddob.Step([0.1, 0.1]), T=1e-3,
                         duration=0.02, q0=[0.0, 0.0])
    assert res.metadata["robot_source"]["robot"] == str(urdf.resolve())
    assert tddob.simulate(tddob.Plant(tddob.load_robot("two_link")), ctrl,
                          tddob.Step([0.1, 0.1]), T=1e-3, duration=0.01,
                          q0=[0.0, 0.0]).metadata["robot_source"] == {
        "robot": "two_link", "package_dirs": [], "locked_joints": []}
    res.save(tmp_path / "r.npz")
    assert main(["viz", str(tmp_path / "r.npz"), "--out", str(tmp_path / "v.html"),
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["kind"] == "animation"


def test_analyze_takes_the_same_controller_spelling(capsys) -> None:
    outs = []
    for argv in (["--controller", "stddob:K=2,D=10"],
                 ["--controller", "stddob", "--param", "K=2", "--param", "D=10"]):
        assert main(["analyze", "two_link", *argv, "--T", "1e-3", "--json"]) == 0
        outs.append(json.loads(capsys.readouterr().out)["loops"])
    assert outs[0] == outs[1]


def test_compare_takes_a_urdf_path(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    urdf = tmp_path / "arm.urdf"
    shutil.copy(catalog.entry("two_link").path(), urdf)
    assert main(["compare", str(urdf), "--controllers", "pd", "--moves", "quintic",
                 "--duration", "0.5", "--move-time", "0.5", "--check-reference", "ignore",
                 "--no-plots", "--json"]) == 0  # no --out: out/compare/<stem>
    out = json.loads(capsys.readouterr().out)
    assert [r["controller"] for r in out["rows"]] == ["pd"]
    assert out["arms"][0]["out"].replace("\\", "/").endswith("out/compare/arm")
