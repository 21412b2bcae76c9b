"""Stores that heal and sweeps that leave no orphans.

A damaged part (truncated, zeroed, garbage, a row count the manifest disagrees with) is
found on resume and on ``--summary`` whatever the manifest says, set aside as
``*.damaged`` and its cases run again. SIGKILLing ``tddob sweep --workers 2`` leaves no
worker alive. Sweeps here are tiny (two_link, 0.2 s, 4 cases).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tddob.sweep import Sweep, SweepStore, read_store, run_sweep
from tddob.sweep.store import StoreWarning

CFG = '[base]\nrobot = "two_link"\nduration = 0.2\n[grid]\nT = [0.001, 0.002, 0.003, 0.004]\n'


def _sweep() -> Sweep:
    return Sweep.from_dict({"sweep": {"name": "heal", "batch_size": 1},
                            "base": {"robot": "two_link", "duration": 0.2},
                            "grid": {"T": [0.001, 0.002, 0.003, 0.004]}})


def _damage(p: Path, how: str) -> None:
    data = p.read_bytes()
    if how == "truncated":
        p.write_bytes(data[: len(data) // 2])
    elif how == "zeroed":
        p.write_bytes(bytes(len(data)))
    elif how == "garbage":
        p.write_bytes(os.urandom(len(data)))
    elif how == "flipped":  # one byte inside: may still parse, the checksum catches it
        i = len(data) // 2
        p.write_bytes(data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1:])
    elif how == "empty":
        p.write_bytes(b"")
    else:  # another, valid part's bytes under this name: the row count/checksum differ
        raise AssertionError(how)


@pytest.mark.parametrize("how", ["truncated", "zeroed", "garbage", "flipped", "empty"])
def test_a_damaged_listed_part_is_set_aside_and_its_case_reruns(tmp_path: Path,
                                                                 how: str) -> None:
    sw = _sweep()
    store = tmp_path / "s"
    assert run_sweep(sw, store, progress=False).n_run == 4
    st = SweepStore(store)
    victim = st.part_files()[1]
    assert victim.name in {e["file"] for e in st.manifest()["parts"]}  # the manifest lists it
    _damage(victim, how)
    # --summary's read: no traceback, the damaged part set aside with a warning
    with pytest.warns(StoreWarning, match="damaged"):
        df = read_store(store)
    assert len(df) == 3 and victim.with_name(victim.name + ".damaged").exists()
    rep = run_sweep(sw, store, progress=False)  # resume: only the lost case runs
    assert (rep.n_skipped, rep.n_run) == (3, 1)
    df = read_store(store)
    assert sorted(df["case_id"]) == sorted(sw.ids)
    assert {e["file"] for e in SweepStore(store).manifest()["parts"]} == \
        {p.name for p in SweepStore(store).part_files()}


def test_a_damaged_part_found_on_resume_before_any_read(tmp_path: Path) -> None:
    sw = _sweep()
    store = tmp_path / "s"
    run_sweep(sw, store, progress=False)
    _damage(SweepStore(store).part_files()[0], "zeroed")
    with pytest.warns(StoreWarning, match="damaged"):
        rep = run_sweep(sw, store, progress=False)
    assert (rep.n_skipped, rep.n_run) == (3, 1) and rep.complete


def test_a_part_with_rows_other_than_listed_is_set_aside(tmp_path: Path) -> None:
    sw = _sweep()
    store = tmp_path / "s"
    run_sweep(sw, store, progress=False)
    st = SweepStore(store)
    a, b = st.part_files()[:2]
    b.write_bytes(a.read_bytes())  # a sound Parquet file, but not the one the manifest lists
    with pytest.warns(StoreWarning, match="SHA-256"):
        df = read_store(store)
    assert len(df) == 3


def test_cli_summary_of_a_damaged_store_exits_0_with_the_rest(tmp_path: Path) -> None:
    cfg = tmp_path / "s.toml"
    cfg.write_text(CFG)
    store = tmp_path / "st"
    env = {**os.environ, "PYTHONWARNINGS": "default"}
    r = subprocess.run([sys.executable, "-m", "tddob", "sweep", str(cfg), "--store", str(store),
                        "--no-progress", "--batch-size", "1"], capture_output=True, text=True,
                       timeout=120, env=env)
    assert r.returncode == 0, r.stderr[-400:]
    _damage(SweepStore(store).part_files()[0], "garbage")
    r = subprocess.run([sys.executable, "-m", "tddob", "sweep", "--summary", str(store),
                        "--json"], capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr[-400:]
    assert "Traceback" not in r.stderr and "damaged" in r.stderr


# ------------------------------------------------------------------------ orphans
def _children_of(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (from /proc)."""
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            kids.setdefault(ppid, []).append(int(d))
    out, todo = set(), [pid]
    while todo:
        for c in kids.get(todo.pop(), []):
            out.add(c)
            todo.append(c)
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("how", [["--workers", "2"], ["--dask-local", "2"]])
def test_sigkill_of_a_sweep_with_workers_leaves_no_survivor(tmp_path: Path,
                                                            how: list[str]) -> None:
    if how[0] == "--dask-local":
        pytest.importorskip("distributed")
    cfg = tmp_path / "s.toml"
    cfg.write_text('[base]\nrobot = "two_link"\nduration = 2.0\n[grid]\n'
                   'T = [0.001, 0.0011, 0.0012, 0.0013, 0.0014, 0.0015, 0.0016, 0.0017]\n')
    proc = subprocess.Popen([sys.executable, "-m", "tddob", "sweep", str(cfg), "--store",
                             str(tmp_path / "st"), *how, "--no-progress",
                             "--batch-size", "1"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    seen: set[int] = set()
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and len(seen) < 2:  # wait for the pool to start
            seen |= _children_of(proc.pid)
            if proc.poll() is not None:
                break
            time.sleep(0.2)
        assert len(seen) >= 2, f"the pool did not start (children: {seen})"
        time.sleep(1.0)
        seen |= _children_of(proc.pid)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and any(_alive(p) for p in seen):
            time.sleep(0.2)
        survivors = [p for p in seen if _alive(p)]
        assert not survivors, f"orphans survived their parent: {survivors}"
    finally:
        for p in seen | {proc.pid}:
            if _alive(p):
                os.kill(p, signal.SIGKILL)
        proc.wait(timeout=10)
