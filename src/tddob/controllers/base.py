"""The controller contract: what a controller gets, what it gives back.

This module is the information barrier (see ARCHITECTURE.md). A controller is built
from a spec (a frozen dataclass holding only what a real controller has: M̂, gains, the
sampling time T, K, torque limits) and is stepped with a :class:`Measurement` and a
:class:`ReferenceSample`. It never receives the Robot, M(q) or h(q, v); nothing in
``tddob.controllers`` imports ``tddob.model.robot`` except the two labelled oracles.

Coordinates: every array here is in *joint coordinates*, shape ``(nv,)`` for one arm or
``(B, nv)`` for a batch of B arms (last axis = joints). For revolute and prismatic
joints this is q itself; for a continuous joint (nq = 2 in Pinocchio) it is its angle,
what an encoder reports (the simulator converts).

Step protocol, once per sampling instant t_k = k T:

1. ``tau_cmd = controller.step(measurement, reference)``;
2. the simulator saturates it to the plant's limits -> ``tau_applied``;
3. ``controller.commit(tau_applied)``: the controller stores what was really applied
   (the delayed-torque term tau(t - T) of the TD/STD DOB uses it, so it cannot wind up).

``acceleration`` says which acceleration the controller reads from
``measurement.a``: ``None`` (none), ``"sensor"`` (the accelerometer at t_k, i.e. the
acceleration caused by tau(t - T)), or ``"ideal"``. For ``"ideal"`` the controller is
affine in the *current* acceleration, tau = tau0 - G a with ``G = ideal_gain``; ``step``
then returns tau0 and the simulator closes the algebraic loop with the plant's own
dynamics (the controller still never sees them). An estimator of acceleration from
measured q / v lives inside the controller and needs nothing from the simulator.

The array ``step`` returns may be an internal buffer, valid until the next call: the
caller copies it if it keeps it (this keeps the hot loop allocation-free).
"""

from __future__ import annotations

from typing import Literal, Protocol, runtime_checkable

import numpy as np

__all__ = ["Measurement", "ReferenceSample", "Controller", "AccelerationInput"]

AccelerationInput = Literal["sensor", "ideal"] | None


class Measurement:
    """What the sensors report at one sampling instant (arrays reused, filled in place).

    Attributes:
        t: sampling time t_k [s].
        q: (nv,) or (B, nv) measured joint positions [rad or m].
        v: (nv,) or (B, nv) measured joint velocities [rad/s or m/s].
        a: (nv,) or (B, nv) measured joint accelerations [rad/s^2], or None when the
            controller reads none.
    """

    __slots__ = ("t", "q", "v", "a")

    def __init__(self, t: float, q: np.ndarray, v: np.ndarray,
                 a: np.ndarray | None = None) -> None:
        self.t = float(t)
        self.q = q
        self.v = v
        self.a = a

    def __repr__(self) -> str:
        return f"Measurement(t={self.t!r}, q={self.q!r}, v={self.v!r}, a={self.a!r})"


class ReferenceSample:
    """The desired motion at one instant: q_d, q̇_d, q̈_d, each (nv,) or (B, nv)."""

    __slots__ = ("q", "v", "a")

    def __init__(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        self.q = q
        self.v = v
        self.a = a

    def __repr__(self) -> str:
        return f"ReferenceSample(q={self.q!r}, v={self.v!r}, a={self.a!r})"


@runtime_checkable
class Controller(Protocol):
    """What the simulator needs of a controller (see the module docstring)."""

    #: number of controlled joints
    nv: int
    #: which acceleration ``step`` reads from the measurement (None, "sensor", "ideal")
    acceleration: AccelerationInput

    def reset(self, q0: np.ndarray, v0: np.ndarray) -> None:
        """Clear the state for a new run starting at (q0, v0); tau(-T) = 0."""
        ...

    def step(self, measurement: Measurement, reference: ReferenceSample) -> np.ndarray:
        """The commanded torque [N m] for this sampling instant, shape like q."""
        ...

    def commit(self, tau_applied: np.ndarray) -> None:
        """Record the torque actually applied over the coming period (after saturation)."""
        ...

    @property
    def ideal_gain(self) -> np.ndarray | None:
        """G of tau = tau0 - G a when ``acceleration == "ideal"``, else None."""
        ...

    @property
    def disturbance_estimate(self) -> np.ndarray | None:
        """The controller's current disturbance estimate [N m], or None if it has none."""
        ...
