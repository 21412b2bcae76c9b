"""A child process that runs many fuzz tasks and reports each outcome (see tests/fuzz.py).

    python tests/_fuzz_worker.py TASKS.json RESULTS.jsonl START

A task with an ``out`` folder has its writes traced (an audit hook: open for writing,
rename, mkdir, unlink, ...); a write outside ``out`` (and ``also_out``) is reported as
the task's ``outside``. With TDDOB_FUZZ_MEM_BYTES set, the worker runs under that
address-space cap (RLIMIT_AS), so a runaway read is a MemoryError, not a swapped machine.

For each task from START on it appends ``{"i": i, "start": true}`` and then the outcome
line to RESULTS (unbuffered), so a segfault or a hang is pinned on the task whose start
has no outcome; the parent restarts the worker after it. While a task runs, file
descriptors 1 and 2 point at a scratch file: whatever reaches them (urdfdom's console,
stray prints, warnings) is reported as the task's ``console``.
"""

from __future__ import annotations

import json
import os
import sys
import traceback
import warnings
from typing import Any

import numpy as np


def _urdf(task: dict[str, Any]) -> dict[str, Any]:
    from tddob.errors import URDFError
    from tddob.model.robot import Robot

    try:
        robot = Robot.from_urdf(task["path"])
    except URDFError as e:
        return {"outcome": "refused", "error": type(e).__name__, "message": str(e)}
    M = robot.mass_matrix(robot.neutral())
    ok = bool(np.all(np.isfinite(M)) and np.allclose(M, M.T))
    if ok:
        try:
            np.linalg.cholesky(M)
        except np.linalg.LinAlgError:
            ok = False
    return {"outcome": "loaded", "spd": ok, "nv": robot.nv}


def _cli(task: dict[str, Any]) -> dict[str, Any]:
    import contextlib
    import io

    from tddob.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(task["argv"])
        except SystemExit as e:  # argparse
            rc = e.code if isinstance(e.code, int) else 2
    return {"outcome": "exit", "rc": rc, "stderr": err.getvalue()[-2000:]}


def _api(task: dict[str, Any]) -> dict[str, Any]:
    from tddob.errors import TddobError

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import fuzz  # the case builders live beside this file

    try:
        fuzz.run_api_case(task["case"])
    except TddobError as e:
        return {"outcome": "refused", "error": type(e).__name__, "message": str(e)}
    return {"outcome": "ok"}


def _make(kind: str) -> Any:
    """Scenario dicts JSON cannot hold (see tests/fuzz_inputs.py)."""
    d: dict[Any, Any] = {"robot": "two_link", "duration": 0.02}
    if kind == "selfref":
        d["params"] = d
    elif kind == "intkey":
        d[3] = 1
    elif kind == "tuplekey":
        d["params"] = {(1, 2): 3}
    elif kind == "int400":
        d["seed"] = 10**400
    elif kind == "int5000":
        d["Kp"] = [10**5000, 1]
    elif kind == "deep":
        x: list[Any] = []
        for _ in range(100000):
            x = [x]
        d["Kd"] = x
    elif kind == "set":
        d["Kp"] = {1.0, 2.0}
    elif kind == "bytes":
        d["robot"] = b"two_link"
    return d


def _run_small(scenario: Any) -> Any:
    """Run a loaded scenario, its duration cut to 2000 periods (a hostile but valid file
    may ask for 1e8 steps; the front door is what is under test, not the loop's speed)."""
    T, dur = float(scenario.T), float(scenario.duration)
    if dur / T > 2000:
        scenario = scenario.replace(duration=2000 * T)
    if isinstance(scenario.substeps, int) and scenario.substeps > 8:
        scenario = scenario.replace(substeps=8)
    result = scenario.run()
    repr(result)
    return result.verdict


def _input(task: dict[str, Any]) -> dict[str, Any]:
    from tddob.errors import TddobError
    from tddob.result import Result
    from tddob.scenario import Scenario

    surface = task["surface"]
    try:  # loading: a refusal names the file
        if surface == "result":
            r = Result.load(task["path"])
            repr(r)
            json.dumps(r.metadata)
            return {"outcome": "ok"}
        if surface == "scenario_file":
            scenario = Scenario.load(task["path"])
        else:
            scenario = Scenario.from_dict(task["data"] if "data" in task else
                                          _make(task["make"]))
    except TddobError as e:
        return {"outcome": "refused", "error": type(e).__name__, "message": str(e)}
    try:  # running what loaded: a refusal of its values (a limit, a robot's size)
        _run_small(scenario)
    except TddobError as e:
        return {"outcome": "run refused", "error": type(e).__name__, "message": str(e)}
    return {"outcome": "ok"}


# ---------------------------------------------------------------- write tracing
_ALLOWED: list[str] = []
_OUTSIDE: list[str] = []
_IN_HOOK = [False]
_WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND


def _check_write(path: Any, *, follow: bool = True) -> None:
    """``follow``: the write goes through a symlink at ``path`` (open), else it changes the
    name itself (rename, unlink: a symlink to /dev/zero renamed writes nothing there)."""
    if isinstance(path, int) or path is None:
        return
    try:
        raw = os.fsdecode(path)
        p = os.path.realpath(raw) if follow else os.path.join(
            os.path.realpath(os.path.dirname(raw) or "."), os.path.basename(raw))
    except (TypeError, ValueError):
        return
    if p == os.devnull or "__pycache__" in p or p.startswith("/proc/self/"):
        return
    if not any(p == root or p.startswith(root + os.sep) for root in _ALLOWED):
        _OUTSIDE.append(p)


def _audit(event: str, args: tuple[Any, ...]) -> None:
    """Record every write (open for writing, rename, mkdir, unlink, ...) outside the
    task's folders (``out``, ``also_out``)."""
    if not _ALLOWED or _IN_HOOK[0]:
        return
    _IN_HOOK[0] = True
    try:
        if event == "open":
            path, mode, flags = args
            if (isinstance(mode, str) and any(c in mode for c in "wax+")) or \
                    (isinstance(flags, int) and flags & _WRITE_FLAGS):
                _check_write(path)
        elif event in ("os.rename", "os.replace", "os.link"):
            _check_write(args[0], follow=False)
            _check_write(args[1], follow=False)
        elif event == "os.symlink":
            _check_write(args[1], follow=False)
        elif event in ("os.mkdir", "os.remove", "os.rmdir", "shutil.rmtree", "os.mkfifo"):
            _check_write(args[0], follow=False)
        elif event in ("os.truncate", "os.chmod", "os.utime"):
            _check_write(args[0])
    finally:
        _IN_HOOK[0] = False


def _selftest(task: dict[str, Any]) -> dict[str, Any]:
    """Tasks that test the harness itself: crash, hang or print."""
    if task["action"] == "segv":
        import ctypes

        ctypes.string_at(0)  # reads address 0: SIGSEGV
    elif task["action"] == "hang":
        import time

        time.sleep(3600)
    elif task["action"] == "print":
        os.write(2, b"Error: printed from C\n")
    return {"outcome": "ok"}


KINDS = {"urdf": _urdf, "cli": _cli, "api": _api, "input": _input, "selftest": _selftest}


def _run(task: dict[str, Any]) -> dict[str, Any]:
    _OUTSIDE.clear()
    _ALLOWED[:] = [os.path.realpath(task[k]) for k in ("out", "also_out") if k in task]
    try:
        out = _run_inner(task)
    finally:
        _ALLOWED.clear()
    if _OUTSIDE:
        out["outside"] = sorted(set(_OUTSIDE))[:5]
    return out


def _run_inner(task: dict[str, Any]) -> dict[str, Any]:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)  # a numpy overflow is a finding
            return KINDS[task["kind"]](task)
    except Exception as e:  # noqa: BLE001 - any other exception is the finding
        return {"outcome": "exception", "error": type(e).__name__,
                "message": " ".join(str(e).split())[:300],
                "where": traceback.format_exc().strip().splitlines()[-3:]}


def main() -> None:
    cap = os.environ.get("TDDOB_FUZZ_MEM_BYTES")
    if cap:  # runaway reads and expansions fail here as MemoryError: a finding
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (int(cap), int(cap)))
    tasks = json.loads(open(sys.argv[1]).read())
    if any(t.get("out") for t in tasks):
        import matplotlib.font_manager  # noqa: F401 - its cache is built before tracing

        sys.addaudithook(_audit)
    res = os.open(sys.argv[2], os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    scratch = os.memfd_create("fuzz-console")
    for i in range(int(sys.argv[3]), len(tasks)):
        os.write(res, (json.dumps({"i": i, "start": True}) + "\n").encode())
        os.ftruncate(scratch, 0)
        os.lseek(scratch, 0, os.SEEK_SET)
        sys.stdout.flush()
        sys.stderr.flush()
        saved = os.dup(1), os.dup(2)
        os.dup2(scratch, 1)
        os.dup2(scratch, 2)
        try:
            out = _run(tasks[i])
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
        os.lseek(scratch, 0, os.SEEK_SET)
        out["console"] = os.read(scratch, 4000).decode("utf-8", "replace")
        out["i"] = i
        os.write(res, (json.dumps(out) + "\n").encode())


if __name__ == "__main__":
    main()
