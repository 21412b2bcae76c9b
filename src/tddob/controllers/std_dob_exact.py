"""ORACLE: the STD DOB of eq. (17)-(18) with the exact inertia, M̂ replaced by M(q).

    tau(t) = K M(q(t)) Ū_s(t) + tau(t - T),   Ū_s = Kd ė + Kp e

The paper's Fig. 9 run ("exact inertia model in (23) is assumed, M = M̂"). This is the
second labelled oracle of the package: it is given the Robot on purpose and evaluates
M(q) (CRBA, ``robot.mass_matrix``) at the configuration of the *measured* joint
coordinates every step (``pin.crba`` on the Robot's model with the oracle's own data:
the validating Robot API costs more than the law). A real controller does not have M(q);
use it only to reproduce that figure. Everything else (K, K_side, the damping option,
tau(t - T) = the applied torque) is as in :mod:`tddob.controllers.std_dob`. A batch loops
over the arms.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from tddob.controllers import _common as cm
from tddob.controllers.base import AccelerationInput, Measurement, ReferenceSample
from tddob.controllers.std_dob import PAPER_EQ as STD_EQ
from tddob.controllers.std_dob import _check_std_options, std_dob_torque
from tddob.errors import ShapeError

if TYPE_CHECKING:
    from tddob.model.robot import Robot

__all__ = ["STDDOBExactSpec", "STDDOBExact"]

PAPER_EQ = STD_EQ + " with M̂ = M(q) (Fig. 9)"
ORACLE_NOTE = "oracle: uses the true M(q) of the robot at the measured q (not realisable)"


@dataclass(frozen=True, eq=False)
class STDDOBExactSpec:
    """The STD DOB options without M̂ (it is M(q)); see :class:`~.std_dob.STDDOBSpec`.

    Attributes:
        nv, T, Kp, Kd, tau_limit, K, D, K_side: as for the STD DOB.
        robot_name: recorded for ``to_dict`` (the Robot itself is given to the controller).
    """

    nv: int
    T: float
    Kp: Any
    Kd: Any
    tau_limit: Any = None
    K: Any = 1.0
    D: Any = 0.0
    K_side: str = "left"
    robot_name: str = ""

    name = "stddob_exact"

    def __post_init__(self) -> None:
        nv = cm.init_common(self, with_Mhat=False)  # the oracles use M(q), not M̂
        s = object.__setattr__
        _check_std_options(self, nv)
        s(self, "robot_name", str(self.robot_name))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"name": self.name, "paper_eq": PAPER_EQ, "oracle": ORACLE_NOTE,
                "robot": self.robot_name, "nv": self.nv, "T": self.T,
                "Kp": cm.array_to_list(self.Kp), "Kd": cm.array_to_list(self.Kd),
                "tau_limit": cm.array_to_list(self.tau_limit), "K": cm.array_to_list(self.K),
                "D": cm.array_to_list(self.D), "K_side": self.K_side,
                "damping_not_in_paper": bool(np.any(self.D > 0))}


class STDDOBExact:
    """ORACLE STD DOB with M(q) (Fig. 9). Given the Robot; see the module docstring."""

    acceleration: AccelerationInput = None
    ideal_gain = None
    name = "stddob_exact"

    def __init__(self, spec: STDDOBExactSpec, robot: Robot) -> None:
        cm.check_robot(robot, spec.nv)
        # the oracle is given a Robot, so Pinocchio is loaded already; imported here so
        # that importing this module stays free of it (see controllers/__init__)
        import pinocchio as pin

        self.spec = spec
        self.nv = spec.nv
        self.robot = robot
        self._D = np.array(spec.D)
        self._sat = cm.Saturation(spec.tau_limit) if spec.tau_limit is not None else None
        self._phase = 0
        self._crba = pin.crba
        self._model = robot.model
        self._data = robot.model.createData()  # our own: robot.data may be in use elsewhere
        self._vector_space = robot.nq == robot.nv

    @property
    def disturbance_estimate(self) -> np.ndarray | None:
        """The accumulated term s(t - T) that entered the last step [N m]."""
        return self._s_used if self._phase else None

    @property
    def accumulator(self) -> np.ndarray | None:
        """s(t - T) for the next step: tau_applied + D q̇ of the last commit [N m]."""
        return self._s_prev if self._phase else None

    def reset(self, q0: np.ndarray, v0: np.ndarray) -> None:
        q0, v0 = np.asarray(q0), np.asarray(v0)
        shape = cm.check_state_shape("q0", q0, self.nv, None)
        if np.shape(v0) != shape:
            raise ShapeError(f"v0: expected shape {shape} (like q0), got {np.shape(v0)}")
        self._s_prev = np.zeros(shape)
        self._s_used = np.zeros(shape)
        self._v_used = np.zeros(shape)
        self._phase = 1

    def M_at(self, theta: np.ndarray) -> np.ndarray:
        """M(q) (..., nv, nv) at joint coordinates theta (..., nv) (CRBA, symmetrised)."""
        theta = np.asarray(theta, dtype=np.float64)
        if theta.ndim == 1:
            return self._M(theta)
        return np.stack([self._M(th) for th in theta])

    def _M(self, theta: np.ndarray) -> np.ndarray:
        q = theta if self._vector_space else self.robot.configuration(theta)
        M = self._crba(self._model, self._data, q)
        Ms = np.triu(M)
        Ms += np.triu(M, 1).T
        return Ms

    def step(self, measurement: Measurement, reference: ReferenceSample) -> np.ndarray:
        if self._phase != 1:
            raise cm.not_ready(self._phase, self.name)
        m, r, s = measurement, reference, self.spec
        np.copyto(self._s_used, self._s_prev)
        np.copyto(self._v_used, m.v)
        tau, _ = std_dob_torque(r.q, r.v, m.q, m.v, self._s_prev, self.M_at(m.q), s.Kp, s.Kd,
                                s.K, s.D, s.K_side)
        if self._sat is not None:
            self._sat(tau)
        self._phase = 2
        return tau

    def commit(self, tau_applied: np.ndarray) -> None:
        """s(t - T) of the next step = tau_applied + D q̇ (the damping is not accumulated)."""
        np.multiply(self._D, self._v_used, out=self._s_prev)
        self._s_prev += tau_applied
        self._phase = 1
