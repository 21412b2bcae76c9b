"""The fuzz harness: seeded URDF mutations and parameter sets, run in child processes.

:func:`run_tasks` hands a list of tasks to ``tests/_fuzz_worker.py`` (one child process
for many tasks: cheap) and restarts it after a crash or a hang, so a segfault is one
failed task, never a dead suite. :func:`api_cases` and :func:`cli_cases` make the
parameter sets; :func:`run_api_case` is what the worker calls for an API case.
"""

from __future__ import annotations

import json
import math
import os
import random
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

WORKER = Path(__file__).resolve().parent / "_fuzz_worker.py"


def run_tasks(tasks: list[dict[str, Any]], tmp: Path, *, task_timeout: float = 60.0,
              mem_bytes: int | None = None) -> list[dict[str, Any]]:
    """Every task's outcome (``outcome`` = crash / hang for one the worker died on).

    Args:
        mem_bytes: the worker's address-space cap (None: none).
    """
    tmp.mkdir(parents=True, exist_ok=True)
    tfile, rfile = tmp / "tasks.json", tmp / "results.jsonl"
    tfile.write_text(json.dumps(tasks))
    rfile.write_text("")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(Path(__file__).resolve().parents[1] / "src"), os.environ.get("PYTHONPATH", "")])}
    if mem_bytes is not None:
        env["TDDOB_FUZZ_MEM_BYTES"] = str(int(mem_bytes))
    results: dict[int, dict[str, Any]] = {}
    start = 0
    while start < len(tasks):
        errfile = tmp / "worker.err"
        with open(errfile, "wb") as ef:
            proc = subprocess.Popen([sys.executable, str(WORKER), str(tfile), str(rfile),
                                     str(start)], stdout=subprocess.DEVNULL, stderr=ef, env=env)
            hung, size, last = False, -1, time.monotonic()
            while proc.poll() is None:  # a task that writes nothing for task_timeout hangs
                time.sleep(0.1)
                now_size = rfile.stat().st_size
                if now_size != size:
                    size, last = now_size, time.monotonic()
                elif time.monotonic() - last > task_timeout:
                    proc.kill()
                    proc.wait()
                    hung = True
        err = errfile.read_bytes()
        started = None
        for line in rfile.read_text().splitlines():
            rec = json.loads(line)
            if rec.get("start"):
                started = rec["i"]
            else:
                results[rec["i"]] = rec
                started = None
        if started is not None:  # the worker died (or hung) on this task
            results[started] = {"i": started, "outcome": "hang" if hung else "crash",
                                "rc": proc.returncode, "stderr": err.decode()[-500:]}
            start = started + 1
        elif proc.returncode != 0 and len(results) < len(tasks):
            raise RuntimeError(f"fuzz worker failed outside a task: {err.decode()[-800:]}")
        else:
            start = len(tasks)
    return [results[i] for i in range(len(tasks))]


# ----------------------------------------------------------------- parameter values
def _tag(x: Any) -> Any:
    """JSON form of a value (complex numbers tagged)."""
    if isinstance(x, complex):
        return {"__complex__": [x.real, x.imag]}
    if isinstance(x, list):
        return [_tag(v) for v in x]
    if isinstance(x, dict):
        return {k: _tag(v) for k, v in x.items()}
    return x


def _untag(x: Any) -> Any:
    if isinstance(x, dict) and "__complex__" in x:
        return complex(*x["__complex__"])
    if isinstance(x, list):
        return [_untag(v) for v in x]
    if isinstance(x, dict):
        return {k: _untag(v) for k, v in x.items()}
    return x


HOSTILE = [math.nan, math.inf, -math.inf, -1.0, 0.0, 1e-300, 1e300, 1e15, 10**20, -(10**20),
           "abc", "", None, True, False, [], [1.0, 2.0, 3.0], [[1.0]], 1 + 2j, [1.0, 2j]]
T_POOL = [1e-3, 2e-3, 5e-3, 1e-3, 1e-300, 0.0, -1e-3, math.nan, math.inf, 1e-9, 10.0, "1ms",
          None, True, 1e-3 + 0j, 1e-3 + 1e-4j, 0.02]
DURATION_POOL = [0.01, 0.02, 0.05, 0.02, 0.0, -1.0, math.nan, math.inf, 1e15, 1e300, "1",
                 None, 1e-6, 2j]
GAIN_POOL = [80.0, 40.0, [80.0, 80.0], [40.0, 41.0], 0.0, -5.0, math.nan, math.inf, 1e308,
             [1.0], [1.0, 2.0, 3.0], "x", None, 3 + 1j, [80.0, 1j], 1e-300]
MHAT_POOL = ["eye", "eye", "eq24", [[1.0, 0.0], [0.0, 1.0]], [[1.0, 2.0], [3.0, 4.0]],
             [[-1.0, 0.0], [0.0, 1.0]], [[math.nan, 0.0], [0.0, 1.0]], [[1.0, 0.0]],
             [[1 + 1j, 0.0], [0.0, 1.0]], [[1e308, 0.0], [0.0, 1e308]], None, "abc", 5.0,
             [[[1.0, 0.0], [0.0, 1.0]]]]
CONTROLLERS = ["pd", "tddob", "stddob", "ct", "stddob_exact", "ohnishi", "nope", "", None, 3]
NV_POOL = [2, 2, 2, 1, 0, -1, 10**20, 2.5, True, "2", 201, None]


def api_cases(seed: int, n: int) -> list[dict[str, Any]]:
    """``n`` seeded API parameter sets over build, simulate, extract and the loop analysis."""
    rng = random.Random(seed)
    out = []
    fns = ["build", "simulate", "simulate", "extract", "loop", "tde"]
    for _ in range(n):
        fn = rng.choice(fns)
        c: dict[str, Any] = {"fn": fn, "controller": rng.choice(CONTROLLERS),
                             "T": rng.choice(T_POOL), "Kp": rng.choice(GAIN_POOL),
                             "Kd": rng.choice(GAIN_POOL), "Mhat": rng.choice(MHAT_POOL),
                             "nv": rng.choice(NV_POOL), "duration": rng.choice(DURATION_POOL),
                             "param": rng.choice(["K", "D", "alpha", "accel", "bogus"]),
                             "value": rng.choice(HOSTILE + [2.0, 10.0, "sensor"]),
                             "extractor": rng.choice(["constant_part", "neutral",
                                                      "workspace_mean", "diagonal", "x"]),
                             "kw": rng.choice([{}, {"n": rng.choice(HOSTILE)},
                                               {"points": rng.choice(HOSTILE + [3, 5])},
                                               {"seed": rng.choice(HOSTILE + [0])}]),
                             "log_every": rng.choice([1, 1, 5, 0, -1, 1.5, 10**12, None]),
                             "q": rng.choice([[0.1, 0.2], [math.nan, 0.0], [1e300, 0.0],
                                              [0.1], "x", [0.1, 0.2j]])}
        if rng.random() < 0.45:  # keep a good share of valid calls
            c.update(controller=rng.choice(["pd", "tddob", "stddob"]), T=1e-3, Kp=80.0,
                     Kd=40.0, Mhat="eye", nv=2, duration=0.02, log_every=1)
        out.append(_tag(c))
    return out


def run_api_case(case: dict[str, Any]) -> None:
    """Call the API with one case (from :func:`api_cases`); errors propagate."""
    import numpy as np

    import tddob
    from tddob.model import inertia
    from tddob.model.robot import Robot
    from tddob.plant import Plant
    from tddob.references import Step

    c = _untag(case)
    robot = Robot.from_name("two_link")
    mh = c["Mhat"]
    if mh == "eye":
        mh = np.eye(2)
    elif mh == "eq24":
        mh = inertia.constant_part(robot)
    params = {} if c["param"] == "bogus" and c["value"] is None else {c["param"]: c["value"]}
    if c["controller"] in ("pd", "ct") or c["param"] == "bogus":
        params = {}
    if c["fn"] == "extract":
        inertia.extract(c["extractor"], robot, **c["kw"])
        return
    if c["fn"] == "tde":
        inertia.tde_condition(robot, mh, **{k: v for k, v in c["kw"].items() if k != "points"})
        return
    if c["fn"] == "loop":
        import dataclasses

        from tddob.analysis import LinearPlant, LoopSpec, linearize

        known = {f.name for f in dataclasses.fields(LoopSpec)}  # a typo is a TypeError
        params = {k: v for k, v in params.items() if k in known}
        spec = LoopSpec(c["controller"], mh, c["T"], Kp=c["Kp"], Kd=c["Kd"], njoints=2,
                        **params)
        linearize(spec, LinearPlant.from_robot(robot, c["q"], viscous=c["value"]
                                               if isinstance(c["value"], float) else 3.0))
        return
    ctrl = tddob.build(c["controller"], nv=c["nv"], Mhat=mh, T=c["T"], Kp=c["Kp"],
                       Kd=c["Kd"], **params)
    if c["fn"] == "simulate":
        tddob.simulate(Plant(robot), ctrl, Step(c["q"]), T=c["T"], duration=c["duration"],
                       log_every=c["log_every"])


def cli_cases(seed: int, n: int, tmp: str) -> list[dict[str, Any]]:
    """``n`` seeded CLI argument lists over simulate, analyze, inspect, viz and edit-urdf."""
    rng = random.Random(seed)
    nums = ["1e-3", "0.01", "-1", "0", "nan", "inf", "1e-300", "1e300", "1e15", "abc", "",
            "5j", "1e308", "0x10", "\uff15"]
    out = []
    for k in range(n):
        cmd = rng.choice(["simulate", "simulate", "analyze", "inspect", "viz", "edit-urdf"])
        robot = rng.choice(["two_link", "two_link", "two_lnk", f"{tmp}/none.urdf", ""])
        if rng.random() < 0.45:  # mostly valid calls: one hostile value at most
            valid = {"simulate": ["simulate", "two_link", "--out", f"{tmp}/sim{k}", "--no-plots",
                                  "--duration", "0.02", "--T", rng.choice(["1e-3", "5e-3"])],
                     "analyze": ["analyze", "two_link", "--controller",
                                 rng.choice(["stddob", "pd", "tddob"])],
                     "inspect": ["inspect", "two_link", "--samples", "10"],
                     "viz": ["viz", "two_link", "--out", f"{tmp}/v{k}.html"],
                     "edit-urdf": ["edit-urdf", "two_link", "--out", f"{tmp}/e{k}.urdf",
                                   "--scale", "2"]}[cmd]
            if rng.random() < 0.5 and cmd in ("simulate", "analyze"):
                valid += [rng.choice(["--T", "--Kp", "--Kd"]), rng.choice(nums)]
            out.append({"kind": "cli", "argv": valid})
            continue
        if cmd == "simulate":
            argv = ["simulate", robot, "--out", f"{tmp}/sim{k}", "--no-plots",
                    "--duration", rng.choice(["0.02", "0.05"] + nums),
                    "--T", rng.choice(["1e-3", "5e-3"] + nums)]
            if rng.random() < 0.5:
                argv += ["--controller", rng.choice(["pd", "stddob", "tddob", "x", "stddob:K=2",
                                                     "stddob:K=nan", "stddob:K="])]
            if rng.random() < 0.3:
                argv += ["--Kp", rng.choice(nums + ["80"])]
            if rng.random() < 0.2:
                argv += ["--log-every", rng.choice(["0", "-1", "1.5", "1000000000000", "2"])]
        elif cmd == "analyze":
            argv = ["analyze", robot, "--controller", rng.choice(["stddob", "pd", "tddob"]),
                    "--T", rng.choice(["1e-3"] + nums)]
            if rng.random() < 0.4:
                argv += ["--map", "T,K", "--out", f"{tmp}/map{k}", "--n",
                         rng.choice(["3", "0", "-1", "1", "100000"]),
                         "--range", rng.choice(["T=0:1:log", "T=1e-3:2e-3", "T=nan:1",
                                                "T=2:1", "T=1e-3:2e-3:log", "T=a:b"])]
            if rng.random() < 0.3:
                argv += ["--viscous", rng.choice(nums + ["3"])]
        elif cmd == "inspect":
            argv = ["inspect", robot, "--samples", rng.choice(["10", "0", "-5", "x", "20"])]
            if rng.random() < 0.4:
                argv += ["--lock", rng.choice(["joint1", "joint2", "nope", ""])]
        elif cmd == "viz":
            argv = ["viz", rng.choice([robot, f"{tmp}/none.npz", f"{tmp}/bad.npz"]), "--out",
                    rng.choice([f"{tmp}/v{k}.html", f"{tmp}/exists.html", tmp]),
                    "--fps", rng.choice(["30", "0", "nan", "-1", "1e9"])]
        else:
            argv = ["edit-urdf", robot, "--out", f"{tmp}/e{k}.urdf", "--scale",
                    rng.choice(["2", "0", "-1", "nan", "inf", "1e308", "x"])]
        out.append({"kind": "cli", "argv": argv})
    return out
