"""A child process that runs many fuzz tasks and reports each outcome (see tests/fuzz.py).

    python tests/_fuzz_worker.py TASKS.json RESULTS.jsonl START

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


KINDS = {"urdf": _urdf, "cli": _cli, "api": _api, "selftest": _selftest}


def _run(task: dict[str, Any]) -> dict[str, Any]:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)  # a numpy overflow is a finding
            return KINDS[task["kind"]](task)
    except Exception as e:  # noqa: BLE001 - any other exception is the finding
        return {"outcome": "exception", "error": type(e).__name__,
                "message": " ".join(str(e).split())[:300],
                "where": traceback.format_exc().strip().splitlines()[-3:]}


def main() -> None:
    tasks = json.loads(open(sys.argv[1]).read())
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
