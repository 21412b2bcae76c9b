"""tddob.sweep: case ids, grids, failing cases as rows, executors, the store, resume, summary.

Every sweep here is tiny (two_link, T = 1 ms, 0.2-1 s, a handful of cases): the machine
is shared.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tddob.errors import ConfigError
from tddob.sweep import (
    Sweep,
    SweepStore,
    canonical_json,
    case_id,
    expand,
    load_sweep,
    normalise_case,
    read_store,
    run_batch,
    run_sweep,
    summarise,
)
from tddob.sweep.store import rows_to_table

ROOT = Path(__file__).resolve().parents[1]

# torque limits off: the diverging cases need an unbounded torque (with the URDF's
# 1000 N m they saturate instead of diverging within 0.3 s)
BASE = {"robot": "two_link", "controller": "stddob", "D": 9.0, "friction": "paper",
        "reference": "paper", "duration": 3.0, "tau_limit": "none"}


def _tiny_sweep(name: str = "tiny", batch_size: int = 2) -> Sweep:
    """6 cases: noisy sensors with two seeds (they settle in 3 s), K = 2 (its torque still
    chatters at 3 s: unsettled, a linear loop ringing), one diverging loop, one invalid
    gain, a PD."""
    cases = [
        {"K": 1.0, "T": 1e-3, "noise": {"position": 1e-4, "velocity": 1e-3}, "seed": 0},
        {"K": 1.0, "T": 1e-3, "noise": {"position": 1e-4, "velocity": 1e-3}, "seed": 1},
        {"K": 2.0, "T": 1e-3},
        {"K": 50.0, "T": 5e-3},  # predicted and simulated unstable (growth ~ +570 1/s)
        {"K": -1.0, "T": 1e-3},  # invalid: an error row
        {"controller": "pd", "T": 1e-3},
    ]
    return Sweep.from_dict({"sweep": {"name": name, "batch_size": batch_size},
                            "base": BASE, "cases": cases})


def _comparable(df: Any) -> Any:
    df = df.drop(columns=["wall_time_s"]).sort_values("case_id").reset_index(drop=True)
    return df[sorted(df.columns)]


# ------------------------------------------------------------------------ case ids
def test_case_id_ignores_key_order_int_float_and_written_defaults() -> None:
    a = {"robot": "two_link", "controller": "stddob", "K": 2, "T": 0.001, "Kp": 80,
         "friction": {"Fv": 3, "Fc": 5}}
    b = {"friction": {"Fc": 5.0, "Fv": 3.0, "smooth_velocity": None}, "Kp": 80.0,
         "T": 1e-3, "params": {"K": 2.0}, "controller": "stddob", "robot": "two_link",
         "Kd": 40.0, "seed": 0.0, "payload": 0}
    assert case_id(a) == case_id(b)
    assert case_id({**a, "friction": "paper"}) == case_id(a)  # eq. (22) shortcut
    assert case_id({**a, "T": -0.0}) == case_id({**a, "T": 0.0})
    # any value that changes the run changes the id
    for change in ({"K": 2.5}, {"T": 0.002}, {"seed": 1}, {"Kp": [80, 81]},
                   {"friction": {"Fc": 5, "Fv": 3.5}}, {"payload": 0.5}):
        assert case_id({**a, **change}) != case_id(a), change
    # the id is the SHA-256 of the canonical text (sorted keys, floats, no spaces)
    import hashlib

    norm = normalise_case(a)
    text = canonical_json(norm)
    assert text == json.dumps(norm, sort_keys=True, separators=(",", ":"))
    assert '"K":2.0' in text and '"seed":0' in text
    assert case_id(a) == hashlib.sha256(text.encode()).hexdigest()[:16]
    assert normalise_case(norm) == norm  # idempotent


def test_normalise_refuses_structure_errors_but_not_bad_values() -> None:
    with pytest.raises(ConfigError, match="dureation: unknown key.*duration"):
        normalise_case({"robot": "two_link", "dureation": 1.0})
    with pytest.raises(ConfigError, match="robot"):
        normalise_case({"controller": "pd"})
    with pytest.raises(ConfigError, match="K: given both"):
        normalise_case({"robot": "two_link", "controller": "stddob", "K": 1,
                        "params": {"K": 2}})
    with pytest.raises(ConfigError, match=r"friction\.Fx: unknown key"):
        normalise_case({"robot": "two_link", "friction": {"Fx": 1}})
    # a bad value is kept: the case will fail as a row with its reason
    assert normalise_case({"robot": "two_link", "T": -1})["T"] == -1.0
    assert normalise_case({"robot": "two_link", "T": math.inf})["T"] == "inf"


def test_grid_is_a_cartesian_product_crossed_with_the_cases() -> None:
    raw = expand({"robot": "two_link"}, {"T": [1e-3, 2e-3], "K": [1, 2, 3]},
                 [{"controller": "stddob"}, {"controller": "pd"}])
    assert len(raw) == 12
    assert [(c["T"], c["K"]) for c in raw[:6]] == [(1e-3, 1), (1e-3, 2), (1e-3, 3),
                                                    (2e-3, 1), (2e-3, 2), (2e-3, 3)]
    sw = Sweep.from_dict({"base": {"robot": "two_link"}, "grid": {"T": [1e-3, 2e-3],
                          "K": [1, 2, 3]}, "cases": [{"controller": "stddob"},
                                                     {"controller": "pd"}]})
    # PD has no K: its three K values are one case per T
    assert len(sw) == 8 and sw.duplicates == 4
    assert sw.axes == ("T", "params.K")
    assert len(set(sw.ids)) == len(sw)
    dotted = expand({"robot": "two_link", "friction": "paper"}, {"friction.Fc": [0, 5]})
    assert [normalise_case(c)["friction"]["Fc"] for c in dotted] == [0.0, 5.0]
    with pytest.raises(ConfigError, match=r"cases\[0\]\.T: also a \[grid\] axis"):
        expand({"robot": "two_link"}, {"T": [1e-3]}, [{"T": 2e-3}])
    with pytest.raises(ConfigError, match="grid.T: expected a non-empty list"):
        expand({"robot": "two_link"}, {"T": 1e-3})
    with pytest.raises(ConfigError, match="grid.Tx: unknown key"):
        expand({"robot": "two_link"}, {"Tx": [1]})


def test_example_file_loads_and_is_the_documented_grid() -> None:
    sw = load_sweep(ROOT / "examples" / "sweep.toml")
    assert sw.name == "paper-arm-T-K" and len(sw) == 72 and sw.axes == ("T", "params.K")
    c = sw.cases[0]
    assert c["friction"] == {"Fc": 5.0, "Fv": 3.0, "smooth_velocity": None}
    assert c["reference"]["q_goal"] == [1.355, 0.7854]


# --------------------------------------------------------------- rows and failures
def test_failing_cases_are_rows_with_their_reason() -> None:
    sw = _tiny_sweep()
    idx = list(range(len(sw)))
    rows = run_batch(list(sw.cases), list(sw.ids), idx, sweep=sw.name)
    by = {r["index"]: r for r in rows}
    assert [r["case_id"] for r in rows] == list(sw.ids)
    assert by[4]["status"] == "error" and not by[4]["success"]
    assert by[4]["message"].startswith("ConfigError: K: expected every entry > 0")
    assert by[3]["status"] == "diverged" and by[3]["diverged_at"] > 0
    assert "diverged at" in by[3]["message"] and by[3]["pred_stable"] is False
    assert by[3]["pred_growth"] > 100  # the analysis says fast: docs/analysis.md, P(-1) < 0
    for i in (0, 1, 2, 5):  # ok: the verdict settles; K = 2 rings on (chattering)
        assert by[i]["status"] == ("unsettled" if i == 2 else "ok"), by[i]["message"]
        assert by[i]["pred_stable"] is True and by[i]["verdict_stable"] is True
        assert math.isfinite(by[i]["rms_error[joint1]"])
    assert by[2]["verdict"] == "chattering" and "CHATTERING" in by[2]["message"]
    # noise seeds matter (a different measurement sequence)
    assert by[0]["rms_error[joint1]"] != by[1]["rms_error[joint1]"]
    assert by[0]["version.tddob"] and by[0]["params.K"] == 1.0
    # a case that is not even a dict for the worker is a row too
    bad = run_batch([{**sw.cases[2], "robot": "no_such_robot"}], ["x"], [0])
    assert bad[0]["status"] == "error" and "no_such_robot" in bad[0]["message"]


def test_batched_rollout_rows_equal_one_by_one_rows() -> None:
    """simulate_batch and simulate agree to rounding (tddob.loop.batched's own contract: 1e-12)."""
    sw = Sweep.from_dict({"base": {**BASE, "T": 1e-3, "noise": {"position": 1e-4}},
                          "grid": {"K": [1.0, 2.0, 60.0], "seed": [0, 1]}})
    args = (list(sw.cases), list(sw.ids), list(range(len(sw))))
    one = run_batch(*args, batched=False)
    many = run_batch(*args, batched=True)
    assert [r["status"] for r in one] == [r["status"] for r in many]
    assert {"ok", "diverged"} <= {r["status"] for r in one} <= {"ok", "unsettled", "diverged"}
    for a, b in zip(one, many, strict=True):
        assert a["diverged_at"] == b["diverged_at"] or (math.isnan(a["diverged_at"])
                                                        and math.isnan(b["diverged_at"]))
        for k, v in a.items():
            if k.startswith(("rms_error[", "effort[", "peak_torque[")):
                assert b[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k


def test_mixed_column_types_are_stored_as_text() -> None:
    t = rows_to_table([{"Kp": 80.0, "a": 1, "n": None}, {"Kp": "[80.0,81.0]", "a": 2.5,
                                                          "n": None}])
    assert t.column("Kp").to_pylist() == ["80.0", "[80.0,81.0]"]
    assert t.column("a").to_pylist() == [1.0, 2.5]
    assert t.column("n").null_count == 2


# ----------------------------------------------------------- executors agree exactly
def _children() -> set[int]:
    """Child processes, except multiprocessing's resource tracker (one per parent process,
    started by the first spawned pool; it exits with the parent)."""
    import psutil

    out = set()
    for p in psutil.Process().children(recursive=True):
        try:
            if "resource_tracker" not in " ".join(p.cmdline()):
                out.add(p.pid)
        except psutil.NoSuchProcess:
            pass
    return out


def test_serial_process_pool_and_dask_give_identical_rows(tmp_path: Path) -> None:
    import distributed

    from tddob.sweep import process_executor

    before = _children()
    sw = _tiny_sweep()
    rep = run_sweep(sw, tmp_path / "serial", progress=False)
    assert (rep.n_ok, rep.n_unsettled, rep.n_diverged, rep.n_error, rep.parts) == (3, 1, 1, 1, 3)
    assert rep.verdicts == {"settling": 3, "chattering": 1, "diverged": 1, "error": 1}
    serial = _comparable(read_store(tmp_path / "serial"))
    with process_executor(2) as pool:
        run_sweep(sw, tmp_path / "pool", executor=pool, progress=False)
    pool_df = _comparable(read_store(tmp_path / "pool"))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        run_sweep(sw, tmp_path / "dask", executor=client.get_executor(pure=False),
                  progress=False)
    dask_df = _comparable(read_store(tmp_path / "dask"))
    import pandas.testing as pdt

    assert len(serial) == len(sw)
    pdt.assert_frame_equal(serial, pool_df)
    pdt.assert_frame_equal(serial, dask_df)
    deadline = time.monotonic() + 10
    while _children() - before and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not (_children() - before), "worker processes left behind"


def test_resume_skips_finished_cases_and_lock_refuses_a_second_writer(tmp_path: Path) -> None:
    sw = _tiny_sweep(batch_size=3)
    store = tmp_path / "s"
    half = Sweep(name=sw.name, cases=sw.cases[:3], batch_size=3)
    r1 = run_sweep(half, store, progress=False)
    assert (r1.n_run, r1.parts) == (3, 1)
    r2 = run_sweep(sw, store, progress=False)
    assert (r2.n_skipped, r2.n_run, r2.parts) == (3, 3, 1) and r2.complete
    r3 = run_sweep(sw, store, progress=False)
    assert (r3.n_skipped, r3.n_run, r3.parts) == (6, 0, 0)
    df = read_store(store, dedupe=False)
    assert sorted(df["case_id"]) == sorted(sw.ids)
    m = SweepStore(store).manifest()
    assert m["rows"] == 6 and len(m["parts"]) == 2
    with SweepStore(store).writer(), pytest.raises(ConfigError, match="lock is held"):
        run_sweep(sw, store, progress=False)


# ----------------------------------------------------------- SIGKILL and restart
_KILL_TOML = """
[sweep]
name = "kill"
batch_size = 1

[base]
robot = "two_link"
controller = "stddob"
D = 9.0
friction = "paper"
reference = "paper"
duration = 1.0

[grid]
K = [1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5]
seed = [0, 1]

[base.noise]
position = 1e-5
"""


def test_sigkill_part_way_then_restart_gives_every_case_once(tmp_path: Path) -> None:
    cfg = tmp_path / "kill.toml"
    cfg.write_text(_KILL_TOML)
    store = tmp_path / "store"
    cmd = [sys.executable, "-m", "tddob", "sweep", str(cfg), "--store", str(store),
           "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if len(SweepStore(store).part_files()) >= 3:
                break
            time.sleep(0.02)
        assert proc.poll() is None, f"finished before it could be killed: {proc.stderr}"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        assert proc.stderr is not None
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    done_at_kill = len(SweepStore(store).part_files())
    assert 3 <= done_at_kill < 16
    # what a kill during a write leaves: a hidden temporary (removed on the next open)
    (store / "parts" / ".part-000099-dead.parquet.x1.parquet").write_bytes(b"PAR1 partial")
    out = subprocess.run([*cmd, "--json"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)
    assert rep["n_skipped"] == done_at_kill and rep["n_run"] == 16 - done_at_kill
    df = read_store(store, dedupe=False)
    ids = load_sweep(cfg).ids
    assert len(df) == 16 and sorted(df["case_id"]) == sorted(ids)  # each exactly once
    assert set(df["status"]) <= {"ok", "unsettled"}
    assert not [p for p in (store / "parts").iterdir() if p.name.startswith(".")]
    m = SweepStore(store).manifest()
    assert m["rows"] == 16 and len(m["parts"]) == 16


# ------------------------------------------------------------------------ summary
def test_summary_counts_agreement_from_the_rows(tmp_path: Path) -> None:
    sw = _tiny_sweep()
    run_sweep(sw, tmp_path / "s", progress=False)
    s = summarise(tmp_path / "s", out=tmp_path / "sum")
    df = read_store(tmp_path / "s")
    sim = df[df["status"] != "error"]
    # by hand: every simulated row has a prediction here; agreement = the prediction
    # against the verdict's evidence of a stable loop (verdict_stable)
    agree = sum(bool(p) == bool(st) for p, st in zip(sim["pred_stable"], sim["verdict_stable"],
                                                      strict=True))
    assert s.agreement["n"] == len(sim) == 5
    assert s.agreement["rate"] == pytest.approx(agree / 5) == 1.0
    assert s.agreement["confusion"]["pred_unstable_sim_diverged"] == 1
    assert s.status == {"ok": 3, "unsettled": 1, "diverged": 1, "error": 1}
    assert s.agreement["by_verdict"]["chattering"] == {"n": 1, "pred_stable": 1, "agree": 1.0}
    assert s.x is not None and sum(r["n"] for r in s.table) == 6
    # the verdict of each run is a column, and the cell table counts the growing ones
    assert set(df["verdict"]) <= {"settling", "growing", "oscillating", "saturated",
                                  "chattering", "diverged", "undetermined", "error"}
    assert (df["verdict"] == "diverged").sum() == 1 and (df["verdict"] == "error").sum() == 1
    for kind in ("growing", "chattering", "settling", "diverged"):  # every kind counted
        assert sum(r[kind] for r in s.table) == (df["verdict"] == kind).sum()
        assert kind in s.to_markdown().splitlines()[0]
    for f in ("summary.md", "summary.csv", "summary.json", "stability_regions.png"):
        assert (tmp_path / "sum" / f).stat().st_size > 0
    assert json.loads((tmp_path / "sum" / "summary.json").read_text())["n_rows"] == 6


def test_cli_dry_run_summary_and_one_line_errors(tmp_path: Path) -> None:
    from tddob.cli import main

    cfg = tmp_path / "s.toml"
    cfg.write_text('[base]\nrobot = "two_link"\nduration = 0.2\n[grid]\nT = [0.001, 0.002]\n')
    assert main(["sweep", str(cfg), "--dry-run", "--json"]) == 0
    assert main(["sweep", str(cfg), "--store", str(tmp_path / "st"), "--no-progress",
                 "--batch-size", "1"]) == 0
    assert len(SweepStore(tmp_path / "st").part_files()) == 2
    assert main(["sweep", "--summary", str(tmp_path / "st"), "--json"]) == 0
    assert (tmp_path / "st" / "summary" / "stability_regions.png").is_file()
    bad = tmp_path / "bad.toml"
    bad.write_text('[base]\nrobot = "two_link"\ndureation = 1\n')
    r = subprocess.run([sys.executable, "-m", "tddob", "sweep", str(bad), "--store",
                        str(tmp_path / "x")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "dureation" in r.stderr
    assert main(["sweep", str(cfg)]) == 2  # no --store


# ------------------------------------------------------------------------ notebook
def test_notebook_04_sweep_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import nbformat
    from nbclient import NotebookClient

    path = ROOT / "notebooks" / "04_sweep.ipynb"
    nb = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), \
        "commit the notebook without outputs"
    cwd, tmp = tmp_path / "cwd", tmp_path / "tmp"
    cwd.mkdir()
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))  # the kernel inherits it: mkdtemp lands here
    NotebookClient(nb, timeout=120, kernel_name="python3",
                   resources={"metadata": {"path": str(cwd)}}).execute()
    assert len(list(tmp.glob("tddob-sweep-*/store/manifest.json"))) == 1
    assert not any(cwd.iterdir()), "the notebook must not write into its working folder"
    text = "".join(o.get("text", "") for c in nb.cells for o in c.get("outputs", []))
    assert "agreement" in text
    assert "IProgress" not in text and "ipywidgets" not in text  # tqdm.auto's warning
    assert np.isfinite(float(text.split("decisive agreement: ")[1].split()[0]))


def test_dry_run_table_spells_each_controller_as_every_surface_does() -> None:
    sw = Sweep.from_dict({"base": {"robot": "two_link"},
                          "grid": {"controller": ["pd", "stddob"], "K": [1.0, 2.0]}})
    labels = [r["label"] for r in sw.table()]
    assert labels == ["pd", "stddob:K=1", "stddob:K=2"]  # PD has no K: run once; K varies
    assert [r["case_id"] for r in sw.table()] == list(sw.ids)


# ------------------------------------------------------------ vectorised summary
def _random_rows(n: int, seed: int) -> Any:
    import math as _m
    import random

    import pandas as pd

    rng = random.Random(seed)
    rows = []
    for i in range(n):
        st = rng.choice(["ok", "ok", "unsettled", "diverged", "error"])
        rows.append({"case_id": f"{i:016x}", "status": st, "T": rng.choice([1e-3, 2e-3, 5e-3]),
                     "params.K": rng.choice([0.0, 1.0, 2.0, _m.nan]),
                     "controller": rng.choice(["pd", "stddob"]), "seed": rng.choice([0, 1]),
                     "duration": rng.choice([0.05, 3.0]),
                     "pred_stable": rng.choice([True, False, None]),
                     "pred_growth": rng.choice([0.1, 50.0, _m.nan]),
                     "verdict": rng.choice(["settling", "growing", "chattering", "undetermined",
                                            "saturated", "error"]),
                     "verdict_stable": rng.choice([True, False, None]),
                     "rms_error[j1]": rng.choice([0.1, 0.2, _m.nan]) if st == "ok" else _m.nan})
    return pd.DataFrame(rows)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_vectorised_summary_equals_the_row_by_row_oracle(seed: int) -> None:
    import summary_oracle as oracle
    from tddob.sweep import summary as S

    df = _random_rows(400, seed)
    cols = ["T", "params.K", "controller", "seed", "duration"]
    assert S._varying(df, cols) == oracle._varying(df, cols)
    assert S._independent(df, cols) == oracle._independent(df, cols)
    assert S._agreement(df) == oracle._agreement(df)
    for keys in (["controller", "T", "params.K"], ["T"], []):
        fast, slow = S._cell_rows(df, keys), oracle._cell_rows(df, keys)
        assert len(fast) == len(slow)
        for a, b in zip(fast, slow, strict=True):
            assert a.keys() == b.keys()
            for k in a:
                same = a[k] == b[k] or (S._isnan(a[k]) and S._isnan(b[k])) or (
                    isinstance(a[k], float) and math.isclose(a[k], b[k], rel_tol=1e-12))
                assert same, (keys, k, a[k], b[k])
