"""Refusals before allocation: step counts, log memory, joint counts, sampling times, complex input.

Each is a one-line ConfigError from the project's error tree, raised before any array of
the requested size exists (the sizes below would need exabytes).
"""

from __future__ import annotations

import numpy as np
import pytest

import tddob
from tddob import _validate as val
from tddob.errors import ConfigError
from tddob.model.urdf_check import MAX_DOF
from tddob.plant import Plant
from tddob.references import Step


def _pd(robot, T=1e-3):
    return tddob.build("pd", nv=robot.nv, Mhat=np.eye(robot.nv), T=T, Kp=100.0, Kd=20.0)


@pytest.mark.parametrize("kw, needle", [
    ({"duration": 1e15}, "step limit"), ({"duration": 1e300}, "step limit"),
    ({"T": 1e-300, "duration": 1.0}, "sampling time"),
    ({"duration": 1e5, "log_every": 1}, "GB"),  # 1e8 steps fit the step limit, not the log
])
def test_simulate_refuses_impossible_runs_before_allocating(two_link, kw, needle) -> None:
    kw = {"T": 1e-3, **kw}
    ctrl = _pd(two_link, T=kw["T"]) if kw["T"] >= val.MIN_T else _pd(two_link)
    with pytest.raises(ConfigError, match=needle) as info:
        tddob.simulate(Plant(two_link), ctrl, Step([0.1, 0.1]), **kw)
    assert "\n" not in str(info.value)


def test_simulate_batch_counts_every_arm_in_the_memory_bound(two_link) -> None:
    ctrl = _pd(two_link)
    with pytest.raises(ConfigError, match="GB"):
        tddob.simulate_batch(Plant(two_link), ctrl, Step([0.1, 0.1]), T=1e-3,
                             duration=2e4, B=64)


def test_step_count_is_floor_duration_over_T() -> None:
    assert val.step_count(1e-3, 1.0, nv=2) == 1000
    assert val.step_count(1e-3, 1.0005, nv=2) == 1000
    with pytest.raises(ConfigError, match="expected >= T"):
        val.step_count(1e-3, 1e-4, nv=2)


@pytest.mark.parametrize("nv", [10**20, MAX_DOF + 1, 0, -3, 2.5, True])
def test_build_refuses_absurd_joint_counts(nv) -> None:
    with pytest.raises(ConfigError, match="nv"):
        tddob.build("pd", nv=nv, Mhat=np.eye(2), T=1e-3, Kp=1.0, Kd=1.0)


def test_the_joint_limits_agree() -> None:
    assert val.MAX_NV == MAX_DOF


@pytest.mark.parametrize("Mhat", [np.eye(2) * (1 + 1j), [[1 + 0j, 0], [0, 1 + 1e-3j]],
                                  np.eye(2).astype(complex)])
def test_complex_mhat_is_refused_not_cast(Mhat) -> None:
    with pytest.raises(ConfigError, match="complex"):
        tddob.build("pd", nv=2, Mhat=Mhat, T=1e-3, Kp=1.0, Kd=1.0)


def test_complex_vectors_are_refused_everywhere_finite_array_is_used() -> None:
    with pytest.raises(ConfigError, match="Kp: expected real numbers"):
        val.joint_vector("Kp", [1.0, 2j], 2)
    with pytest.raises(ConfigError, match="complex"):
        val.finite_array("q0", np.array([0.1, 0.2], dtype=complex))


def test_stddob_analysis_refuses_a_sampling_time_below_the_floor() -> None:
    from tddob.analysis import LoopSpec

    with pytest.raises(ConfigError, match="sampling time"):
        LoopSpec("stddob", np.eye(2), 1e-300, Kp=100.0, Kd=20.0, njoints=2)


# ------------------------------------------------------------------ output files
def test_metrics_files_hold_plain_numbers_and_the_run_outcome(tmp_path) -> None:
    import csv

    from tddob import metrics

    rows = [{"joint": "j1", "overshoot_pct": np.float64(551.95), "rms_error": np.float32(0.5),
             "n": np.int64(3)}]

    class Run:  # what with_run reads of a Result
        success, diverged_at = False, 1.25

    out = metrics.with_run(rows, Run())  # type: ignore[arg-type]
    text = metrics.to_csv(out)
    assert "np." not in text and "551.95" in text
    (r,) = csv.DictReader(text.splitlines())
    assert float(r["overshoot_pct"]) == 551.95 and r["success"] == "False"
    assert float(r["diverged_at"]) == 1.25
    assert "np." not in metrics.to_markdown(out)


def test_cli_metrics_of_a_diverged_run_say_so(tmp_path) -> None:
    import csv
    import subprocess
    import sys

    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "tddob", "simulate", "two_link", "--controller",
                        "stddob", "--param", "K=50", "--T", "0.005", "--duration", "2", "--out",
                        str(out), "--no-plots", "--tau-limit", "none"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode in (0, 1), r.stderr[-500:]
    rows = list(csv.DictReader((out / "metrics.csv").read_text().splitlines()))
    assert rows and all(row["success"] == "False" for row in rows)
    assert all(float(row["diverged_at"]) > 0 for row in rows)
    assert "np.float" not in (out / "metrics.csv").read_text()


def test_file_too_large_names_the_file(tmp_path) -> None:
    import resource
    import subprocess
    import sys

    def small_files() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))

    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "tddob", "simulate", "two_link", "--duration", "1",
                        "--out", str(out), "--no-plots"], capture_output=True, text=True,
                       timeout=300, preexec_fn=small_files)
    assert r.returncode == 2, r.stderr[-500:]
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "File too large" in lines[0] and str(out) in lines[0], lines
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary left
