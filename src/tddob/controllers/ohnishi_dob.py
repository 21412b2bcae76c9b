"""The classic disturbance observer (Ohnishi), the paper's ref. [3]; no equation of its own.

Nominal plant M̂ s^2 (M̂ constant), first-order Q-filter Q(s) = g / (s + g), cutoff
g [rad/s] (scalar or per joint). Velocity form, needing no acceleration:

    d̂ = Q(s) [tau - M̂ s v],        tau = M̂ Ū + d̂,   Ū = q̈_d + Kd ė + Kp e

(the same Ū as the TD DOB's eq. 15). In state form, ż = g (u - z) with
u = tau - M̂ v̇, d̂ = z (equivalently d̂ = Q[tau + g M̂ v] - g M̂ v, no derivative).

Exact discretisation. Over a period [t_{k-1}, t_k] the applied torque is constant
(tau_{k-1}, zero-order hold, from ``commit``). If the acceleration is also constant over
the period (exact for a constant-inertia plant under a constant disturbance; otherwise
its period average (v_k - v_{k-1})/T stands for it), integrating ż = g (u - z) exactly
gives

    d̂_k = α d̂_{k-1} + (1 - α) [tau_{k-1} - M̂ (v_k - v_{k-1}) / T],   α = exp(-g T)

(per joint: α and 1 - α act row-wise). It is causal: d̂_k uses only the torque applied
over the last period and the velocities measured at its ends. Before t = 0: d̂ = 0,
tau = 0, v = v0. With a constant disturbance d (M̂ = M) the estimate is exactly
d (1 - exp(-g t_k)).

Fast form: with z = [q_d, v_d, a_d, q, v, v_prev, d̂_prev, tau_prev], [tau, d̂] = G z.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tddob.controllers import _common as cm
from tddob.controllers.base import AccelerationInput, Measurement, ReferenceSample

__all__ = ["OhnishiDOBSpec", "OhnishiDOB", "dob_update", "dob_gain", "SLOTS"]

PAPER_EQ = "ref. [3] (Ohnishi DOB, velocity form with a first-order Q-filter)"
SLOTS = ("q_d", "v_d", "a_d", "q", "v", "v_prev", "dhat_prev", "tau_prev")


def dob_update(d_prev: np.ndarray, tau_prev: np.ndarray, v: np.ndarray, v_prev: np.ndarray,
               Mhat: np.ndarray, g: np.ndarray, T: float) -> np.ndarray:
    """Readable reference of the estimator: d̂_k from d̂_{k-1}, tau_{k-1}, v_{k-1}, v_k.

    Args:
        d_prev, tau_prev, v, v_prev: (..., nv); Mhat: (nv, nv) or (B, nv, nv);
        g: (nv,) Q-filter cutoff [rad/s]; T: sampling time [s].
    """
    alpha = np.exp(-g * T)
    u = tau_prev - np.einsum("...ij,...j->...i", Mhat, (v - v_prev) / T)
    return alpha * d_prev + (1.0 - alpha) * u


def dob_gain(Mhat: np.ndarray, Kp: np.ndarray, Kd: np.ndarray, g: np.ndarray,
             T: float) -> np.ndarray:
    """G (..., 2nv, 8nv) of [tau, d̂] = G z, z laid out as ``SLOTS``."""
    alpha = np.exp(-g * T)
    A, B = cm.Mhat_times_diag(Mhat, Kp), cm.Mhat_times_diag(Mhat, Kd)
    Cm = (1.0 - alpha)[:, None] * Mhat / T
    d = {"v": -Cm, "v_prev": Cm, "dhat_prev": alpha, "tau_prev": 1.0 - alpha}
    tau = {"q_d": A, "v_d": B, "a_d": Mhat, "q": -A, "v": -B - Cm, "v_prev": Cm,
           "dhat_prev": alpha, "tau_prev": 1.0 - alpha}
    return cm.assemble(SLOTS, [tau, d], Mhat)


@dataclass(frozen=True, eq=False)
class OhnishiDOBSpec:
    """What the Ohnishi DOB has.

    Attributes:
        nv: number of joints.
        Mhat: (nv, nv) SPD nominal inertia, or (B, nv, nv) one per arm [kg m^2].
        T: sampling time [s].
        Kp: scalar or (nv,) [1/s^2], > 0.  Kd: scalar or (nv,) [1/s], >= 0.
        tau_limit: None or scalar/(nv,) |tau| bound [N m] the controller saturates to.
        g: Q-filter cutoff [rad/s], scalar or per joint, > 0.
    """

    nv: int
    Mhat: Any
    T: float
    Kp: Any
    Kd: Any
    tau_limit: Any = None
    g: Any = 100.0

    name = "dob"

    def __post_init__(self) -> None:
        nv = cm.init_common(self)
        s = object.__setattr__
        s(self, "g", cm.check_cutoff("g", self.g, nv))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"name": self.name, "paper_eq": PAPER_EQ, "nv": self.nv,
                "Mhat": cm.array_to_list(self.Mhat), "T": self.T,
                "Kp": cm.array_to_list(self.Kp), "Kd": cm.array_to_list(self.Kd),
                "tau_limit": cm.array_to_list(self.tau_limit), "g": cm.array_to_list(self.g)}


class OhnishiDOB:
    """Ohnishi DOB with a first-order Q-filter. See :class:`~tddob.controllers.base.Controller`."""

    acceleration: AccelerationInput = None
    ideal_gain = None
    name = "dob"

    def __init__(self, spec: OhnishiDOBSpec) -> None:
        self.spec = spec
        self.nv = spec.nv
        self._Gt = cm.transpose_gain(dob_gain(spec.Mhat, spec.Kp, spec.Kd, spec.g, spec.T))
        self._B = cm.batch_of(spec.Mhat)
        self._apply = cm.gain_applier(self._Gt)
        self._sat = cm.Saturation(spec.tau_limit) if spec.tau_limit is not None else None
        self._phase = 0

    @property
    def disturbance_estimate(self) -> np.ndarray | None:
        """d̂ of the last step [N m]."""
        return self._dhat if self._phase else None

    def reset(self, q0: np.ndarray, v0: np.ndarray) -> None:
        v0 = np.asarray(v0, dtype=np.float64)
        shape = cm.check_state_shape("q0", np.asarray(q0), self.nv, self._B)
        cm.check_state_shape("v0", v0, self.nv, self._B)
        nv, lead = self.nv, shape[:-1]
        self._zs = [np.zeros(lead + (8 * nv,)), np.zeros(lead + (8 * nv,))]
        self._v_hist = [z[..., 4 * nv:5 * nv] for z in self._zs]
        for vh in self._v_hist:
            vh[...] = v0
        self._w = np.zeros(lead + (2 * nv,))
        self._tau = self._w[..., :nv]
        self._dhat = self._w[..., nv:]
        self._tau_prev = np.zeros(shape)
        self._par = 0
        self._phase = 1

    def step(self, measurement: Measurement, reference: ReferenceSample) -> np.ndarray:
        if self._phase != 1:
            raise cm.not_ready(self._phase, self.name)
        r, m = reference, measurement
        par = self._par
        z = self._zs[par]
        np.concatenate((r.q, r.v, r.a, m.q, m.v, self._v_hist[1 - par], self._dhat,
                        self._tau_prev), axis=-1, out=z)
        self._par = 1 - par
        self._apply(z, self._Gt, out=self._w)
        if self._sat is not None:
            self._sat(self._tau)
        self._phase = 2
        return self._tau

    def commit(self, tau_applied: np.ndarray) -> None:
        """Store the applied torque: the estimator reads it over the coming period."""
        np.copyto(self._tau_prev, tau_applied)
        self._phase = 1
