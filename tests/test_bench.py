"""The benchmark harness runs (--quick) and reports the table's shape; no speed asserted.

What is measured is fixed by issues 13 and 21 (the whole simulate() call, Panda, every built-in
controller with exact sensors and with an encoder + noise, batched B = 64): the test
checks that every one of those rows and its target is in the report, not the numbers.
"""

from __future__ import annotations

import json

import pytest

from tddob.benchmark import (
    ACCEL_LIMIT,
    BATCH_LIMIT,
    HEADLINE_CONTROLLERS,
    HEADLINE_LIMIT,
    SENSORS,
    SUBSTEP_LIMIT,
    SUBSTEPS,
    TARGETS,
    THREADS_SPEEDUP,
    chain_urdf,
    format_table,
)
from tddob.cli import main
from tddob.model.robot import Robot


def test_chain_urdf_builds_the_requested_dof():
    for n in (2, 5):
        assert Robot.from_urdf(chain_urdf(n)).nv == n


def test_headline_controllers_are_registry_names_with_their_parameters():
    from tddob.controllers import CONTROLLERS

    for label, (name, params) in HEADLINE_CONTROLLERS.items():
        assert label.split(":")[0] == name
        assert set(params) <= set(CONTROLLERS[name].params)
    assert {n for n, _ in HEADLINE_CONTROLLERS.values()} == {"pd", "tddob", "stddob", "dob"}
    assert {p.get("accel") for n, p in HEADLINE_CONTROLLERS.values() if n == "tddob"} == {
        "sensor", "estimated"}


@pytest.mark.timeout(300)
def test_quick_benchmark_reports_every_row_and_target(tmp_path, capsys):
    assert main(["bench", "--quick", "--json", "--out", str(tmp_path)]) == 0
    printed = json.loads(capsys.readouterr().out)
    saved = json.loads((tmp_path / "bench.json").read_text())
    assert (tmp_path / "bench.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    cells = {(c, s) for c in HEADLINE_CONTROLLERS for s in SENSORS}
    for report in (printed, saved):
        assert report["quick"] is True
        head, batch = report["headline"], report["batched"]
        assert head["robot"] == "panda" and head["aba_us"] > 0
        substeps = ("pd", f"exact, {SUBSTEPS} sub-steps")
        assert {(r["controller"], r["sensors"]) for r in head["rows"]} == cells | {substeps}
        assert {(r["controller"], r["sensors"]) for r in batch["rows"]} == cells
        for r in head["rows"] + batch["rows"]:
            assert {"wall_s", "steps", "ratio", "cpu_ratio", "limit", "met", "stable",
                    "loop"} <= set(r)
            assert r["met"] == (r["ratio"] <= r["limit"])
        # issue 21's targets: 1.3x, the accelerometer 1.8x, 10 sub-steps 1.15x ten ABA
        limits = {(r["controller"], r["sensors"]): r["limit"] for r in head["rows"]}
        assert limits.pop(substeps) == SUBSTEP_LIMIT
        assert {lim for (c, _), lim in limits.items() if c == "tddob:accel=sensor"} == {
            ACCEL_LIMIT}
        assert {lim for (c, _), lim in limits.items() if c != "tddob:accel=sensor"} == {
            HEADLINE_LIMIT}
        assert {r["limit"] for r in batch["rows"]} == {BATCH_LIMIT}
        tr = batch["threads"]
        assert tr["met"] == (tr["speedup"] >= THREADS_SPEEDUP)
        keys = set(report["targets"])
        assert f"batch_B{batch['B']}_threads" in keys
        assert {f"simulate[{c}|{s}]" for c, s in cells} <= keys
        assert {f"batch_B{batch['B']}[{c}|{s}]" for c, s in cells} <= keys
        assert {k for k, _, _ in TARGETS} <= keys
        for t in report["targets"].values():
            assert {"description", "value", "limit", "met"} <= set(t)
        ctx = report["context"]
        assert {"two_link", "panda", "chain2", "chain4", "chain8"} <= set(ctx["robots"])
        assert {"pinocchio_s", "tddob_s", "ratio"} <= set(ctx["import"])
    text = format_table(saved)
    assert "targets:" in text and "batched, B = " in text
    assert all(c in text for c in HEADLINE_CONTROLLERS)
    # --no-context: the table without the per-call figures
    runs_only = dict(saved, context=None, targets={
        k: v for k, v in saved["targets"].items() if k.startswith(("simulate[", "batch_B"))})
    assert "context:" not in format_table(runs_only)
    assert set(saved["install"]) >= {"kernel", "kernel_build_s", "install_s"}
    assert saved["install"]["kernel"] in text


def test_install_times_read_the_build_and_run_py_records(tmp_path, monkeypatch):
    """The bench prints the kernel's build time (written by its CMake build) and the
    install time run.py recorded in the venv; a venv without the record says so."""
    import sys

    from tddob._kernel import load
    from tddob.benchmark import _kernel_line, install_times

    monkeypatch.setattr(sys, "prefix", str(tmp_path))
    none = install_times()
    assert none["install_s"] is None and "not installed by run.py" in _kernel_line(none)
    (tmp_path / ".tddob-install.json").write_text(json.dumps(
        {"seconds": 123.4, "extras": "dev", "finished_utc": "2026-12-18 10:00:00",
         "venv_created": True}))
    got = install_times()
    assert got["install_s"] == 123.4 and got["venv_created"] is True
    line = _kernel_line(got)
    assert "install into a fresh venv took 123 s" in line
    if load()[0] is not None:
        assert got["kernel_build_s"] is None or got["kernel_build_s"] > 0
    (tmp_path / ".tddob-install.json").write_text("{not json")
    assert install_times()["install_s"] is None


def test_long_run_child_prints_one_json_line():
    """The full benchmark's long run spawns ``python -m tddob.benchmark --long-run S`` and
    reads its last line as JSON (it had no __main__ and printed nothing)."""
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "tddob.benchmark", "--long-run", "0.01"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    row = json.loads(p.stdout.strip().splitlines()[-1])
    assert row["success"] and row["rows"] >= 1 and row["max_rss_mb"] > 0
    bad = subprocess.run([sys.executable, "-m", "tddob.benchmark", "--nonsense"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
