"""Golden vectors: the inputs and outputs of a tddob run of the exported law.

The Python controller of the exported law (:class:`~tddob.export.law.ExportedLaw`) runs on
the reference loop against the scenario's plant, wrapped by a recorder that keeps what it
was given and what it gave at every sampling instant. ``NAME_golden.csv`` holds one row
per instant k (header line first, every number ``%.17g``):

    k, t, q0[j]..., v0[j]..., q_d[j]..., v_d[j]..., a_d[j]..., q[j]..., v[j]..., a[j]...,
    tau[j]..., tau_applied[j]..., d_hat[j]...

(j over the joints, nv order; q0, v0: the reset, the same on every row so that each row
stands alone; q, v, a: the *measured* signals the law read (a = 0 when the law reads no
acceleration); tau: the command after the law's saturation; tau_applied: the torque the
drive applied and the law recorded (= tau unless the scenario's interface has a rate limit
or missed cycles); d_hat: the law's estimate, 0 without one). A port replays it:
``init(q0, v0)``, then per row the command on the row's inputs (compared with tau and
d_hat) and the commit of the row's tau_applied, so that each row checks one sampling
instant and rounding differences do not accumulate in the law's state
(``NAME_golden_test.c`` does this);
``NAME_golden.json`` describes the file.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tddob.controllers.linear import SIGNALS
from tddob.export.law import ExportedLaw

__all__ = ["GoldenRun", "record", "golden_columns", "render_csv", "parse_csv", "FORMAT"]

FORMAT = "tddob golden vectors 1"


class _Recorder:
    """The controller protocol around a controller, keeping every step's inputs and outputs."""

    def __init__(self, inner: Any, rows: int) -> None:
        self.inner = inner
        self.nv = inner.nv
        self.acceleration = inner.acceleration
        self.spec = getattr(inner, "spec", None)
        self.name = getattr(inner, "name", "law")
        n = self.nv
        self.data = np.zeros((rows, 2 + 11 * n))  # see golden_columns
        self.k = 0
        self.rows = rows
        self.q0 = np.zeros(n)
        self.v0 = np.zeros(n)

    @property
    def ideal_gain(self) -> Any:
        return None

    @property
    def disturbance_estimate(self) -> Any:
        return self.inner.disturbance_estimate

    def reset(self, q0: np.ndarray, v0: np.ndarray) -> None:
        self.q0[:], self.v0[:] = q0, v0
        self.k = 0
        self.inner.reset(q0, v0)

    def step(self, m: Any, r: Any) -> np.ndarray:
        tau = self.inner.step(m, r)
        if self.k < self.rows:
            n = self.nv
            row = self.data[self.k]
            row[0], row[1] = self.k, m.t
            sig = (self.q0, self.v0, r.q, r.v, r.a, m.q, m.v,
                   m.a if self.acceleration == "sensor" else np.zeros(n))
            for i, x in enumerate(sig):
                row[2 + i * n:2 + (i + 1) * n] = x
            row[2 + 8 * n:2 + 9 * n] = tau
        return tau

    def commit(self, tau_applied: np.ndarray) -> None:
        self.inner.commit(tau_applied)
        if self.k < self.rows:
            n = self.nv
            row = self.data[self.k]
            row[2 + 9 * n:2 + 10 * n] = tau_applied
            dh = self.inner.disturbance_estimate
            row[2 + 10 * n:] = 0.0 if dh is None else dh
        self.k += 1


def golden_columns(joint_names: tuple[str, ...] | list[str]) -> list[str]:
    blocks = ("q0", "v0", *SIGNALS, "tau", "tau_applied", "d_hat")
    return ["k", "t"] + [f"{b}[{j}]" for b in blocks for j in joint_names]


class GoldenRun:
    """The recorded rows (rows, 2 + 11 nv), the reset, the run's message."""

    def __init__(self, data: np.ndarray, q0: np.ndarray, v0: np.ndarray, message: str,
                 success: bool) -> None:
        self.data, self.q0, self.v0, self.message, self.success = data, q0, v0, message, success

    def __len__(self) -> int:
        return int(self.data.shape[0])

    def saturated_rows(self, tau_limit: np.ndarray | None, nv: int) -> int:
        """Instants at which some joint's command sits at its limit."""
        if tau_limit is None:
            return 0
        tau = self.data[:, 2 + 8 * nv:2 + 9 * nv]
        return int(np.sum(np.any(np.abs(tau) >= tau_limit, axis=1)))

    def drive_rows(self, nv: int) -> int:
        """Instants at which the drive applied other than the command (a rate limit, a
        missed cycle)."""
        tau = self.data[:, 2 + 8 * nv:2 + 9 * nv]
        app = self.data[:, 2 + 9 * nv:2 + 10 * nv]
        return int(np.sum(np.any(tau != app, axis=1)))


def record(ex: ExportedLaw, built: Any, steps: int) -> GoldenRun:
    """Run the exported law's Python controller on the scenario (``built``:
    :meth:`Scenario.build`'s objects; reference loop) for ``steps`` instants."""
    from tddob.export.compare import loop_kwargs
    from tddob.loop import simulate

    rec = _Recorder(ex.controller, steps)
    res = simulate(built.plant, rec, built.reference, **loop_kwargs(built, steps))
    rows = min(rec.k, steps)
    return GoldenRun(rec.data[:rows].copy(), rec.q0.copy(), rec.v0.copy(), res.message,
                     res.success)


def render_csv(run: GoldenRun, joint_names: tuple[str, ...]) -> str:
    lines = [",".join(golden_columns(joint_names))]
    for row in run.data:
        lines.append(",".join([f"{int(row[0])}"] + [f"{v:.17g}" for v in row[1:]]))
    return "\n".join(lines) + "\n"


def parse_csv(text: str) -> tuple[list[str], np.ndarray]:
    """(columns, rows) of a golden CSV (the inverse of :func:`render_csv`)."""
    lines = text.strip().splitlines()
    cols = lines[0].split(",")
    data = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    return cols, data.reshape(len(lines) - 1, len(cols))
