"""Memory of a long run against its log: ``python benchmarks/loop_memory.py [--seconds S]``.

Runs the Panda (STD DOB + D, friction) for S simulated seconds at T = 0.1 ms with full
logging, in this fresh process, and prints the peak RSS growth over the process before the
run (``ru_maxrss``) next to the bytes of the arrays the Result holds (issue 13's target:
peak within about 1.5x the log).
"""

from __future__ import annotations

import argparse
import resource
import sys

import numpy as np

from tddob.controllers import build
from tddob.loop import simulate
from tddob.model.robot import Robot
from tddob.plant import Friction, Plant
from tddob.references import Quintic
from tddob.result import ARRAY_FIELDS


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--log-every", type=int, default=1)
    a = p.parse_args(argv)
    robot = Robot.from_name("panda")
    lo, hi = robot.position_limits
    q0 = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
    Mhat = 0.5 * robot.mass_matrix(robot.configuration(q0))
    T = 1e-4
    c = build("stddob", nv=robot.nv, Mhat=Mhat, T=T, Kp=100.0, Kd=20.0, K=1.0, D=2.0)
    plant = Plant(robot, friction=Friction(Fc=0.5, Fv=0.3))
    simulate(plant, c, Quintic(q0, q0 + 0.05, 1.0), duration=0.01, q0=q0)  # warm up
    before = _rss_mb()
    res = simulate(plant, c, Quintic(q0, q0 + 0.05, 1.0), duration=a.seconds, q0=q0,
                   log_every=a.log_every)
    peak = _rss_mb() - before
    log_mb = sum(getattr(res, f).nbytes for f in ARRAY_FIELDS
                 if getattr(res, f) is not None) / 2**20
    print(f"{a.seconds:g} s at T = 0.1 ms, log_every={a.log_every}: {len(res)} rows, "
          f"log {log_mb:.0f} MiB, peak RSS growth {peak:.0f} MiB = {peak / log_mb:.2f}x the log "
          f"(loop {res.metadata['loop']}, wall {res.metadata['wall_time_s']:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
