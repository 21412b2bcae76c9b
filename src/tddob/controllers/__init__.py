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

No module here imports ``tddob.model.robot`` at run time: the two oracles are *given* a Robot.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from tddob.controllers import computed_torque, ohnishi_dob, pd, std_dob, std_dob_exact, td_dob
from tddob.controllers.base import Controller, Measurement, ReferenceSample
from tddob.controllers.computed_torque import ComputedTorque, ComputedTorqueSpec
from tddob.controllers.linear import SIGNALS, LawBuilder, LinearController, LinearLaw
from tddob.controllers.ohnishi_dob import OhnishiDOB, OhnishiDOBSpec
from tddob.controllers.pd import PD, PDSpec
from tddob.controllers.std_dob import STDDOB, STDDOBSpec
from tddob.controllers.std_dob_exact import STDDOBExact, STDDOBExactSpec
from tddob.controllers.td_dob import TDDOB, TDDOBSpec
from tddob.errors import ConfigError, UnknownNameError, closest_first

if TYPE_CHECKING:
    from tddob.model.robot import Robot

__all__ = [
    "Controller", "Measurement", "ReferenceSample",
    "ControllerInfo", "CONTROLLERS", "build", "controller_names",
    "PD", "PDSpec", "ComputedTorque", "ComputedTorqueSpec", "TDDOB", "TDDOBSpec",
    "STDDOB", "STDDOBSpec", "STDDOBExact", "STDDOBExactSpec", "OhnishiDOB", "OhnishiDOBSpec",
    "LinearLaw", "LawBuilder", "LinearController", "SIGNALS", "register", "linear_law",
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
        factory: ``factory(**kwargs) -> controller`` with ``nv, T, Kp, Kd, tau_limit``, the
            params and ``Mhat`` (or ``robot`` for an oracle).
        linearised: for an oracle, ``linearised(spec, M, Kg) -> LinearLaw``: its law
            linearised about a configuration with inertia M and gravity stiffness Kg (the
            analysis' closed loop); None for a law with a constant M̂ (its controller's
            ``law`` is exact).
    """

    name: str
    description: str
    needs_robot: bool
    params: dict[str, Any] = field(default_factory=dict)
    paper_eq: str = ""
    factory: Callable[..., Any] | None = field(default=None, compare=False, repr=False)
    linearised: Callable[..., LinearLaw] | None = field(default=None, compare=False,
                                                        repr=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"name": self.name, "description": self.description,
                "needs_robot": self.needs_robot, "params": dict(self.params),
                "paper_eq": self.paper_eq}


def _ct(**kw: Any) -> ComputedTorque:
    robot = kw.pop("robot")
    return ComputedTorque(ComputedTorqueSpec(**kw, robot_name=getattr(robot, "name", "")), robot)


def _stddob_exact(**kw: Any) -> STDDOBExact:
    robot = kw.pop("robot")
    return STDDOBExact(STDDOBExactSpec(**kw, robot_name=getattr(robot, "name", "")), robot)


def _ct_linearised(spec: Any, M: np.ndarray, Kg: np.ndarray) -> LinearLaw:
    """tau = M (q̈_d + Kd ė + Kp e) + h(q, v), h linearised about (q0, 0): G(q0) + Kg y."""
    A, B = M * spec.Kp[None, :], M * spec.Kd[None, :]
    b = LawBuilder(spec.nv, spec.T, ())
    b.y("tau", {"q_d": A, "v_d": B, "a_d": M, "q": -A + Kg, "v": -B})
    return b.build(name="ct")


def _stddob_exact_linearised(spec: Any, M: np.ndarray, Kg: np.ndarray) -> LinearLaw:
    return std_dob.std_dob_law(spec, Mhat=M)


#: the registry: adding a law is one file and one row here (or :func:`register`)
CONTROLLERS: dict[str, ControllerInfo] = {
    "pd": ControllerInfo(
        "pd", "PD through the constant M̂, uncompensated (Fig. 7)", False,
        {"feedforward": False}, pd.PAPER_EQ, lambda **kw: PD(PDSpec(**kw))),
    "ct": ControllerInfo(
        "ct", "ORACLE computed torque with the true M(q), h(q, v) (ignores Mhat)", True,
        {}, computed_torque.PAPER_EQ, _ct, _ct_linearised),
    "tddob": ControllerInfo(
        "tddob", "TD DOB scheme 1; accel: sensor | estimated | ideal (an idealisation)", False,
        {"accel": "sensor", "estimator": "velocity", "accel_cutoff": 200.0}, td_dob.PAPER_EQ,
        lambda **kw: TDDOB(TDDOBSpec(**kw))),
    "stddob": ControllerInfo(
        "stddob", "STD DOB schemes 2-3 (no acceleration); D: damping, not in the paper", False,
        {"K": 1.0, "D": 0.0, "K_side": "left", "anti_windup": "applied", "aw_gain": 0.5},
        std_dob.PAPER_EQ, lambda **kw: STDDOB(STDDOBSpec(**kw))),
    "stddob_exact": ControllerInfo(
        "stddob_exact", "ORACLE STD DOB with M(q) at the measured q (Fig. 9; ignores Mhat)",
        True, {"K": 1.0, "D": 0.0, "K_side": "left"}, std_dob_exact.PAPER_EQ, _stddob_exact,
        _stddob_exact_linearised),
    "dob": ControllerInfo(
        "dob", "Ohnishi DOB, velocity form, first-order Q-filter cutoff g [rad/s]", False,
        {"g": 100.0}, ohnishi_dob.PAPER_EQ, lambda **kw: OhnishiDOB(OhnishiDOBSpec(**kw))),
}


def register(info: ControllerInfo) -> None:
    """Add a controller to the registry (``build``, the CLI, sweeps and the analysis see it).

    Raises:
        ConfigError: the name is taken or the entry has no factory.
    """
    if not isinstance(info, ControllerInfo) or info.factory is None:
        raise ConfigError("info: expected a ControllerInfo with a factory")
    if info.name in CONTROLLERS:
        raise ConfigError(f"name: controller {info.name!r} is registered already")
    CONTROLLERS[info.name] = info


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
    assert info.factory is not None
    if info.needs_robot:
        if robot is None:
            raise ConfigError(f"robot: controller {name!r} is an oracle and needs the Robot, "
                              "got None")
        return info.factory(**common, **params, robot=robot)  # type: ignore[no-any-return]
    if robot is not None:
        raise ConfigError(f"robot: controller {name!r} must not see the Robot (only the "
                          "oracles ct and stddob_exact take one); pass Mhat instead")
    if Mhat is None:
        raise ConfigError(f"Mhat: controller {name!r} needs the constant inertia estimate "
                          "(nv, nv), got None")
    return info.factory(**common, Mhat=Mhat, **params)  # type: ignore[no-any-return]


def linear_law(name: str, *, nv: int, Mhat: Any = None, T: float, Kp: Any, Kd: Any,
               M: np.ndarray, Kg: np.ndarray, **params: Any) -> LinearLaw:
    """The law of controller ``name`` as the analysis closes it with a plant linearised
    about a configuration (inertia M, gravity stiffness Kg): the controller's own ``law``
    for a constant-M̂ law, the registry's ``linearised`` hook for an oracle.

    Raises:
        UnknownNameError / ConfigError: as :func:`build`; ConfigError: the controller has no
        linear law.
    """
    info = CONTROLLERS.get(name)
    if info is not None and info.linearised is not None:
        from tddob.controllers import _common as cm

        class _Spec:  # the validated fields an oracle's linearisation reads
            pass

        spec: Any = _Spec()
        spec.nv, spec.T, spec.name = nv, T, name
        spec.Kp, spec.Kd = cm.check_gains(Kp, Kd, nv)
        spec.tau_limit = None
        for key, default in info.params.items():
            setattr(spec, key, params.get(key, default))
        if hasattr(spec, "K"):
            std_dob._check_std_options(spec, nv)
        return info.linearised(spec, np.asarray(M, dtype=float), np.asarray(Kg, dtype=float))
    ctrl = build(name, nv=nv, Mhat=Mhat, T=T, Kp=Kp, Kd=Kd, **params)
    law = getattr(ctrl, "law", None)
    if not isinstance(law, LinearLaw):
        raise ConfigError(f"controller: {name!r} has no LinearLaw (controller.law) to analyse")
    return law
