"""The benchmark harness (``tddob bench``, ``python benchmarks/bench.py``): what a run costs.

**The headline** (the targets of issue 21, the compiled loop): the wall clock of the
*whole* :func:`tddob.simulate` call (an outside timer: build and logging included, not the
loop's own counter) on the Panda, 3 s at T = 1 ms, friction on, full logging, a loop
that stays stable the whole run (checked: ``success`` and the run's stability verdict),
per sampling period and as a ratio to one raw ``pin.aba`` call on the same robot in the
same process, for every built-in controller with a constant M̂ (PD, TD DOB with sensor
and with estimated acceleration, STD DOB with damping D, Ohnishi DOB), once with exact
sensors and once with an encoder (2^16 counts per revolution) and noise; target
**<= 1.3x** (TD DOB with the accelerometer, a second ABA per instant, **<= 1.8x**); PD
with 10 sub-steps per instant **<= 1.15x** ten ``pin.aba`` calls. Then **batched**: B = 64
arms, one controller object per arm and per-arm seeds, per arm-period, as a ratio to
``pin.abaInParallel``'s own per-arm cost at the same B on one thread; target **<= 1.3x**
for every controller, and the batch on two threads **>= 1.7x** faster than on one. The
``loop`` column says which strategy ran (``kernel`` where the compiled loop is built).
Each run is a :class:`~tddob.scenario.Scenario` (so the benchmark measures the runs users make).

**Context** (the older figures): per-call costs of CRBA / RNEA / each controller's step
on two_link, ur5, panda and a generated chain of N = 2 .. 64 links (:func:`chain_urdf`),
the log-log slope of simulate's cost against N, ``import tddob`` vs ``import pinocchio``
and (not with ``quick``) a 60 s run at T = 0.1 ms for memory and linear time.

Absolute times move with the machine's load; the ratios to ``pin.aba`` measured in the
same run are what to compare. ``pin.aba`` is timed in short bursts (a median), which a
busy machine barely slows, while a 3 s run gets preempted: on a loaded machine the wall
ratio overstates the cost, so every row also gives ``cpu_ratio`` (process CPU time of
the same call over the same aba); the targets are on the wall ratio, as the issue says.
Nothing here fails a test: the suite runs ``quick`` (tiny
runs, numbers meaningless) and checks only the report's shape.
"""

from __future__ import annotations

import json
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["run_benchmark", "format_table", "plot_report", "chain_urdf", "headline",
           "batched", "TARGETS", "HEADLINE_CONTROLLERS", "per_call", "install_times"]

#: the headline's controllers: row label -> (registry name, parameters); the labels
#: are the controller spellings of every surface (``name:key=value,...``), except STD
#: DOB's damping, which is per joint: ``D = 10 M_ii`` is D_i = 10 1/s x M(q0)_ii
#: (:func:`_scenario`; a scalar D = 10 N m s/rad over-damps the Panda's wrist, whose
#: inertia is 0.007 kg m^2, and its torque chatters at the sampling rate)
HEADLINE_CONTROLLERS: dict[str, tuple[str, dict[str, Any]]] = {
    "pd": ("pd", {}),
    "tddob:accel=sensor": ("tddob", {"accel": "sensor"}),
    "tddob:accel=estimated": ("tddob", {"accel": "estimated"}),
    "stddob:K=1,D=10 M_ii": ("stddob", {"K": 1.0}),
    "dob:g=100": ("dob", {"g": 100.0}),
}
#: M̂ = scale x M(q0) per controller (0.5 unless named): TD DOB with the accelerometer
#: chatters with 0.5 (the torque steps by 3.4 N m a sample on joint 3: the measured
#: acceleration jumps with the Coulomb friction's sign, and M̂ passes it to the torque)
MHAT_SCALE = {"tddob:accel=sensor": 0.25}
#: STD DOB's damping per unit of the joint's inertia [1/s]: D_i = STD_DAMPING x M(q0)_ii
STD_DAMPING = 10.0
#: the two sensor settings: exact, and an encoder with noise
SENSORS: dict[str, dict[str, Any] | None] = {
    "exact": None,
    "encoder+noise": {"counts_per_rev": 2 ** 16, "position": 2e-5, "velocity": 2e-3},
}
HEADLINE_LIMIT = 1.3
#: TD DOB with the accelerometer: a second ABA per instant (a_k^- under the held torque)
ACCEL_LIMIT = 1.8
#: 10 sub-steps per instant over ten pin.aba calls
SUBSTEPS, SUBSTEP_LIMIT = 10, 1.15
BATCH_LIMIT = 1.3
#: the batch on two threads must be this much faster than on one
THREADS_SPEEDUP = 1.7
BATCH_SIZE = 64
#: (key, description, limit): the other figures' targets (each a ratio that must stay <= limit)
TARGETS = (
    ("controller_7dof", "STD DOB step alone / pin.aba (panda, 7 joints)", 1.0),
    ("slope_8_64", "log-log slope of simulate per step vs links, chain N = 8..64", 1.2),
    ("import", "import tddob / import pinocchio (fresh interpreters)", 1.5),
)
CHAIN_N = (2, 4, 8, 16, 32, 64)


# ----------------------------------------------------------------------- timing
def per_call(fn: Callable[[], Any], *, number: int, repeats: int,
             budget: float = 0.02) -> float:
    """Median over ``repeats`` of the mean time of ``number`` calls of fn [s] (fewer
    calls per repeat for slow functions: about ``budget`` seconds a repeat, >= 5)."""
    t = time.perf_counter()
    fn()
    first = time.perf_counter() - t
    number = max(5, min(number, int(budget / max(first, 1e-9))))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t) / number)
    times.sort()
    return times[len(times) // 2]


def chain_urdf(n: int) -> str:
    """A planar serial chain of n revolute links in the horizontal plane (z axes, links
    0.1 m along x, 1 kg each): gravity does no work, so the benchmark's small step is a
    stable, well-conditioned motion for every n."""
    parts = ['<?xml version="1.0"?>', f'<robot name="chain{n}">', '<link name="base"/>']
    parent = "base"
    for i in range(n):
        parts.append(
            f'<joint name="j{i}" type="revolute"><parent link="{parent}"/>'
            f'<child link="l{i}"/><origin xyz="{0.0 if i == 0 else 0.1} 0 0"/>'
            f'<axis xyz="0 0 1"/><limit lower="-3.14" upper="3.14" effort="1000" '
            f'velocity="100"/></joint>'
            f'<link name="l{i}"><inertial><origin xyz="0.05 0 0"/><mass value="1.0"/>'
            f'<inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/>'
            f'</inertial></link>')
        parent = f"l{i}"
    parts.append("</robot>")
    return "\n".join(parts)


def spatial_arm_urdf(n: int) -> str:
    """An n-joint revolute arm, joint axes cycling x, y, z, links 0.05 m along z, 0.5 kg
    each: a large, valid arm for the inspect / TDE-report timings (benchmarks/inspect_large.py
    and tests/test_urdf_limits.py)."""
    body = ('<inertial><origin xyz="0 0 0.025"/><mass value="0.5"/><inertia ixx="0.001" '
            'ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.0005"/></inertial>')
    out = [f'<robot name="arm{n}">', '<link name="l0"/>']
    for i in range(1, n + 1):
        ax = ("1 0 0", "0 1 0", "0 0 1")[i % 3]
        out.append(f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}"/><child '
                   f'link="l{i}"/><origin xyz="0 0 0.05"/><axis xyz="{ax}"/><limit lower="-2" '
                   'upper="2" effort="10" velocity="1"/></joint>')
        out.append(f'<link name="l{i}">{body}</link>')
    return "\n".join(out + ["</robot>"])


def _setup(robot: Any) -> dict[str, Any]:
    """A stable STD DOB scenario near a configuration q0 (M̂ = 0.5 M(q0): the TDE
    condition holds near q0), a small step, paper-like friction scaled to the arm."""
    import numpy as np

    lo, hi = robot.position_limits
    q0 = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
    Mhat = 0.5 * robot.mass_matrix(robot.configuration(q0))
    return {"q0": q0, "Mhat": Mhat, "qf": q0 + 0.05}


def _robot_costs(robot: Any, *, quick: bool, T: float = 1e-3, Fc: float = 0.5,
                 Fv: float = 0.3) -> dict[str, Any]:
    import numpy as np
    import pinocchio as pin

    from tddob.controllers import build, controller_names
    from tddob.controllers.base import Measurement
    from tddob.loop import simulate
    from tddob.plant import Friction, Plant
    from tddob.references import Quintic, new_sample

    number, repeats = (200, 3) if quick else (3000, 9)
    m = robot.model
    d = m.createData()
    rng = np.random.default_rng(0)
    nv = robot.nv
    q = robot.configuration(robot.random_coordinates(rng))
    v = rng.standard_normal(nv)
    tau = rng.standard_normal(nv)
    a = rng.standard_normal(nv)
    row: dict[str, Any] = {"nv": nv, "nq": robot.nq}
    t_aba = per_call(lambda: pin.aba(m, d, q, v, tau), number=number, repeats=repeats)
    row["aba_us"] = t_aba * 1e6
    row["crba_us"] = per_call(lambda: pin.crba(m, d, q), number=number,
                              repeats=repeats) * 1e6
    row["rnea_us"] = per_call(lambda: pin.rnea(m, d, q, v, a), number=number,
                              repeats=repeats) * 1e6
    # ----------------------------------------------------------- controllers
    s = _setup(robot)
    ctrl_us: dict[str, float] = {}
    step_us: dict[str, float] = {}
    ref = new_sample(nv)
    ref.q[:] = s["qf"]
    meas = Measurement(0.0, robot.coordinates(q), v.copy(), a.copy())
    for name in controller_names():
        kw: dict[str, Any] = {"robot": robot} if name in ("ct", "stddob_exact") else \
            {"Mhat": s["Mhat"]}
        c = build(name, nv=nv, T=T, Kp=100.0, Kd=20.0, **kw)
        c.reset(s["q0"], np.zeros(nv))
        if c.acceleration is None:
            meas.a = None
        else:
            meas.a = a.copy()
        step, commit = c.step, c.commit

        def once(step: Any = step, commit: Any = commit) -> None:
            commit(step(meas, ref))

        pair = per_call(once, number=number, repeats=repeats)
        tau_c = np.zeros(nv)
        def commit_only(commit: Any = commit, tau_c: Any = tau_c) -> None:
            commit(tau_c)

        alone = per_call(commit_only, number=number, repeats=repeats)
        ctrl_us[name] = pair * 1e6
        step_us[name] = max(pair - alone, 0.0) * 1e6
    row["controller_us"] = ctrl_us  # step + commit: the controller's work per period
    row["controller_step_us"] = step_us  # step alone (pair minus a commit alone)
    # ----------------------------------------------------------- simulate
    plant = Plant(robot, friction=Friction(Fc=Fc, Fv=Fv), tau_limit=None)
    c = build("stddob", nv=nv, Mhat=s["Mhat"], T=T, Kp=100.0, Kd=20.0)
    n_steps = 300 if quick else 1000
    move = Quintic(s["q0"], s["qf"], n_steps * T)
    sims = []
    for _ in range(3 if quick else 7):
        res = simulate(plant, c, move, T=T, duration=n_steps * T, q0=s["q0"], seed=0)
        sims.append(res.metadata["wall_time_s"] / (res.metadata["steps_done"] + 1))
    sims.sort()
    row["simulate_us"] = sims[len(sims) // 2] * 1e6
    row["simulate_loop"] = res.metadata["loop"]
    row["simulate_success"] = res.success
    row["ratio"] = {"crba": row["crba_us"] / row["aba_us"], "rnea": row["rnea_us"] / row["aba_us"],
                    "simulate": row["simulate_us"] / row["aba_us"],
                    **{f"ctrl_{k}": val / row["aba_us"] for k, val in ctrl_us.items()},
                    **{f"step_{k}": val / row["aba_us"] for k, val in step_us.items()}}
    return row


def _scenario(robot_name: str, robot: Any, label: str, sensors: str, *, duration: float,
              seed: int = 0) -> Any:
    """The headline's run: the middle of the joint ranges, M̂ = 0.5 M(q0) (0.25 M(q0) for
    TD DOB with the accelerometer, :data:`MHAT_SCALE`; the TDE condition holds near q0),
    Kp = 100, Kd = 20, STD DOB's damping D_i = 10 M(q0)_ii, a 0.1 rad quintic move over
    1 s then a hold, friction Fc = 0.5 N m + Fv = 0.3 N m s/rad on every joint, one plant
    step per instant (the default "auto" takes 4 here: the ratio would be to four ABA
    calls). Every one of these loops holds on the Panda (its verdict is computed in each
    row: ``stable``)."""
    import numpy as np

    from tddob.scenario import Scenario

    lo, hi = robot.position_limits
    q0 = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
    M = robot.mass_matrix(robot.configuration(q0))
    Mhat = MHAT_SCALE.get(label, 0.5) * M
    name, params = HEADLINE_CONTROLLERS[label]
    if name == "stddob":
        params = {**params, "D": (STD_DAMPING * np.diag(M)).tolist()}
    return Scenario.from_dict({
        "robot": robot_name, "controller": name, "params": params, "Kp": 100.0, "Kd": 20.0,
        "mhat": Mhat.tolist(), "friction": {"Fc": 0.5, "Fv": 0.3},
        "noise": SENSORS[sensors], "T": 1e-3, "duration": duration, "seed": seed,
        "substeps": 1,  # one plant step per instant: the ratio is to one ABA
        "reference": {"kind": "quintic", "q_start": q0.tolist(),
                      "q_goal": (q0 + 0.1).tolist(), "move_time": min(1.0, duration)}})


def _median(xs: list[float]) -> float:
    return sorted(xs)[len(xs) // 2]


def _stable(res: Any) -> bool:
    verdict = getattr(res, "verdict", None)
    ok = bool(res.success)
    if verdict is not None:
        ok = ok and bool(getattr(verdict, "stable", True))
    return ok


def headline(*, quick: bool = False, robot_name: str = "panda",
             log: Callable[[str], Any] | None = None) -> dict[str, Any]:
    """The whole simulate() call per period / one pin.aba call, per controller and sensors.

    Each repeat of a run is timed right after a burst of ``pin.aba`` calls, and its ratio
    is to that burst: on a shared machine the load moves both alike (one ``pin.aba``
    figure taken at the start made every ratio of a run hit by a busy spell wrong).

    Returns:
        ``aba_us`` (the median burst) and ``rows``: one per (controller, sensors) with
        ``wall_s`` (median over repeats), ``per_step_us``, ``ratio`` and ``cpu_ratio``
        (medians of the paired ratios), ``limit``, ``met``, ``stable``, ``loop`` (the
        strategy the run took), ``steps``.
    """
    import numpy as np
    import pinocchio as pin

    from tddob.loop import simulate
    from tddob.model.load import load_robot

    say = log or (lambda _msg: None)
    robot = load_robot(robot_name)
    duration, repeats = (0.2, 1) if quick else (3.0, 5)
    m, d = robot.model, robot.model.createData()
    rng = np.random.default_rng(0)
    q = robot.configuration(robot.random_coordinates(rng))
    v, tau = rng.standard_normal(robot.nv), rng.standard_normal(robot.nv)

    def aba() -> float:  # one burst of pin.aba calls, timed beside each run
        return per_call(lambda: pin.aba(m, d, q, v, tau), number=200 if quick else 2000,
                        repeats=3)

    steps = int(round(duration / 1e-3))
    bursts: list[float] = []

    def timed(b: Any, kw: dict[str, Any], per: int) -> dict[str, Any]:
        """The median over repeats of the whole call, each repeat over the pin.aba burst
        timed just before it (a shared machine's load moves both alike)."""
        simulate(b.plant, b.controller, b.reference, **kw)  # warm-up, untimed
        walls, cpus, ratios, cpu_ratios = [], [], [], []
        for _ in range(repeats):
            t_aba = aba() * per
            bursts.append(t_aba / per)
            t0, c0 = time.perf_counter(), time.process_time()
            res = simulate(b.plant, b.controller, b.reference, **kw)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
            ratios.append(walls[-1] / steps / t_aba)
            cpu_ratios.append(cpus[-1] / steps / t_aba)
        wall = _median(walls)
        inner = res.metadata.get("wall_time_s")  # the loop's own timer: what is not setup
        return {"wall_s": wall, "steps": steps, "per_step_us": wall / steps * 1e6,
                "ratio": _median(ratios),
                "loop_timer_us": None if inner is None else inner / steps * 1e6,
                "cpu_ratio": _median(cpu_ratios), "stable": _stable(res),
                "loop": res.metadata.get("loop")}

    rows = []
    for sensors in SENSORS:
        for label in HEADLINE_CONTROLLERS:
            say(f"bench: {robot_name} {label} ({sensors})")
            b = _scenario(robot_name, robot, label, sensors, duration=duration).build(cache=True)
            limit = ACCEL_LIMIT if label == "tddob:accel=sensor" else HEADLINE_LIMIT
            row = timed(b, b.sim_kwargs, 1)
            rows.append({"controller": label, "sensors": sensors, **row, "limit": limit,
                         "met": bool(row["ratio"] <= limit)})
    # sub-steps: PD, exact sensors, SUBSTEPS plant steps per instant, over SUBSTEPS ABA calls
    say(f"bench: {robot_name} pd, {SUBSTEPS} sub-steps")
    b = _scenario(robot_name, robot, "pd", "exact", duration=duration).build(cache=True)
    row = timed(b, {**b.sim_kwargs, "substeps": SUBSTEPS}, SUBSTEPS)
    rows.append({"controller": "pd", "sensors": f"exact, {SUBSTEPS} sub-steps", **row,
                 "limit": SUBSTEP_LIMIT, "met": bool(row["ratio"] <= SUBSTEP_LIMIT),
                 "per": f"{SUBSTEPS} x pin.aba"})
    t_aba = _median(bursts)
    return {"robot": robot_name, "T": 1e-3, "duration": duration, "aba_us": t_aba * 1e6,
            "rows": rows}


def batched(*, quick: bool = False, robot_name: str = "panda", B: int = BATCH_SIZE,
            log: Callable[[str], Any] | None = None) -> dict[str, Any]:
    """B arms stepped together, one controller object per arm, per-arm seeds: the whole
    simulate_batch() call per arm-period / abaInParallel's per-arm cost at the same B.

    Each repeat is paired with a burst of abaInParallel timed just before it, and each
    row's batch runs once untimed first, as in :func:`headline`; the thread comparison
    alternates one and two threads.

    Returns:
        ``B``, ``abaInParallel_per_arm_us`` (the median burst) and ``rows`` as in
        :func:`headline` (``per_arm_step_us`` instead of ``per_step_us``).
    """
    import numpy as np
    import pinocchio as pin

    from tddob.loop.batched import simulate_batch
    from tddob.model.load import load_robot

    say = log or (lambda _msg: None)
    robot = load_robot(robot_name)
    if quick:
        B = min(B, 8)
    duration = 0.1 if quick else 3.0
    nv, m = robot.nv, robot.model
    rng = np.random.default_rng(1)
    pool = pin.ModelPool(m, 1)
    Q = np.stack([robot.configuration(robot.random_coordinates(rng)) for _ in range(B)])
    V, U, A = rng.standard_normal((B, nv)), rng.standard_normal((B, nv)), np.zeros((B, nv))

    def par() -> None:
        pin.abaInParallel(1, pool, Q.T, V.T, U.T, A.T)

    def per_arm() -> float:  # abaInParallel per arm, timed beside each batch
        return per_call(par, number=20 if quick else 200, repeats=3) / B

    steps = int(round(duration / 1e-3))
    bursts: list[float] = []
    repeats = 1 if quick else 3
    rows = []
    for sensors in SENSORS:
        for label in HEADLINE_CONTROLLERS:
            say(f"bench: batched B = {B} {label} ({sensors})")
            arms = [_scenario(robot_name, robot, label, sensors, duration=duration,
                              seed=i).build(cache=True) for i in range(B)]
            kw = {k: v for k, v in arms[0].sim_kwargs.items()
                  if k not in ("q0", "v0", "seed", "loop")}
            walls, ratios, cpu_ratios = [], [], []
            simulate_batch([a.plant for a in arms], [a.controller for a in arms],  # warm-up,
                           [a.reference for a in arms], q0=np.array([a.q0 for a in arms]),
                           v0=np.zeros((B, nv)), seeds=list(range(B)), **kw)  # as headline's
            for _ in range(repeats):
                t_par = per_arm()
                bursts.append(t_par)
                t0, c0 = time.perf_counter(), time.process_time()
                br = simulate_batch([a.plant for a in arms], [a.controller for a in arms],
                                    [a.reference for a in arms],
                                    q0=np.array([a.q0 for a in arms]),
                                    v0=np.zeros((B, nv)), seeds=list(range(B)), **kw)
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                walls.append(wall)
                ratios.append(wall / steps / B / t_par)
                cpu_ratios.append(cpu / steps / B / t_par)
            wall, ratio = _median(walls), _median(ratios)
            rows.append({"controller": label, "sensors": sensors, "wall_s": wall,
                         "steps": steps, "per_arm_step_us": wall / steps / B * 1e6,
                         "ratio": ratio, "cpu_ratio": _median(cpu_ratios),
                         "limit": BATCH_LIMIT,
                         "met": bool(ratio <= BATCH_LIMIT),
                         "stable": all(_stable(r) for r in br.results),
                         "loop": br.results[0].metadata.get("loop")})
    t_par = _median(bursts)
    # two threads against one: the first controller, exact sensors; one and two threads
    # alternately, the medians of each (a busy spell hits one repeat, not one side)
    label = next(iter(HEADLINE_CONTROLLERS))
    say(f"bench: batched B = {B} {label} on 1 and 2 threads")
    arms = [_scenario(robot_name, robot, label, "exact", duration=duration,
                      seed=i).build(cache=True) for i in range(B)]
    kw = {k: v for k, v in arms[0].sim_kwargs.items() if k not in ("q0", "v0", "seed", "loop")}
    runs: dict[int, list[float]] = {1: [], 2: []}
    simulate_batch([a.plant for a in arms], [a.controller for a in arms],  # warm-up
                   [a.reference for a in arms], q0=np.array([a.q0 for a in arms]),
                   v0=np.zeros((B, nv)), seeds=list(range(B)), threads=2, **kw)
    for _ in range(repeats):
        for threads in (1, 2):
            t0 = time.perf_counter()
            br = simulate_batch([a.plant for a in arms], [a.controller for a in arms],
                                [a.reference for a in arms], q0=np.array([a.q0 for a in arms]),
                                v0=np.zeros((B, nv)), seeds=list(range(B)), threads=threads,
                                **kw)
            runs[threads].append(time.perf_counter() - t0)
    by_threads = {k: _median(v) for k, v in runs.items()}
    speedup = by_threads[1] / by_threads[2]
    threads_row = {"controller": label, "sensors": "exact", "wall_1_s": by_threads[1],
                   "wall_2_s": by_threads[2], "speedup": speedup, "limit": THREADS_SPEEDUP,
                   "met": bool(speedup >= THREADS_SPEEDUP),
                   "loop": br.results[0].metadata.get("loop")}
    return {"robot": robot_name, "B": B, "duration": duration,
            "abaInParallel_per_arm_us": t_par * 1e6, "rows": rows, "threads": threads_row}


def _import_times(*, quick: bool) -> dict[str, Any]:
    """Median wall time of ``import X`` in fresh interpreters (python -X importtime's
    total would exclude the interpreter start; this includes it for both)."""
    code = "import time, sys; t = time.perf_counter(); import {m}; " \
           "sys.stdout.write(str(time.perf_counter() - t))"
    res: dict[str, Any] = {}
    for mod in ("pinocchio", "tddob"):
        ts = []
        for _ in range(3 if quick else 7):
            p = subprocess.run([sys.executable, "-c", code.format(m=mod)], capture_output=True,
                               text=True, check=True)
            ts.append(float(p.stdout))
        ts.sort()
        res[f"{mod}_s"] = ts[len(ts) // 2]
    res["ratio"] = res["tddob_s"] / res["pinocchio_s"]
    return res


def long_run_child(duration: float) -> dict[str, Any]:
    """One long Panda run at T = 0.1 ms (log every 100th instant) with its peak RSS; run in
    a fresh interpreter by :func:`_long_run` (``python -m tddob.benchmark --long-run S``)."""
    import resource

    from tddob.model.load import load_robot
    from tddob.scenario import Scenario

    r = load_robot("panda")

    lo, hi = r.position_limits
    q0 = 0.5 * (lo + hi)
    Mhat = 0.5 * r.mass_matrix(r.configuration(q0))
    s = Scenario.from_dict({
        "robot": "panda", "controller": "stddob", "Kp": 100.0, "Kd": 20.0,
        "mhat": Mhat.tolist(), "T": 1e-4, "duration": duration, "log_every": 100,
        "friction": {"Fc": 0.5, "Fv": 0.3},
        "reference": {"kind": "step", "q_start": q0.tolist(), "q_goal": (q0 + 0.05).tolist()}})
    t0 = time.perf_counter()
    res = s.run()
    wall = time.perf_counter() - t0
    return {"duration": duration, "wall_s": wall, "rows": len(res), "success": res.success,
            "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _long_run() -> dict[str, Any]:
    """60 s at T = 0.1 ms on panda (decimated logging) and 30 s: RSS and linear time."""
    runs = []
    for dur in (30.0, 60.0):
        p = subprocess.run([sys.executable, "-m", "tddob.benchmark", "--long-run", str(dur)],
                           capture_output=True, text=True, check=True)
        runs.append(json.loads(p.stdout.strip().splitlines()[-1]))
    r30, r60 = runs
    return {"runs": runs, "time_ratio_60_30": r60["wall_s"] / r30["wall_s"],
            "linear": abs(r60["wall_s"] / r30["wall_s"] - 2.0) < 0.3,
            "rss_ok": r60["max_rss_mb"] < 500.0}


def _slope(xs: list[float], ys: list[float]) -> float:
    import numpy as np

    return float(np.polyfit(np.log(xs), np.log(ys), 1)[0])


# ------------------------------------------------------------------------ driver
def _context(*, quick: bool, log: Callable[[str], Any]) -> dict[str, Any]:
    """The older per-call figures: robots, chain, slopes, imports, the long run."""
    from tddob.model.load import load_robot
    from tddob.model.robot import Robot

    names = ["two_link", "panda"] if quick else ["two_link", "ur5", "panda"]
    chain_n = CHAIN_N[:3] if quick else CHAIN_N
    robots: dict[str, Any] = {}
    for name in names:
        log(f"bench: per-call costs, {name}")
        robots[name] = _robot_costs(load_robot(name), quick=quick)
    for n in chain_n:
        log(f"bench: per-call costs, chain{n}")
        # light links: the named robots' friction would dominate them (Fc = Fv = 0.01)
        robots[f"chain{n}"] = _robot_costs(Robot.from_urdf(chain_urdf(n)), quick=quick,
                                           Fc=0.01, Fv=0.01)
    log("bench: import times")
    imports = _import_times(quick=quick)
    long_run = None
    if not quick:
        log("bench: 60 s long run")
        long_run = _long_run()
    xs = [n for n in chain_n if n >= 8]
    slope = (_slope([float(n) for n in xs], [robots[f"chain{n}"]["simulate_us"] for n in xs])
             if len(xs) >= 2 else None)
    slope_aba = (_slope([float(n) for n in xs], [robots[f"chain{n}"]["aba_us"] for n in xs])
                 if len(xs) >= 2 else None)
    return {"robots": robots, "import": imports, "long_run": long_run,
            "slope_8_64": slope, "slope_8_64_of_pin_aba": slope_aba}


def _targets(head: dict[str, Any], batch: dict[str, Any], ctx: dict[str, Any] | None
             ) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for r in head["rows"]:
        out[f"simulate[{r['controller']}|{r['sensors']}]"] = {
            "description": f"whole simulate() per period / pin.aba ({head['robot']}, "
                           f"{r['controller']}, {r['sensors']} sensors, {head['duration']:g} s "
                           "at 1 ms, friction, full logging)",
            "value": r["ratio"], "limit": r["limit"], "met": r["met"], "stable": r["stable"]}
    for r in batch["rows"]:
        out[f"batch_B{batch['B']}[{r['controller']}|{r['sensors']}]"] = {
            "description": f"simulate_batch() per arm-period / abaInParallel per arm "
                           f"({batch['robot']}, B = {batch['B']}, {r['controller']}, "
                           f"{r['sensors']} sensors)",
            "value": r["ratio"], "limit": r["limit"], "met": r["met"], "stable": r["stable"]}
    tr = batch.get("threads")
    if tr is not None:
        out[f"batch_B{batch['B']}_threads"] = {
            "description": f"simulate_batch() on 1 thread / on 2 threads ({batch['robot']}, "
                           f"B = {batch['B']}, {tr['controller']}; must be >= the limit)",
            "value": tr["speedup"], "limit": tr["limit"], "met": tr["met"], "at_least": True}
    if ctx is None:  # the context figures were not measured: no target to report
        return out
    values = {"controller_7dof": ctx["robots"]["panda"]["ratio"]["step_stddob"],
              "slope_8_64": ctx["slope_8_64"], "import": ctx["import"]["ratio"]}
    for key, desc, limit in TARGETS:
        val = values[key]
        out[key] = {"description": desc, "value": val, "limit": limit,
                    "met": None if val is None else bool(val <= limit)}
    return out


def run_benchmark(*, quick: bool = False, out: str | Path | None = "benchmarks/out",
                  plot: bool = True, context: bool = True,
                  log: Callable[[str], Any] | None = None) -> dict[str, Any]:
    """Run the benchmark (see the module docstring); the report is also written to
    ``out``/bench.json (and bench.png with ``plot``), atomically.

    Args:
        quick: tiny runs (a smoke test of the harness: the numbers mean nothing).
        context: also the older per-call figures (robots, chain, imports, long run).
        log: called with a line per stage (e.g. ``print``).

    Returns:
        ``headline``, ``batched``, ``context``, ``targets`` (key -> description, value,
        limit, met, and for the run targets stable), ``install`` (:func:`install_times`)
        and the versions.
    """
    import numpy as np
    import pinocchio as pin

    from tddob import __version__

    say = log or (lambda _msg: None)
    head = headline(quick=quick, log=say)
    batch = batched(quick=quick, log=say)
    ctx = _context(quick=quick, log=say) if context else None
    report = {
        "quick": quick, "tddob": __version__, "pinocchio": str(pin.__version__),
        "numpy": np.__version__, "python": platform.python_version(),
        "machine": platform.machine(), "note": "medians; ratios to pin.aba of the same "
        "robot in the same run are the figures to compare (absolute times move with load)",
        "headline": head, "batched": batch, "context": ctx,
        "targets": _targets(head, batch, ctx), "install": install_times(),
    }
    if out is not None:
        from tddob.io import json_ready, write_json

        outdir = Path(out)
        outdir.mkdir(parents=True, exist_ok=True)
        write_json(outdir / "bench.json", json_ready(report))
        if plot and ctx:
            plot_report(report, outdir / "bench.png")
    return report


def plot_report(report: dict[str, Any], path: str | Path) -> Path:
    """Cost per call vs DOF (log-log) for the chain, the named robots as markers (a
    matplotlib Figure without pyplot: the user's backend is left alone)."""
    import io as _io

    from matplotlib.figure import Figure

    from tddob.io import write_bytes

    robots = report["context"]["robots"]
    chain = sorted((r["nv"], r) for k, r in robots.items() if k.startswith("chain"))
    fig = Figure(figsize=(7, 4.5))
    ax = fig.subplots()
    series = [("aba_us", "pin.aba"), ("crba_us", "pin.crba"), ("rnea_us", "pin.rnea"),
              ("simulate_us", "simulate / step (STD DOB)")]
    for key, label in series:
        ax.plot([n for n, _ in chain], [r[key] for _, r in chain], "o-", label=label)
    ax.plot([n for n, _ in chain], [r["controller_us"]["stddob"] for _, r in chain], "s--",
            label="STD DOB step+commit")
    for name, r in robots.items():
        if not name.startswith("chain"):
            ax.plot(r["nv"], r["simulate_us"], "k^")
            ax.annotate(name, (r["nv"], r["simulate_us"]), fontsize=7)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("degrees of freedom (serial chain; ^ named robots, simulate)")
    ax.set_ylabel("time per call [us]")
    ax.set_title("tddob per-step cost (medians)" + (" [quick: not meaningful]"
                                                    if report["quick"] else ""))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    return write_bytes(path, buf.getvalue())


def install_times() -> dict[str, Any]:
    """How this environment was installed: ``kernel_build_s`` (the compiled loop's compile
    and link, written by its CMake build; None where it is not built), ``install_s`` (the
    whole ``pip install`` run.py made into this venv, dependencies included, and whether
    that venv was fresh; None where run.py did not install it), ``kernel`` (the status)."""
    import importlib

    from tddob._kernel import load, status

    out: dict[str, Any] = {"kernel": status(), "kernel_build_s": None, "install_s": None,
                           "venv_created": None, "installed_utc": None}
    ext, _why = load()
    if ext is not None:
        info = importlib.import_module("tddob._kernel._build_info")
        out["kernel_build_s"] = getattr(info, "BUILD_SECONDS", None)
        out["libpinocchio"] = info.LIBPINOCCHIO
    rec = Path(sys.prefix) / ".tddob-install.json"
    try:
        got = json.loads(rec.read_text())
        out.update(install_s=float(got["seconds"]), venv_created=bool(got["venv_created"]),
                   installed_utc=str(got["finished_utc"]))
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return out


def _kernel_line(times: dict[str, Any] | None = None) -> str:
    """Whether the compiled loop is built here, and how long its build and the install
    took (:func:`install_times`)."""
    t = install_times() if times is None else times
    parts = [t["kernel"]]
    if t.get("libpinocchio"):
        parts.append(f"against libpinocchio {t['libpinocchio']}")
    if t["kernel_build_s"] is not None:
        parts.append(f"its compile and link took {t['kernel_build_s']:.0f} s")
    if t["install_s"] is not None:
        what = "a fresh venv" if t["venv_created"] else "an existing venv"
        parts.append(f"run.py's install into {what} took {t['install_s']:.0f} s "
                     f"(dependencies included, {t['installed_utc']} UTC)")
    else:
        parts.append("this venv was not installed by run.py (no install time on record)")
    return "; ".join(parts)


def _met(flag: bool | None) -> str:
    return {True: "met", False: "NOT MET", None: "n/a"}[flag]


def format_table(report: dict[str, Any]) -> str:
    """The report as text: the headline and batched tables with their targets, then the
    context figures and every target, met / not met."""
    head, batch = report["headline"], report["batched"]
    lines = [f"whole simulate() per period / one pin.aba call ({head['robot']}, "
             f"{head['duration']:g} s at T = 1 ms, friction, full logging; pin.aba = "
             f"{head['aba_us']:.2f} us; 'in loop': the loop's own timer, the rest is setup "
             f"and finish; 'cpu': the same ratio in process CPU time, which other load on "
             f"the machine inflates less; the target is on wall time) target <= "
             f"{HEADLINE_LIMIT:g}x",
             f"{'controller':<24} {'sensors':<14} {'us/step':>9} {'in loop':>8} {'ratio':>7} "
             f"{'cpu':>6} {'stable':>7} {'loop':>10}  target"]
    for r in head["rows"]:  # (the sub-steps row is over SUBSTEPS pin.aba calls)
        inner = "n/a" if r.get("loop_timer_us") is None else f"{r['loop_timer_us']:.2f}"
        lines.append(f"{r['controller']:<24} {r['sensors']:<14} {r['per_step_us']:>9.2f} "
                     f"{inner:>8} {r['ratio']:>7.2f} {r['cpu_ratio']:>6.2f} {str(r['stable']):>7} "
                     f"{str(r['loop']):>10}  {_met(r['met'])}")
    lines += ["", f"batched, B = {batch['B']} (one controller per arm, per-arm seeds), per "
              f"arm-period / abaInParallel per arm ({batch['abaInParallel_per_arm_us']:.2f} "
              f"us); target <= {BATCH_LIMIT:g}x",
              f"{'controller':<24} {'sensors':<14} {'us/arm':>9} {'ratio':>7} {'cpu':>6} "
              f"{'stable':>7} {'loop':>10}  target"]
    for r in batch["rows"]:
        lines.append(f"{r['controller']:<24} {r['sensors']:<14} {r['per_arm_step_us']:>9.2f} "
                     f"{r['ratio']:>7.2f} {r['cpu_ratio']:>6.2f} {str(r['stable']):>7} "
                     f"{str(r['loop']):>10}  {_met(r['met'])}")
    tr = batch.get("threads")
    if tr is not None:
        lines.append(f"two threads: {tr['wall_1_s']:.3f} s on 1, {tr['wall_2_s']:.3f} s on 2: "
                     f"{tr['speedup']:.2f}x faster (target >= {tr['limit']:g}x) "
                     f"{_met(tr['met'])}")
    lines.append(_kernel_line(report.get("install")))
    ctx = report.get("context")
    if ctx:
        lines += ["", "context: per call, as a ratio to pin.aba on the same robot "
                  "(controllers: step alone)"]
        robots = ctx["robots"]
        ctrls = list(next(iter(robots.values()))["controller_us"])
        hdr = ["robot", "nv", "aba[us]", "crba", "rnea", "simulate"] + ctrls
        lines.append(" ".join(f"{h:>12}" for h in hdr))
        for name, r in robots.items():
            cells = [name, str(r["nv"]), f"{r['aba_us']:.2f}", f"{r['ratio']['crba']:.2f}",
                     f"{r['ratio']['rnea']:.2f}", f"{r['ratio']['simulate']:.2f}"]
            cells += [f"{r['ratio'][f'step_{c}']:.2f}" for c in ctrls]
            lines.append(" ".join(f"{c:>12}" for c in cells))
        imp = ctx["import"]
        lines.append(f"import pinocchio {imp['pinocchio_s'] * 1e3:.0f} ms, import tddob "
                     f"{imp['tddob_s'] * 1e3:.0f} ms (ratio {imp['ratio']:.2f})")
        if ctx.get("long_run"):
            lr = ctx["long_run"]
            lines.append(f"long run (panda, T = 0.1 ms, log_every=100): 60 s / 30 s wall = "
                         f"{lr['time_ratio_60_30']:.2f}, max RSS "
                         f"{lr['runs'][1]['max_rss_mb']:.0f} MB")
        if ctx.get("slope_8_64_of_pin_aba") is not None:
            lines.append(f"log-log slope 8..64 links of pin.aba itself: "
                         f"{ctx['slope_8_64_of_pin_aba']:.2f}")
    targets = report["targets"]
    n_met = sum(1 for t in targets.values() if t["met"])
    lines += ["", f"targets: {n_met} of {len(targets)} met"]
    for t in targets.values():
        v = "n/a" if t["value"] is None else f"{t['value']:.2f}"
        op = ">=" if t.get("at_least") else "<="
        lines.append(f"  {_met(t['met']):>8}  {v:>6} {op} {t['limit']:<4}  {t['description']}")
    if report["quick"]:
        lines.append("(--quick: tiny runs, the numbers are not meaningful)")
    return "\n".join(lines)


def _main(argv: list[str]) -> int:
    """``python -m tddob.benchmark --long-run SECONDS``: one :func:`long_run_child`, as JSON."""
    if len(argv) != 2 or argv[0] != "--long-run":
        sys.stderr.write("usage: python -m tddob.benchmark --long-run SECONDS\n")
        return 2
    sys.stdout.write(json.dumps(long_run_child(float(argv[1]))) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
