"""Time-delayed disturbance observer, scheme 1: the paper's eq. (14)-(15).

    tau(t) = M̂ Ū(t) + tau(t - T) - M̂ q̈        (eq. 14)
    Ū(t)   = q̈_d(t) + Kd ė(t) + Kp e(t)         (eq. 15), e = q_d - q

Eq. (14) prints ``M̂ q̇(t)``; eq. (16), ë + Kd ė + Kp e = M̂^-1 (tau(t) - tau(t - T)),
only follows from it with the *acceleration*, so q̈ is meant (as in eq. 8-9). The
disturbance estimate is ĥ = tau(t - T) - M̂ q̈ (eq. 8), and tau(t - T) is the torque
*applied* over the previous period (after saturation, from ``commit``), so the delayed
term cannot wind up.

Where q̈ comes from is an explicit choice (``accel``):

``"sensor"``
    ``acceleration = "sensor"``: q̈ = ``measurement.a``, the accelerometer at t_k, i.e.
    the acceleration caused by tau(t - T) (the causal time-delay estimate of eq. 8).
``"estimated"``
    ``acceleration = None``: the controller estimates q̈ from what it measures, by the
    backward difference of velocities (``estimator="velocity"``), x_k = (v_k - v_{k-1})/T,
    or the second difference of positions (``estimator="position"``),
    x_k = (q_k - 2 q_{k-1} + q_{k-2})/T^2, through the first-order low-pass
    wc/(s + wc) (``accel_cutoff`` = wc [rad/s], scalar or per joint; None: unfiltered),
    discretised exactly for an input that is constant, equal to x_k, over the period that
    x_k averages: a_k = α a_{k-1} + (1 - α) x_k, α = exp(-wc T). Before t = 0 the arm is
    taken to move at the constant v0 (so the first estimate is 0).
``"ideal"``
    ``acceleration = "ideal"`` -- an IDEALISATION, not a realisable digital controller:
    the acceleration that tau(t) itself produces, as in the paper's continuous-time
    derivation (an algebraic loop, analog acceleration feedback). ``step`` returns
    tau0 = M̂ Ū + tau(t - T) and ``ideal_gain`` = M̂; the simulator closes
    tau = tau0 - M̂ q̈ with the plant's own dynamics. ĥ is then known only after
    ``commit``: ĥ = tau_applied - M̂ Ū (= tau(t - T) - M̂ q̈ when unsaturated).
    Note that in sampled data this loop is *not* the exact error dynamics
    ë + Kd ė + Kp e = 0 even for M̂ = M: eq. (16) leaves M̂^-1 (tau(t) - tau(t - T)),
    which only vanishes as T -> 0. With M̂ = M and a constant h it is the ``"sensor"``
    reading that gives the exact (zero-order-hold) PD error dynamics.

Fast form: tau, and the estimator's state, are G z over the stacked signals (block
layouts in :func:`td_dob_gain`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.controllers import _common as cm
from tddob.controllers.base import AccelerationInput, Measurement, ReferenceSample
from tddob.errors import ConfigError, SimulationError

__all__ = ["TDDOBSpec", "TDDOB", "td_dob_torque", "td_dob_gain", "lowpass_alpha", "SLOTS"]

PAPER_EQ = "eq. (14)-(15) (q̈ for the printed q̇, see eq. 16)"
ACCEL_SOURCES = ("sensor", "estimated", "ideal")
ESTIMATORS = ("velocity", "position")
IDEAL_NOTE = ("idealisation: the acceleration produced by tau(t) itself (algebraic loop, "
              "solved by the simulator with the plant's dynamics); not a realisable "
              "digital controller")

#: the stacked signal vector z, per acceleration source
SLOTS: dict[str, tuple[str, ...]] = {
    "sensor": ("q_d", "v_d", "a_d", "q", "v", "a", "tau_prev"),
    "ideal": ("q_d", "v_d", "a_d", "q", "v", "tau_prev"),
    "velocity": ("q_d", "v_d", "a_d", "q", "v", "v_prev", "a_prev", "tau_prev"),
    "position": ("q_d", "v_d", "a_d", "q", "v", "q_prev", "q_prev2", "a_prev", "tau_prev"),
}


def td_dob_torque(q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray, q: np.ndarray,
                  v: np.ndarray, a: np.ndarray | None, tau_prev: np.ndarray, Mhat: np.ndarray,
                  Kp: np.ndarray, Kd: np.ndarray) -> np.ndarray:
    """Readable reference of eq. (14)-(15): tau = M̂ Ū + tau(t - T) - M̂ q̈.

    Args:
        q_d, v_d, a_d, q, v: (..., nv); a: (..., nv) the acceleration used, or None for
            tau0 = M̂ Ū + tau(t - T) (the ``"ideal"`` form, affine in q̈ with gain M̂).
        tau_prev: (..., nv) applied torque of the previous period [N m].
        Mhat: (nv, nv) or (B, nv, nv); Kp, Kd: (nv,).
    """
    U = a_d + Kd * (v_d - v) + Kp * (q_d - q)
    if a is not None:
        U = U - a
    return np.einsum("...ij,...j->...i", Mhat, U) + tau_prev


def lowpass_alpha(cutoff: np.ndarray | None, T: float, nv: int) -> np.ndarray:
    """α = exp(-wc T) (nv,) of the exactly discretised wc/(s + wc); 0 (no filter) for None."""
    if cutoff is None:
        return np.zeros(nv)
    return np.exp(-np.asarray(cutoff, dtype=np.float64) * T)


def td_dob_gain(Mhat: np.ndarray, Kp: np.ndarray, Kd: np.ndarray, T: float, accel: str,
                estimator: str = "velocity", alpha: np.ndarray | None = None) -> np.ndarray:
    """G (..., n_out, k) of w = G z; z laid out as ``SLOTS[accel or estimator]``.

    Output blocks of w (each nv): ``"sensor"``: [tau, ĥ]; ``"ideal"``: [tau0];
    ``"estimated"``: [tau, a_est, ĥ] with a_est the filtered acceleration estimate.
    """
    nv = Mhat.shape[-1]
    I = np.ones(nv)
    A, B = cm.Mhat_times_diag(Mhat, Kp), cm.Mhat_times_diag(Mhat, Kd)
    U = {"q_d": A, "v_d": B, "a_d": Mhat, "q": -A, "v": -B}  # M̂ Ū
    if accel == "sensor":
        return cm.assemble(SLOTS["sensor"], [
            {**U, "a": -Mhat, "tau_prev": I},
            {"a": -Mhat, "tau_prev": I}], Mhat)
    if accel == "ideal":
        return cm.assemble(SLOTS["ideal"], [{**U, "tau_prev": I}], Mhat)
    al = np.zeros(nv) if alpha is None else np.asarray(alpha, dtype=np.float64)
    if estimator == "velocity":
        c = (1.0 - al) / T
        a_est = {"v": c, "v_prev": -c, "a_prev": al}
    else:
        c = (1.0 - al) / T**2
        a_est = {"q": c, "q_prev": -2.0 * c, "q_prev2": c, "a_prev": al}
    M_a = {k: -cm.Mhat_times_diag(Mhat, g) for k, g in a_est.items()}  # -M̂ a_est
    tau = dict(U)
    for k, g in M_a.items():
        tau[k] = tau[k] + g if k in tau else g
    tau["tau_prev"] = I
    return cm.assemble(SLOTS[estimator], [tau, a_est, {**M_a, "tau_prev": I}], Mhat)


@dataclass(frozen=True, eq=False)
class TDDOBSpec:
    """What the TD DOB has.

    Attributes:
        nv: number of joints.
        Mhat: (nv, nv) SPD, or (B, nv, nv) one per arm [kg m^2].
        T: sampling time [s].
        Kp: scalar or (nv,) [1/s^2], > 0.  Kd: scalar or (nv,) [1/s], >= 0.
        tau_limit: None or scalar/(nv,) |tau| bound [N m] the controller saturates to.
        accel: "sensor" (default), "estimated" or "ideal" (an idealisation), see module.
        estimator: "velocity" (backward difference) or "position" (second difference);
            used by ``accel="estimated"``.
        accel_cutoff: first-order low-pass cutoff wc [rad/s] (scalar or per joint) of the
            estimated acceleration, or None for the raw difference.
    """

    nv: int
    Mhat: Any
    T: float
    Kp: Any
    Kd: Any
    tau_limit: Any = None
    accel: str = "sensor"
    estimator: str = "velocity"
    accel_cutoff: Any = 200.0

    name = "tddob"

    def __post_init__(self) -> None:
        nv = cm.init_common(self)
        s = object.__setattr__
        s(self, "accel", val.choice("accel", self.accel, ACCEL_SOURCES))
        s(self, "estimator", val.choice("estimator", self.estimator, ESTIMATORS))
        if self.accel == "ideal" and self.tau_limit is not None:
            raise ConfigError("tau_limit: not supported with accel='ideal' (the simulator "
                              "saturates tau0 - M̂ q̈: give the limit to the Plant)")
        if self.accel_cutoff is not None:
            s(self, "accel_cutoff", cm.check_cutoff("accel_cutoff", self.accel_cutoff, nv))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        est = self.accel == "estimated"
        return {"name": self.name, "paper_eq": PAPER_EQ, "nv": self.nv,
                "Mhat": cm.array_to_list(self.Mhat), "T": self.T,
                "Kp": cm.array_to_list(self.Kp), "Kd": cm.array_to_list(self.Kd),
                "tau_limit": cm.array_to_list(self.tau_limit), "accel": self.accel,
                "estimator": self.estimator if est else None,
                "accel_cutoff": cm.array_to_list(self.accel_cutoff) if est else None,
                "idealisation": IDEAL_NOTE if self.accel == "ideal" else None}


class TDDOB:
    """TD DOB, scheme 1 (eq. 14-15). See :class:`~tddob.controllers.base.Controller`."""

    name = "tddob"

    def __init__(self, spec: TDDOBSpec) -> None:
        self.spec = spec
        self.nv = spec.nv
        self.acceleration: AccelerationInput = (
            None if spec.accel == "estimated" else spec.accel)  # type: ignore[assignment]
        self._mode = spec.estimator if spec.accel == "estimated" else spec.accel
        alpha = lowpass_alpha(spec.accel_cutoff, spec.T, spec.nv)
        self._Gt = cm.transpose_gain(
            td_dob_gain(spec.Mhat, spec.Kp, spec.Kd, spec.T, spec.accel, spec.estimator, alpha))
        self._B = cm.batch_of(spec.Mhat)
        self._apply = cm.gain_applier(self._Gt)
        self._sat = cm.Saturation(spec.tau_limit) if spec.tau_limit is not None else None
        self._phase = 0  # 0: not reset, 1: ready for step, 2: waiting for commit

    @property
    def ideal_gain(self) -> np.ndarray | None:
        """M̂ for ``accel="ideal"`` (tau = tau0 - M̂ q̈), else None."""
        return self.spec.Mhat if self.spec.accel == "ideal" else None

    @property
    def disturbance_estimate(self) -> np.ndarray | None:
        """ĥ = tau(t - T) - M̂ q̈ of the last step [N m] (``"ideal"``: of the last commit)."""
        return self._h if self._phase else None

    def reset(self, q0: np.ndarray, v0: np.ndarray) -> None:
        q0, v0 = np.asarray(q0, dtype=np.float64), np.asarray(v0, dtype=np.float64)
        shape = cm.check_state_shape("q0", q0, self.nv, self._B)
        cm.check_state_shape("v0", v0, self.nv, self._B)
        nv, lead = self.nv, shape[:-1]
        k, n_out = self._Gt.shape[-2], self._Gt.shape[-1]
        slots = SLOTS[self._mode]
        self._zs = [np.zeros(lead + (k,)), np.zeros(lead + (k,))]
        self._w = np.zeros(lead + (n_out,))
        self._tau = self._w[..., :nv]
        self._tau_prev = np.zeros(shape)
        self._par = 0

        def view(z: np.ndarray, slot: str) -> np.ndarray:
            i = slots.index(slot)
            return z[..., i * nv:(i + 1) * nv]

        if self._mode == "ideal":
            self._h = np.zeros(shape)
            self._tp_slot = view(self._zs[0], "tau_prev")
        elif self._mode == "sensor":
            self._h = self._w[..., nv:]
        else:
            self._a_est = self._w[..., nv:2 * nv]
            self._h = self._w[..., 2 * nv:]
            # the history is read from the other z buffer (ping-pong, no copies)
            # (before t = 0 the arm moves at v0: q_{-1} = q0 - T v0, q_{-2} = q0 - 2 T v0)
            T = self.spec.T
            for z in self._zs:
                view(z, "q")[...] = q0 - T * v0
                view(z, "v")[...] = v0
                if self._mode == "position":
                    view(z, "q_prev")[...] = q0 - 2.0 * T * v0
            self._hist: list[tuple[np.ndarray, ...]]
            if self._mode == "velocity":
                self._hist = [(view(z, "v"),) for z in self._zs]
            else:
                self._hist = [(view(z, "q"), view(z, "q_prev")) for z in self._zs]
        self._phase = 1

    def step(self, measurement: Measurement, reference: ReferenceSample) -> np.ndarray:
        if self._phase != 1:
            raise cm.not_ready(self._phase, self.name)
        r, m = reference, measurement
        mode = self._mode
        if mode == "sensor":
            if m.a is None:
                raise SimulationError("tddob: accel='sensor' needs measurement.a, got None")
            z = self._zs[0]
            np.concatenate((r.q, r.v, r.a, m.q, m.v, m.a, self._tau_prev), axis=-1, out=z)
        elif mode == "ideal":
            z = self._zs[0]
            np.concatenate((r.q, r.v, r.a, m.q, m.v, self._tau_prev), axis=-1, out=z)
        else:
            par = self._par
            z = self._zs[par]
            old = self._hist[1 - par]
            if mode == "velocity":
                np.concatenate((r.q, r.v, r.a, m.q, m.v, old[0], self._a_est, self._tau_prev),
                               axis=-1, out=z)
            else:
                np.concatenate((r.q, r.v, r.a, m.q, m.v, old[0], old[1], self._a_est,
                                self._tau_prev), axis=-1, out=z)
            self._par = 1 - par
        self._apply(z, self._Gt, out=self._w)
        if self._sat is not None:
            self._sat(self._tau)
        self._phase = 2
        return self._tau

    def commit(self, tau_applied: np.ndarray) -> None:
        """Store the applied torque: it is tau(t - T) of the next step."""
        if self._mode == "ideal":
            # ĥ = tau_applied - M̂ Ū, with M̂ Ū = tau0 - tau(t - T) from this step
            np.subtract(tau_applied, self._w, out=self._h)
            self._h += self._tp_slot
        np.copyto(self._tau_prev, tau_applied)
        self._phase = 1
