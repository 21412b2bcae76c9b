"""ORACLE baseline: computed torque with the robot's true dynamics (no paper equation).

    tau = M(q) (q̈_d + Kd ė + Kp e) + h(q, v),   e = q_d - q

evaluated by RNEA (``robot.inverse_dynamics(q, v, Ū)`` = M(q) Ū + h(q, v)) at the
configuration of the measured joint coordinates. This controller is given the Robot on
purpose -- it is the labelled oracle the realisable controllers are compared with: with
exact measurements and no friction or external disturbance the error dynamics are
ë + Kd ė + Kp e = 0 between samples up to the zero-order hold. A batch loops over arms.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from tddob.controllers import _common as cm
from tddob.controllers.base import AccelerationInput, Measurement, ReferenceSample
from tddob.errors import ShapeError

if TYPE_CHECKING:
    from tddob.model.robot import Robot

__all__ = ["ComputedTorqueSpec", "ComputedTorque", "outer_loop"]

PAPER_EQ = "none (oracle baseline: M(q) Ū + h(q, v), Ū of eq. 15)"
ORACLE_NOTE = "oracle: uses the robot's true M(q) and h(q, v) (not realisable)"


def outer_loop(q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray, q: np.ndarray,
               v: np.ndarray, Kp: np.ndarray, Kd: np.ndarray, out: np.ndarray | None = None
               ) -> np.ndarray:
    """Ū = q̈_d + Kd (v_d - v) + Kp (q_d - q), (..., nv) [rad/s^2] (in ``out`` if given)."""
    if out is None:
        out = np.empty(np.broadcast_shapes(np.shape(q), np.shape(q_d)))
    np.subtract(q_d, q, out=out)
    out *= Kp
    out += a_d
    out += Kd * (v_d - v)
    return out


@dataclass(frozen=True, eq=False)
class ComputedTorqueSpec:
    """Gains and limits of the computed-torque oracle (it needs no M̂).

    Attributes:
        nv: number of joints.  T: sampling time [s] (recorded).
        Kp: scalar or (nv,) [1/s^2], > 0.  Kd: scalar or (nv,) [1/s], >= 0.
        tau_limit: None or scalar/(nv,) |tau| bound [N m] the controller saturates to.
        robot_name: recorded for ``to_dict`` (the Robot itself is given to the controller).
    """

    nv: int
    T: float
    Kp: Any
    Kd: Any
    tau_limit: Any = None
    robot_name: str = ""

    name = "ct"

    def __post_init__(self) -> None:
        cm.init_common(self, with_Mhat=False)  # the oracle uses M(q), not M̂
        object.__setattr__(self, "robot_name", str(self.robot_name))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"name": self.name, "paper_eq": PAPER_EQ, "oracle": ORACLE_NOTE,
                "robot": self.robot_name, "nv": self.nv, "T": self.T,
                "Kp": cm.array_to_list(self.Kp), "Kd": cm.array_to_list(self.Kd),
                "tau_limit": cm.array_to_list(self.tau_limit)}


class ComputedTorque:
    """ORACLE computed torque. Given the Robot; see the module docstring."""

    acceleration: AccelerationInput = None
    ideal_gain = None
    disturbance_estimate = None
    name = "ct"

    def __init__(self, spec: ComputedTorqueSpec, robot: Robot) -> None:
        cm.check_robot(robot, spec.nv)
        self.spec = spec
        self.nv = spec.nv
        self.robot = robot
        self._sat = cm.Saturation(spec.tau_limit) if spec.tau_limit is not None else None
        self._ready = False

    def reset(self, q0: np.ndarray, v0: np.ndarray) -> None:
        q0, v0 = np.asarray(q0), np.asarray(v0)
        shape = cm.check_state_shape("q0", q0, self.nv, None)
        if v0.shape != shape:
            raise ShapeError(f"v0: expected shape {shape} (like q0), got {v0.shape}")
        self._U = np.zeros(shape)
        self._tau = np.zeros(shape)
        self._ready = True

    def step(self, measurement: Measurement, reference: ReferenceSample) -> np.ndarray:
        if not self._ready:
            raise cm.not_ready(0, self.name)
        r, m, s, rb = reference, measurement, self.spec, self.robot
        U = outer_loop(r.q, r.v, r.a, m.q, m.v, s.Kp, s.Kd, out=self._U)
        q, v = np.asarray(m.q), np.asarray(m.v)
        if q.ndim == 1:
            self._tau[...] = rb.inverse_dynamics(rb.configuration(q), v, U)
        else:
            for b in range(q.shape[0]):
                self._tau[b] = rb.inverse_dynamics(rb.configuration(q[b]), v[b], U[b])
        if self._sat is not None:
            self._sat(self._tau)
        return self._tau

    def commit(self, tau_applied: np.ndarray) -> None:
        """Computed torque keeps no torque history: nothing to record."""
