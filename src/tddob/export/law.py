"""What is exported: one controller's :class:`~tddob.controllers.linear.LinearLaw`, with the
saturation it will really see, and the plain parameters that describe it.

A law is exportable when its controller holds one arm's ``LinearLaw`` (``controller.law``)
and reads only what a real controller measures: the oracles (``ct``, ``stddob_exact``) need
M(q) at run time and the TD DOB's ``accel="ideal"`` is an algebraic loop closed with the
plant's own dynamics; each is refused in one line.

The saturation of the exported law is the tighter of the controller's own bound and the
plant's torque limit (the URDF's effort limits unless the scenario turns them off): the
drive clips the command to its limit, and the law's delayed-torque state must hold what
was applied, so the exported step saturates to that limit itself
(clip(clip(y, L_c), L_p) = clip(y, min(L_c, L_p)) exactly, so a tddob run of the Python
controller and of the exported law apply the same torques).

Where the plant's drive limits the torque rate (``Interface.tau_rate_limit``, libfranka's
1000 N m/s), the exported law limits its own command the same way, after the saturation,
against the torque applied over the previous period (0 before the run), as libfranka's
``limitRate`` does on the client side: the drive then never clips, the law's delayed
torque stays the applied one even where ``NAME_step`` commits its own command, and a
Franka never sees a rate it would reject. The Python controller of the exported law
(:class:`ExportedController`) does the same, so both still apply the same torques.
"""

from __future__ import annotations

import dataclasses
import keyword
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from tddob.controllers.linear import LinearController, LinearLaw
from tddob.errors import ConfigError

__all__ = ["ExportedLaw", "ExportedController", "exported_law", "check_name", "C_KEYWORDS",
           "IDEAL_REFUSAL"]

#: C99's keywords (an exported name must not be one)
C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto "
    "if inline int long register restrict return short signed sizeof static struct switch "
    "typedef union unsigned void volatile while _Bool _Complex _Imaginary".split())
IDEAL_REFUSAL = ("controller: '{name}' with accel='ideal' is an idealisation (the acceleration "
                 "tau(t) itself produces, closed with the plant's own dynamics) and cannot be "
                 "exported; use accel=sensor or accel=estimated")
_IDENT = re.compile(r"[a-z][a-z0-9_]*\Z")


def check_name(name: Any) -> str:
    """``name``: the prefix of every exported symbol and of the ROS 2 package
    ``NAME_controller``: a C identifier that is also a valid ROS 2 package name (REP 144:
    lower-case letters, digits and '_', starting with a letter, no '__', not ending in
    '_'), not a C or Python keyword, at most 40 characters."""
    if (not isinstance(name, str) or not _IDENT.match(name) or "__" in name
            or name.endswith("_") or name in C_KEYWORDS or keyword.iskeyword(name)
            or len(name) > 40):
        raise ConfigError(f"name: expected a lower-case C identifier of at most 40 characters "
                          f"(letters, digits and single '_', starting with a letter, not a "
                          f"keyword: it also names the ROS 2 package NAME_controller), got "
                          f"{name!r}")
    return name


class ExportedController(LinearController):
    """The exported law in Python: the LinearLaw's step and commit, and the rate limit of
    the command (``rate_step`` [N m] per period, (nv,); None: none) against the torque
    committed last. Runs on the reference loop only (``law`` does not hold the rate limit:
    the fused loop would leave it out)."""

    def __init__(self, spec: Any, law: LinearLaw, rate_step: np.ndarray | None,
                 name: str) -> None:
        super().__init__(spec, law)
        self.name = name
        self.rate_step = rate_step
        self._prev = np.zeros(law.nv)

    def reset(self, q0: np.ndarray, v0: np.ndarray) -> None:
        super().reset(q0, v0)
        self._prev = np.zeros(np.shape(q0))

    def step(self, measurement: Any, reference: Any) -> np.ndarray:
        tau = super().step(measurement, reference)
        if self.rate_step is not None:
            np.clip(tau, self._prev - self.rate_step, self._prev + self.rate_step, out=tau)
        return tau

    def commit(self, tau_applied: np.ndarray) -> None:
        super().commit(tau_applied)
        self._prev[...] = tau_applied


@dataclass(frozen=True, eq=False)
class ExportedLaw:
    """One law ready to be written out.

    Attributes:
        law: the LinearLaw, its ``tau_limit`` the effective saturation (None: none).
        rate_step: the rate limit per period [N m] (nv,) (inf: none), or None.
        controller: a Python controller of exactly this law (:class:`ExportedController`;
            the golden run steps it).
        name: the controller's registry name (``"stddob"``).
        label: the controller in the one spelling (``"stddob:K=2,D=10"``).
        joint_names: (nv) from the URDF, nv order.
        params: the spec's parameters (``spec.to_dict()``), ``tau_limit`` replaced by the
            effective one; ``controller_tau_limit`` / ``plant_tau_limit`` say where it came from.
        robot: the robot's name; scenario: the scenario's dict (or None).
    """

    law: LinearLaw
    rate_step: np.ndarray | None
    controller: Any
    name: str
    label: str
    joint_names: tuple[str, ...]
    params: dict[str, Any]
    robot: str
    scenario: dict[str, Any] | None

    @property
    def nv(self) -> int:
        return self.law.nv

    @property
    def uses_acceleration(self) -> bool:
        return self.law.acceleration == "sensor"


def _limit(x: Any, nv: int) -> np.ndarray:
    return np.full(nv, np.inf) if x is None else np.asarray(x, dtype=float) * np.ones(nv)


def exported_law(controller: Any, *, joint_names: list[str] | tuple[str, ...],
                 plant_tau_limit: Any = None, plant_tau_rate_limit: Any = None,
                 robot: str = "", label: str | None = None,
                 scenario: dict[str, Any] | None = None) -> ExportedLaw:
    """The exportable form of ``controller`` (see the module docstring).

    Args:
        controller: a built controller (``tddob.build(...)``, ``Scenario.build().controller``).
        joint_names: the arm's joints, nv order.
        plant_tau_limit: the plant's |tau| limit (nv,) [N m] (inf = none) or None.
        plant_tau_rate_limit: the drive's torque-rate limit (nv,) [N m/s] or None.
        robot, label, scenario: recorded in the outputs.

    Raises:
        ConfigError: an oracle, the idealised acceleration, a law per arm, or joint names
            that do not match nv.
    """
    from tddob.controllers import CONTROLLERS

    name = str(getattr(controller, "name", type(controller).__name__))
    info = CONTROLLERS.get(name)
    if info is not None and info.needs_robot:
        raise ConfigError(f"controller: {name!r} is an oracle that needs M(q) at run time; "
                          "only laws with a constant M̂ (pd, tddob, stddob, dob or a "
                          "registered LinearLaw) can be exported")
    law = getattr(controller, "law", None)
    if not isinstance(law, LinearLaw):
        raise ConfigError(f"controller: {name!r} has no LinearLaw (controller.law) to export; "
                          "only laws with a constant M̂ (pd, tddob, stddob, dob or a "
                          "registered LinearLaw) can be exported")
    if law.batch is not None:
        raise ConfigError(f"controller: expected one arm's law, got M̂ per arm (B = {law.batch})")
    if law.acceleration == "ideal":
        raise ConfigError(IDEAL_REFUSAL.format(name=name))
    nv = law.nv
    names = tuple(str(j) for j in joint_names)
    if len(names) != nv:
        raise ConfigError(f"joint_names: expected {nv} names, got {len(names)}")
    own = _limit(law.tau_limit, nv)
    plant = _limit(plant_tau_limit, nv)
    eff = np.minimum(own, plant)
    tau_limit = None if np.all(np.isinf(eff)) else eff
    if tau_limit is not None:
        tau_limit.setflags(write=False)
    law = dataclasses.replace(law, tau_limit=tau_limit)
    rate = None if plant_tau_rate_limit is None else _limit(plant_tau_rate_limit, nv)
    rate_step = None if rate is None or np.all(np.isinf(rate)) else rate * law.T
    spec = getattr(controller, "spec", None)
    ctrl = ExportedController(spec, law, rate_step, name)
    params: dict[str, Any] = dict(spec.to_dict()) if spec is not None and hasattr(
        spec, "to_dict") else {}
    params.update(tau_limit=eff.tolist(), controller_tau_limit=own.tolist(),
                  plant_tau_limit=plant.tolist())
    if rate_step is not None:
        params["tau_rate_limit"] = (rate_step / law.T).tolist()
    return ExportedLaw(law, rate_step, ctrl, name, label or name, names, params, robot,
                       scenario)
