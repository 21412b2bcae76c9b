"""Controllers: one file each, all behind the information barrier of ``base``.

``build(name, ...)`` constructs a controller by name (the CLI and sweeps use it);
``CONTROLLERS`` describes each one (parameters and defaults) for ``tddob controllers``.

========================  ===============================================  ==========
name                      law                                              needs Robot
========================  ===============================================  ==========
``pd``                    M̂ (Kd ė + Kp e) [+ M̂ q̈_d], eq. (4)-(5)           no
``ct``                    ORACLE M(q) Ū + h(q, v)                           yes
``tddob``                 M̂ Ū + tau(t-T) - M̂ q̈, eq. (14)-(15)              no
``stddob``                K M̂ Ū_s + tau(t-T), eq. (17)-(18)                 no
``stddob_exact``          ORACLE K M(q) Ū_s + tau(t-T) (Fig. 9)             yes
``dob``                   M̂ Ū + d̂, d̂ = Q(s)[tau - M̂ s v] (Ohnishi)          no
========================  ===============================================  ==========

No module here imports ``tddob.robot`` at run time: the two oracles are *given* a Robot.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from tddob.controllers import computed_torque, ohnishi_dob, pd, std_dob, std_dob_exact, td_dob
from tddob.controllers.base import Controller, Measurement, ReferenceSample
from tddob.controllers.computed_torque import ComputedTorque, ComputedTorqueSpec
from tddob.controllers.ohnishi_dob import OhnishiDOB, OhnishiDOBSpec
from tddob.controllers.pd import PD, PDSpec
from tddob.controllers.std_dob import STDDOB, STDDOBSpec
from tddob.controllers.std_dob_exact import STDDOBExact, STDDOBExactSpec
from tddob.controllers.td_dob import TDDOB, TDDOBSpec
from tddob.errors import ConfigError, UnknownNameError, closest_first

if TYPE_CHECKING:
    from tddob.robot import Robot

__all__ = [
    "Controller", "Measurement", "ReferenceSample",
    "ControllerInfo", "CONTROLLERS", "build", "controller_names",
    "PD", "PDSpec", "ComputedTorque", "ComputedTorqueSpec", "TDDOB", "TDDOBSpec",
    "STDDOB", "STDDOBSpec", "STDDOBExact", "STDDOBExactSpec", "OhnishiDOB", "OhnishiDOBSpec",
]


@dataclass(frozen=True)
class ControllerInfo:
    """One registry entry.

    Attributes:
        name: registry key.  description: one line.
        needs_robot: True for the two oracles (given the Robot on purpose).
        params: controller-specific parameters (beyond nv, Mhat, T, Kp, Kd, tau_limit)
            and their defaults.
        paper_eq: the equation of the paper it implements.
    """

    name: str
    description: str
    needs_robot: bool
    params: dict[str, Any] = field(default_factory=dict)
    paper_eq: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"name": self.name, "description": self.description,
                "needs_robot": self.needs_robot, "params": dict(self.params),
                "paper_eq": self.paper_eq}


CONTROLLERS: dict[str, ControllerInfo] = {
    "pd": ControllerInfo(
        "pd", "PD through the constant M̂, uncompensated (Fig. 7)", False,
        {"feedforward": False}, pd.PAPER_EQ),
    "ct": ControllerInfo(
        "ct", "ORACLE computed torque with the true M(q), h(q, v) (ignores Mhat)", True,
        {}, computed_torque.PAPER_EQ),
    "tddob": ControllerInfo(
        "tddob", "TD DOB scheme 1; accel: sensor | estimated | ideal (an idealisation)", False,
        {"accel": "sensor", "estimator": "velocity", "accel_cutoff": 200.0}, td_dob.PAPER_EQ),
    "stddob": ControllerInfo(
        "stddob", "STD DOB schemes 2-3 (no acceleration); D: damping, not in the paper", False,
        {"K": 1.0, "D": 0.0, "K_side": "left"}, std_dob.PAPER_EQ),
    "stddob_exact": ControllerInfo(
        "stddob_exact", "ORACLE STD DOB with M(q) at the measured q (Fig. 9; ignores Mhat)",
        True, {"K": 1.0, "D": 0.0, "K_side": "left"}, std_dob_exact.PAPER_EQ),
    "dob": ControllerInfo(
        "dob", "Ohnishi DOB, velocity form, first-order Q-filter cutoff g [rad/s]", False,
        {"g": 100.0}, ohnishi_dob.PAPER_EQ),
}


def controller_names() -> list[str]:
    """The registry keys, in registry order."""
    return list(CONTROLLERS)


def build(name: str, *, nv: int, Mhat: Any = None, T: float, Kp: Any, Kd: Any,
          tau_limit: Any = None, robot: Robot | None = None, **params: Any) -> Controller:
    """Construct a controller by registry name.

    Args:
        name: a key of ``CONTROLLERS``.
        nv: number of joints.
        Mhat: (nv, nv) SPD or (B, nv, nv) [kg m^2]; required except by the oracles ``ct``
            and ``stddob_exact``, which ignore it.
        T: sampling time [s].  Kp, Kd: scalars or (nv,).
        tau_limit: None or the controller's own |tau| bound (scalar or (nv,)) [N m].
        robot: the Robot, for the oracles only (refused by the others: the barrier).
        **params: the controller's own parameters (see ``CONTROLLERS[name].params``).

    Raises:
        UnknownNameError: unknown name.  ConfigError: missing/unknown/invalid parameter.
    """
    info = CONTROLLERS.get(name)
    if info is None:
        raise UnknownNameError(f"controller: unknown name {name!r}; controllers (closest "
                               f"first): {', '.join(closest_first(str(name), CONTROLLERS))}")
    unknown = sorted(set(params) - set(info.params))
    if unknown:
        valid = ", ".join(info.params) or "none"
        raise ConfigError(f"{unknown[0]}: not a parameter of controller {name!r}; "
                          f"its parameters: {valid}")
    common = {"nv": nv, "T": T, "Kp": Kp, "Kd": Kd, "tau_limit": tau_limit}
    if info.needs_robot:
        if robot is None:
            raise ConfigError(f"robot: controller {name!r} is an oracle and needs the Robot, "
                              "got None")
        rn = getattr(robot, "name", "")
        if name == "ct":
            return ComputedTorque(ComputedTorqueSpec(**common, robot_name=rn), robot)
        return STDDOBExact(STDDOBExactSpec(**common, **params, robot_name=rn), robot)
    if robot is not None:
        raise ConfigError(f"robot: controller {name!r} must not see the Robot (only the "
                          "oracles ct and stddob_exact take one); pass Mhat instead")
    if Mhat is None:
        raise ConfigError(f"Mhat: controller {name!r} needs the constant inertia estimate "
                          "(nv, nv), got None")
    if name == "pd":
        return PD(PDSpec(**common, Mhat=Mhat, **params))
    if name == "tddob":
        return TDDOB(TDDOBSpec(**common, Mhat=Mhat, **params))
    if name == "stddob":
        return STDDOB(STDDOBSpec(**common, Mhat=Mhat, **params))
    return OhnishiDOB(OhnishiDOBSpec(**common, Mhat=Mhat, **params))
