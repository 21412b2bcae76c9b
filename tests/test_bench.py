"""The benchmark harness runs (--quick) and reports the expected keys; no speed asserted."""

from __future__ import annotations

import json

import pytest

from tddob.cli import main
from tddob.cli.bench import TARGETS, chain_urdf, format_table
from tddob.robot import Robot


def test_chain_urdf_builds_the_requested_dof():
    for n in (2, 5):
        assert Robot.from_urdf(chain_urdf(n)).nv == n


@pytest.mark.timeout(300)
def test_quick_benchmark_writes_json_and_png(tmp_path, capsys):
    assert main(["bench", "--quick", "--json", "--out", str(tmp_path)]) == 0
    printed = json.loads(capsys.readouterr().out)
    saved = json.loads((tmp_path / "bench.json").read_text())
    assert (tmp_path / "bench.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for report in (printed, saved):
        assert report["quick"] is True
        assert {"two_link", "panda", "chain2", "chain4", "chain8"} <= set(report["robots"])
        row = report["robots"]["panda"]
        for key in ("aba_us", "crba_us", "rnea_us", "simulate_us", "controller_us",
                    "controller_step_us", "ratio"):
            assert key in row
        assert {"pd", "stddob", "tddob", "dob", "ct", "stddob_exact"} <= set(
            row["controller_us"])
        assert {"crba", "rnea", "simulate", "ctrl_stddob", "step_stddob"} <= set(row["ratio"])
        assert {"1", "16"} <= set(report["batch_panda"])
        assert {"pinocchio_s", "tddob_s", "ratio"} <= set(report["import"])
        assert [k for k, _, _ in TARGETS] == list(report["targets"])
        for t in report["targets"].values():
            assert {"description", "value", "limit", "met"} <= set(t)
    text = format_table(saved)
    assert "targets:" in text and "MET" in text
