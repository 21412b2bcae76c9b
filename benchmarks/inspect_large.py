"""``tddob inspect`` on large arms: ``python benchmarks/inspect_large.py [N ...]``.

Prints the wall time of ``inspect_robot`` on an N-joint revolute chain (default 20, 100
and 200 joints) and its ratio to the 20-joint one, measured in one run. The sampled
checks are bounded by ``tddob.model.inertia.sample_bound`` (100 configurations at 200 joints);
before that bound (and the shared M(q) factor) a 200-joint arm took minutes.
"""

from __future__ import annotations

import sys
import time


def main(sizes: list[int]) -> None:
    from tddob.benchmark import spatial_arm_urdf
    from tddob.model.inertia import inspect_robot
    from tddob.model.robot import Robot

    base = None
    for n in sizes:
        t0 = time.perf_counter()
        robot = Robot.from_urdf(spatial_arm_urdf(n))
        t1 = time.perf_counter()
        info = inspect_robot(robot)
        t2 = time.perf_counter()
        base = base or (t2 - t0)
        n_samples = info["extractors"]["constant_part"]["tde"]["n"]
        print(f"{n:4d} joints: load {t1 - t0:6.2f} s, inspect {t2 - t1:6.2f} s "
              f"({n_samples} samples per M̂), total x{(t2 - t0) / base:.1f} of the first")


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [20, 100, 200])
