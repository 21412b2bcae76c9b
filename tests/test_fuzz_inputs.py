"""Fuzzing every door but the URDF one (issue 24), in child processes (tests/fuzz.py's
worker, restarted after a crash or a hang) under a 4 GiB address-space cap, every write
traced: a seeded corpus of damaged result files, scenario files and dicts, sweep files,
damaged stores and hostile CLI options (tests/fuzz_inputs.py). What must hold:

- an API surface returns (a Result loads, a scenario runs) or raises a TddobError whose
  message is one line naming the file; never another exception, a RuntimeWarning, a
  MemoryError under the cap, or console output;
- a CLI call exits 0, 1 or 2 without a traceback; exit 2 prints exactly one line;
- nothing crashes or hangs, and nothing is written outside the task's output folder.
"""

from __future__ import annotations

import collections
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import fuzz  # noqa: E402
import fuzz_inputs  # noqa: E402

pytestmark = pytest.mark.timeout(900)
MEM_CAP = 4 * 1024**3


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> tuple[Path, Path]:
    """A valid saved Result and a valid two-part store, the seeds of the mutations."""
    from tddob.scenario import Scenario
    from tddob.sweep import Sweep, run_sweep

    d = tmp_path_factory.mktemp("good")
    result = Scenario.from_dict(fuzz_inputs.SCENARIO).run().save(d / "good.npz")
    import tomllib

    run_sweep(Sweep.from_dict(tomllib.loads(fuzz_inputs.SWEEP)), d / "store", progress=False)
    return result, d / "store"


def _finding(task: dict, r: dict) -> str | None:
    if r["outcome"] in ("crash", "hang", "exception"):
        return f"{r['outcome']}: {r.get('error')} {r.get('message', r.get('stderr', ''))[:200]}"
    if r.get("outside"):
        return f"wrote outside its folder: {r['outside']}"
    if task["kind"] == "cli":
        err = r["stderr"]
        lines = [ln for ln in err.splitlines() if ln.strip()]
        if r["rc"] not in (0, 1, 2) or "Traceback" in err or (
                r["rc"] == 2 and (len(lines) != 1 or not lines[0].startswith("tddob: "))):
            return f"exit {r['rc']}: {err[-300:]!r}"
        return None
    if r.get("console"):
        return f"printed {r['console'][:200]!r}"
    if r["outcome"] in ("refused", "run refused") and "\n" in r["message"]:
        return f"refusal not one line: {r['message'][:200]!r}"
    if r["outcome"] == "refused":
        if "\n" in r["message"]:
            return f"refusal not one line: {r['message'][:200]!r}"
        if "path" in task and Path(task["path"]).name not in r["message"]:
            return f"refusal does not name the file: {r['message'][:200]!r}"
    return None


def test_hostile_inputs_are_one_line_refusals(tmp_path, good) -> None:
    result, store = good
    tasks = fuzz_inputs.corpus(24, tmp_path / "corpus", n_result=90, n_scenario=80,
                               n_dict=120, n_sweep=24, n_store=24, n_option=48,
                               good_result=result, good_store=store)
    res = fuzz.run_tasks(tasks, tmp_path / "run", task_timeout=60.0, mem_bytes=MEM_CAP)
    bad = [(t.get("surface"), t.get("path") or t.get("argv") or t.get("make"), why)
           for t, r in zip(tasks, res, strict=True) if (why := _finding(t, r))]
    counts: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for t, r in zip(tasks, res, strict=True):
        counts[t["surface"]][r["outcome"] if r["outcome"] != "exit" else f"exit {r['rc']}"] += 1
    print(f"\ninput fuzz: {len(tasks)} tasks, {len(counts)} kinds: "
          + "; ".join(f"{k} {dict(v)}" for k, v in sorted(counts.items())))
    assert set(counts) == set(fuzz_inputs.KINDS)
    for kind in ("result", "scenario_file", "scenario_dict"):  # both sides exercised
        assert counts[kind]["refused"] >= 10 and counts[kind]["ok"] + counts[kind]["loaded"] \
            + counts[kind]["exit 0"] >= 1, (kind, counts[kind])
    assert not bad, bad[:5]
