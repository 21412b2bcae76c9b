"""PD control through the constant inertia estimate: the paper's eq. (4)-(5).

    tau = M̂ (Kd ė + Kp e)                 (eq. 4 with eq. 5; e = q_d - q, eq. 3)
    tau = M̂ (q̈_d + Kd ė + Kp e)           (``feedforward=True``, not in eq. 5)

The uncompensated baseline of the paper's Fig. 7: no disturbance estimate, so friction,
gravity, Coriolis terms and the inertia error all show up as tracking error (eq. 6).

Fast form: with z = [q_d, v_d, q, v (, a_d)] the law is tau = G z with
G = [M̂Kp, M̂Kd, -M̂Kp, -M̂Kd (, M̂)] (Kp, Kd diagonal).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tddob.controllers import _common as cm
from tddob.controllers.base import AccelerationInput, Measurement, ReferenceSample
from tddob.errors import ConfigError

__all__ = ["PDSpec", "PD", "pd_torque", "pd_gain"]

PAPER_EQ = "eq. (4)-(5)"


def pd_torque(q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray | None, q: np.ndarray,
              v: np.ndarray, Mhat: np.ndarray, Kp: np.ndarray, Kd: np.ndarray) -> np.ndarray:
    """Readable reference of the law: tau = M̂ (Kd ė + Kp e [+ q̈_d]).

    Args:
        q_d, v_d, q, v: (..., nv) [rad], [rad/s]; a_d: (..., nv) [rad/s^2] or None (no
            feed-forward).
        Mhat: (nv, nv) or (B, nv, nv) [kg m^2]; Kp, Kd: (nv,) [1/s^2], [1/s].

    Returns:
        tau: (..., nv) [N m].
    """
    U = Kd * (v_d - v) + Kp * (q_d - q)
    if a_d is not None:
        U = U + a_d
    return np.einsum("...ij,...j->...i", Mhat, U)


def pd_gain(Mhat: np.ndarray, Kp: np.ndarray, Kd: np.ndarray, feedforward: bool) -> np.ndarray:
    """G (..., nv, 4nv or 5nv) of tau = G [q_d, v_d, q, v (, a_d)]."""
    A, B = cm.Mhat_times_diag(Mhat, Kp), cm.Mhat_times_diag(Mhat, Kd)
    blocks = [A, B, -A, -B] + ([Mhat] if feedforward else [])
    return np.concatenate(blocks, axis=-1)


@dataclass(frozen=True, eq=False)
class PDSpec:
    """What the PD controller has.

    Attributes:
        nv: number of joints.
        Mhat: (nv, nv) SPD, or (B, nv, nv) one per arm [kg m^2].
        T: sampling time [s] (the law itself does not use it).
        Kp: scalar or (nv,) [1/s^2], > 0.  Kd: scalar or (nv,) [1/s], >= 0.
        tau_limit: None or scalar/(nv,) |tau| bound [N m] the controller saturates to.
        feedforward: add M̂ q̈_d (not in the paper's eq. 5).
    """

    nv: int
    Mhat: Any
    T: float
    Kp: Any
    Kd: Any
    tau_limit: Any = None
    feedforward: bool = False

    name = "pd"

    def __post_init__(self) -> None:
        cm.init_common(self)
        s = object.__setattr__
        if not isinstance(self.feedforward, (bool, np.bool_)):
            raise ConfigError(f"feedforward: expected True or False, got {self.feedforward!r}")
        s(self, "feedforward", bool(self.feedforward))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"name": self.name, "paper_eq": PAPER_EQ, "nv": self.nv,
                "Mhat": cm.array_to_list(self.Mhat), "T": self.T,
                "Kp": cm.array_to_list(self.Kp), "Kd": cm.array_to_list(self.Kd),
                "tau_limit": cm.array_to_list(self.tau_limit), "feedforward": self.feedforward}


class PD:
    """PD through M̂ (eq. 4-5). See :class:`~tddob.controllers.base.Controller`."""

    acceleration: AccelerationInput = None
    ideal_gain = None
    disturbance_estimate = None
    name = "pd"

    def __init__(self, spec: PDSpec) -> None:
        self.spec = spec
        self.nv = spec.nv
        self._Gt = cm.transpose_gain(pd_gain(spec.Mhat, spec.Kp, spec.Kd, spec.feedforward))
        self._B = cm.batch_of(spec.Mhat)
        self._apply = cm.gain_applier(self._Gt)
        self._sat = cm.Saturation(spec.tau_limit) if spec.tau_limit is not None else None
        self._ready = False

    def reset(self, q0: np.ndarray, v0: np.ndarray) -> None:
        shape = cm.check_state_shape("q0", np.asarray(q0), self.nv, self._B)
        cm.check_state_shape("v0", np.asarray(v0), self.nv, self._B)
        k = self._Gt.shape[-2]
        self._z = np.zeros(shape[:-1] + (k,))
        self._tau = np.zeros(shape)
        self._ready = True

    def step(self, measurement: Measurement, reference: ReferenceSample) -> np.ndarray:
        if not self._ready:
            raise cm.not_ready(0, self.name)
        r, m = reference, measurement
        if self.spec.feedforward:
            np.concatenate((r.q, r.v, m.q, m.v, r.a), axis=-1, out=self._z)
        else:
            np.concatenate((r.q, r.v, m.q, m.v), axis=-1, out=self._z)
        self._apply(self._z, self._Gt, out=self._tau)
        if self._sat is not None:
            self._sat(self._tau)
        return self._tau

    def commit(self, tau_applied: np.ndarray) -> None:
        """PD keeps no torque history: nothing to record."""
