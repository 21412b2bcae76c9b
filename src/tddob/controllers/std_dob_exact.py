"""ORACLE: the STD DOB of eq. (17)-(18) with the exact inertia, M̂ replaced by M(q).

    tau(t) = K M(q(t)) Ū_s(t) + tau(t - T),   Ū_s = Kd ė + Kp e

The paper's Fig. 9 run ("exact inertia model in (23) is assumed, M = M̂"). This is the
second labelled oracle of the package: it is given the Robot on purpose and evaluates
M(q) (CRBA, ``robot.mass_matrix``) at the configuration of the *measured* joint
coordinates every step. A real controller does not have M(q); use it only to reproduce
that figure. Everything else (K, K_side, the damping option, tau(t - T) = the applied
torque) is as in :mod:`tddob.controllers.std_dob`. A batch loops over the arms.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from tddob import _validate as val
from tddob.controllers import _common as cm
from tddob.controllers.base import Measurement
from tddob.controllers.std_dob import PAPER_EQ as STD_EQ
from tddob.controllers.std_dob import STDDOB, _check_std_options, std_dob_gain
from tddob.errors import ShapeError

if TYPE_CHECKING:
    from tddob.robot import Robot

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
        nv = val.positive_int("nv", self.nv)
        Kp, Kd = cm.check_gains(self.Kp, self.Kd, nv)
        s = object.__setattr__
        s(self, "nv", nv)
        s(self, "T", val.positive_scalar("T", self.T))
        s(self, "Kp", Kp)
        s(self, "Kd", Kd)
        s(self, "tau_limit", cm.check_tau_limit(self.tau_limit, nv))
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


class STDDOBExact(STDDOB):
    """ORACLE STD DOB with M(q) (Fig. 9). Given the Robot; see the module docstring."""

    name = "stddob_exact"

    def __init__(self, spec: STDDOBExactSpec, robot: Robot) -> None:
        cm.check_robot(robot, spec.nv)
        self.spec = spec  # type: ignore[assignment]
        self.nv = spec.nv
        self.robot = robot
        self._B = None
        self._apply = cm.apply_gain  # M(q) changes every step: (B, k, nv) for a batch
        self._damped = bool(np.any(spec.D > 0))
        self._D = np.array(spec.D)
        self._sat = cm.Saturation(spec.tau_limit) if spec.tau_limit is not None else None
        self._phase = 0

    def reset(self, q0: np.ndarray, v0: np.ndarray) -> None:
        q0, v0 = np.asarray(q0), np.asarray(v0)
        shape = cm.check_state_shape("q0", q0, self.nv, None)
        if np.shape(v0) != shape:
            raise ShapeError(f"v0: expected shape {shape} (like q0), got {np.shape(v0)}")
        self._alloc(shape)
        self._phase = 1

    def M_at(self, theta: np.ndarray) -> np.ndarray:
        """M(q) (..., nv, nv) at joint coordinates theta (..., nv)."""
        r = self.robot
        if theta.ndim == 1:
            return r.mass_matrix(r.configuration(theta))
        return np.stack([r.mass_matrix(r.configuration(th)) for th in theta])

    def _gain(self, measurement: Measurement) -> np.ndarray:
        s = self.spec
        M = self.M_at(np.asarray(measurement.q))
        return cm.transpose_gain(std_dob_gain(M, s.Kp, s.Kd, s.K, s.D, s.K_side))
