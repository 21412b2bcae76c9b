"""`tddob robots` and `tddob inspect`: output, JSON keys, errors without tracebacks."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from tddob.cli import main


def test_robots_json_lists_the_required_arms(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robots", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    names = {r["name"]: r for r in rows}
    for required in ("two_link", "panda", "ur3", "ur5", "ur10", "kinova", "z1",
                     "double_pendulum"):
        assert required in names
    assert names["panda"]["nv"] == 7


def test_inspect_two_link_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", "two_link", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert {"name", "nq", "nv", "joints", "position_lower", "position_upper", "velocity_limit",
            "effort_limit", "extractors"} <= set(info)
    cp = info["extractors"]["constant_part"]
    np.testing.assert_allclose(cp["Mhat"], [[2.4, 0.8], [0.8, 0.8]], atol=1e-9)
    assert cp["tde"]["satisfied"] is False
    assert 0 < cp["tde_safe_alpha_both"] < 1


def test_inspect_a_urdf_path(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    from tddob.model import catalog

    path = catalog.entry("two_link").path()
    assert main(["inspect", str(path)]) == 0
    assert "nv = 2" in capsys.readouterr().out


@pytest.mark.parametrize("args, needle", [
    (["inspect", "pandaa"], "unknown name 'pandaa'"),
    (["inspect", "missing/arm.urdf"], "no such URDF file"),
])
def test_cli_errors_are_one_line_exit_2(args: list[str], needle: str) -> None:
    out = subprocess.run([sys.executable, "-m", "tddob", *args], capture_output=True, text=True)
    assert out.returncode == 2
    assert needle in out.stderr
    assert "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def _subparser(name: str):
    import argparse

    from tddob.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


def test_every_simulate_flag_has_help_text() -> None:
    p = _subparser("simulate")
    bare = [a.option_strings[0] for a in p._actions
            if a.option_strings and not (a.help or "").strip()]
    assert not bare, bare


def test_simulate_and_analyze_say_mhat_scale_and_the_message_names_no_python_argument(
        tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    a = _subparser("analyze").parse_args(["two_link", "--alpha", "0.5"])
    b = _subparser("analyze").parse_args(["two_link", "--mhat-scale", "0.5"])
    assert a.mhat_scale == b.mhat_scale == "0.5"  # --alpha: the old name of the same flag
    # ur5's M(q)^-1 M̂ spans [0.39, 7.6]: no alpha meets both sides with margin 0.1
    for argv in (["simulate", "ur5", "--mhat-scale", "tde_safe", "--duration", "0.01",
                  "--out", str(tmp_path / "s"), "--no-plots"],
                 ["analyze", "ur5", "--controller", "tddob", "--mhat-scale", "tde_safe"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("tddob: error: --mhat-scale: tde_safe: no scale alpha"), err
        assert "tde_safe_upper bounds only the upper side" in err and "side=" not in err, err
    assert main(["analyze", "ur5", "--controller", "tddob", "--mhat-scale", "tde_safe_upper",
                 "--json"]) == 0
    capsys.readouterr()


def test_an_absurd_mhat_scale_is_named_by_its_flag(tmp_path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["simulate", "two_link", "--mhat-scale", "1e300", "--duration", "0.01",
                  "--out", str(tmp_path / "s"), "--no-plots"],
                 ["analyze", "two_link", "--controller", "tddob", "--mhat-scale", "1e300"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("tddob: error: --mhat-scale (alpha M̂): expected entries below "
                              "1e100"), err
