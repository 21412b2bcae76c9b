"""Simplified time-delayed DOB, schemes 2 and 3: the paper's eq. (17)-(18).

    tau(t) = K M̂ Ū_s(t) + tau(t - T)          (eq. 17)
    Ū_s(t) = Kd ė(t) + Kp e(t)                  (eq. 18), e = q_d - q

No acceleration is used. K = 1 is scheme 2 (Fig. 10), K = 2, 3 scheme 3 (Fig. 11). K is
a scalar or per joint (diagonal). Order of K and M̂ for a per-joint K: eq. (17) prints
K M̂ and eq. (19)'s M̂^-1 K^-1 = (K M̂)^-1 agrees, so the default ``K_side="left"`` is
K M̂: row i of M̂ times k_i, i.e. joint i's torque increment is scaled by k_i (eq. 20's
m̂_i k_i for a diagonal M̂). ``K_side="right"`` is the other reading, M̂ K (joint j's
error weighted by k_j in every joint's torque); both coincide for a scalar K or a
diagonal M̂.

tau(t - T) is the torque *applied* over the previous period (``commit``), so the
accumulator cannot wind up under saturation: the velocity form's own anti-windup, which
needs the drive to report the torque it applied.

Anti-windup (``anti_windup``, part of the law: the state update of the LinearLaw; the loop
supplies the saturation). With tau_raw = K M̂ Ū_s + s(t - T) - D q̇ the law's unsaturated
command, the accumulator takes

    s(t) = tau_raw + D q̇ + k_aw (tau_applied - tau_raw)

* ``"applied"`` (the default, the paper's reading): k_aw = 1, s = tau_applied + D q̇;
* ``"back_calculation"``: k_aw = ``aw_gain`` in (0, 1] (the tracking gain T / T_t of
  back-calculation: the accumulator is pulled towards the applied torque at that rate);
* ``"none"``: k_aw = 0, s integrates the law's own unsaturated command (what a port that
  never reads the drive's torque does: it winds up under any saturation, an effort or a
  rate limit, a missed cycle).

In the linear region (tau_applied = tau_raw) the three are one law.

Damping (NOT in the paper, off by default): ``D`` > 0 adds -D q̇ *outside* the
accumulator,

    s(t)   = K M̂ Ū_s(t) + s(t - T),    tau(t) = s(t) - D q̇(t),

with s(t - T) = tau_applied(t - T) + D q̇(t - T), so the accumulator does not integrate
the damping (which would make it -D q, a spring). For D = 0, s = tau.

The disturbance estimate is the accumulated term s(t - T) that entered the last step.

The law once: :func:`std_dob_law` (a :class:`~tddob.controllers.linear.LinearLaw` with the
state s_prev); :func:`std_dob_torque` is its readable reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.controllers import _common as cm
from tddob.controllers.linear import LawBuilder, LinearController, LinearLaw
from tddob.errors import ConfigError

__all__ = ["STDDOBSpec", "STDDOB", "std_dob_torque", "std_dob_law", "K_SIDES",
           "ANTI_WINDUP", "aw_gain_of"]

PAPER_EQ = "eq. (17)-(18)"
K_SIDES = ("left", "right")
#: what the accumulator takes (see the module docstring)
ANTI_WINDUP = ("applied", "back_calculation", "none")


def aw_gain_of(spec: Any) -> float:
    """k_aw of s = tau_raw + D q̇ + k_aw (tau_applied - tau_raw): 1, ``aw_gain`` or 0."""
    mode = getattr(spec, "anti_windup", "applied")
    return {"applied": 1.0, "none": 0.0}.get(mode, float(getattr(spec, "aw_gain", 1.0)))


def KM(Mhat: np.ndarray, K: np.ndarray, K_side: str) -> np.ndarray:
    """K M̂ (``"left"``) or M̂ K (``"right"``) for a diagonal K (nv,); M̂ (..., nv, nv)."""
    return K[:, None] * Mhat if K_side == "left" else Mhat * K[None, :]


def std_dob_torque(q_d: np.ndarray, v_d: np.ndarray, q: np.ndarray, v: np.ndarray,
                   s_prev: np.ndarray, Mhat: np.ndarray, Kp: np.ndarray, Kd: np.ndarray,
                   K: np.ndarray, D: np.ndarray, K_side: str = "left"
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Readable reference of eq. (17)-(18) with the damping option.

    Args:
        q_d, v_d, q, v: (..., nv); s_prev: (..., nv) the accumulator s(t - T) [N m]
            (= tau_applied(t - T) + D q̇(t - T)).
        Mhat: (nv, nv) or (B, nv, nv); Kp, Kd, K, D: (nv,).

    Returns:
        (tau, s): the torque s - D q̇ and the accumulator s = K M̂ Ū_s + s_prev, (..., nv).
    """
    Us = Kd * (v_d - v) + Kp * (q_d - q)
    s = np.einsum("...ij,...j->...i", KM(Mhat, K, K_side), Us) + s_prev
    return s - D * v, s


def std_dob_law(spec: Any, Mhat: np.ndarray | None = None) -> LinearLaw:
    """The law as a :class:`~tddob.controllers.linear.LinearLaw`; state s_prev.

    tau = K M̂ Ū_s + s_prev - D v, d_hat = s_prev, s_prev+ = tau_raw + D v + k_aw
    (tau_applied - tau_raw) (:func:`aw_gain_of`; k_aw = 1: tau_applied + D v).
    ``Mhat`` overrides ``spec.Mhat`` (the oracle's linearisation uses M(q0)).
    """
    Mh = spec.Mhat if Mhat is None else Mhat
    nv = spec.nv
    KMh = KM(Mh, spec.K, spec.K_side)
    A, B = cm.Mhat_times_diag(KMh, spec.Kp), cm.Mhat_times_diag(KMh, spec.Kd)
    one = np.ones(nv)
    b = LawBuilder(nv, spec.T, ("s_prev",), ("tau", "d_hat"), lead=Mh.shape[:-2])
    tau_raw = {"q_d": A, "v_d": B, "q": -A, "v": -B - np.diag(spec.D), "s_prev": one}
    b.y("tau", tau_raw)
    b.y("d_hat", {"s_prev": one})
    k_aw = aw_gain_of(spec)
    b.x("s_prev", {"tau": k_aw * one, "v": spec.D})
    if k_aw != 1.0:
        b.x("s_prev", {key: (1.0 - k_aw) * np.asarray(g) for key, g in tau_raw.items()})
    return b.build(tau_limit=spec.tau_limit, name=spec.name)


def _check_std_options(spec: Any, nv: int) -> None:
    s = object.__setattr__
    s(spec, "K", val.joint_vector("K", spec.K, nv, minimum=0.0, strict=True))
    s(spec, "D", val.joint_vector("D", spec.D, nv, minimum=0.0))
    s(spec, "K_side", val.choice("K_side", spec.K_side, K_SIDES))
    if hasattr(spec, "anti_windup"):
        s(spec, "anti_windup", val.choice("anti_windup", spec.anti_windup, ANTI_WINDUP))
        g = float(val.finite_array("aw_gain", spec.aw_gain, ()))
        if not 0.0 < g <= 1.0:
            raise ConfigError(f"aw_gain: expected a tracking gain in (0, 1], got {g:g}")
        if spec.anti_windup != "back_calculation" and g != 0.5:
            raise ConfigError(f"aw_gain: only with anti_windup='back_calculation', got "
                              f"aw_gain={g:g} with anti_windup={spec.anti_windup!r}")
        s(spec, "aw_gain", g)


@dataclass(frozen=True, eq=False)
class STDDOBSpec:
    """What the STD DOB has.

    Attributes:
        nv: number of joints.
        Mhat: (nv, nv) SPD, or (B, nv, nv) one per arm [kg m^2].
        T: sampling time [s] (the law is per sample; T is recorded).
        Kp: scalar or (nv,) [1/s^2], > 0.  Kd: scalar or (nv,) [1/s], >= 0.
        tau_limit: None or scalar/(nv,) |tau| bound [N m] the controller saturates to.
        K: scalar or (nv,) gain k > 0 (1: scheme 2; 2, 3: scheme 3).
        D: scalar or (nv,) damping >= 0 [N m s/rad] outside the accumulator (not in the
            paper; 0 = off).
        K_side: "left" (K M̂, eq. 17) or "right" (M̂ K).
        anti_windup: what the accumulator takes: "applied" (tau_applied, the default),
            "back_calculation" (gain ``aw_gain``) or "none" (the law's own command).
        aw_gain: the back-calculation gain k_aw in (0, 1] (default 0.5).
    """

    nv: int
    Mhat: Any
    T: float
    Kp: Any
    Kd: Any
    tau_limit: Any = None
    K: Any = 1.0
    D: Any = 0.0
    K_side: str = "left"
    anti_windup: str = "applied"
    aw_gain: Any = 0.5

    name = "stddob"

    def __post_init__(self) -> None:
        nv = cm.init_common(self)
        _check_std_options(self, nv)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"name": self.name, "paper_eq": PAPER_EQ, "nv": self.nv,
                "Mhat": cm.array_to_list(self.Mhat), "T": self.T,
                "Kp": cm.array_to_list(self.Kp), "Kd": cm.array_to_list(self.Kd),
                "tau_limit": cm.array_to_list(self.tau_limit), "K": cm.array_to_list(self.K),
                "D": cm.array_to_list(self.D), "K_side": self.K_side,
                "anti_windup": self.anti_windup, "aw_gain": self.aw_gain,
                "damping_not_in_paper": bool(np.any(self.D > 0))}


class STDDOB(LinearController):
    """STD DOB, schemes 2-3 (eq. 17-18). See :class:`~tddob.controllers.base.Controller`."""

    name = "stddob"

    def __init__(self, spec: STDDOBSpec) -> None:
        super().__init__(spec, std_dob_law(spec))

    @property
    def accumulator(self) -> np.ndarray | None:
        """s(t - T) for the next step: tau_applied + D q̇ of the last commit [N m]."""
        return self.state
