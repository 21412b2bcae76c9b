"""A control law written once: a discrete-time linear system over named signals.

Every built-in law with a constant M̂ is, between saturations, the linear system

    y_k     = C x_k + D u_k + F tau_k          (outputs: y[:nv] = tau_cmd, then d_hat)
    x_{k+1} = A x_k + B u_k + E tau_k          (the controller's own state)

over the signal vector of one sampling instant (each entry an (nv,) block)

    u_k = [q_d, v_d, a_d, q, v, a]             (:data:`SIGNALS`: reference, measurements)

and tau_k, the torque *applied* over the coming period (after saturation; the delayed
torque tau(t - T) of the DOBs is a state fed by E). F only feeds the outputs after tau_cmd
(the "ideal" TD DOB's estimate is known once tau is); the rows of tau_cmd have F = 0.
The initial state is ``x_0 = X0 [q_0; v_0]``.

What the loop does around the law is part of it too: ``acceleration`` (which ``a`` the
law reads: None, the accelerometer ``"sensor"``, or ``"ideal"``: the law then outputs
tau0 and the loop closes tau = tau0 - G a with ``ideal_gain`` G and the plant's own
dynamics) and ``tau_limit`` (the controller's own saturation of tau_cmd).

From this one object: the protocol ``step``/``commit`` (:class:`LinearController`), the
fused and batched loops (:mod:`tddob.loop`), the analysis' closed loop
(:mod:`tddob.analysis.loops`) and python-control (:meth:`LinearLaw.to_statespace`).
Matrices may carry a leading batch axis (M̂ given per arm, (B, nv, nv)).

:class:`LawBuilder` writes a law as a few readable lines: ``b.y("tau", {"q_d": M̂Kp,
...})`` means tau_cmd gets M̂Kp q_d + ..., keys being signals, state names or ``"tau"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tddob.controllers import _common as cm
from tddob.controllers.base import AccelerationInput, Measurement, ReferenceSample
from tddob.errors import SimulationError

__all__ = ["SIGNALS", "LinearLaw", "LawBuilder", "LinearController", "stack_laws"]

#: the named signal vector u of one sampling instant (each block (nv,))
SIGNALS: tuple[str, ...] = ("q_d", "v_d", "a_d", "q", "v", "a")
SIGNAL_UNITS = {"q_d": "rad", "v_d": "rad/s", "a_d": "rad/s^2", "q": "rad", "v": "rad/s",
                "a": "rad/s^2"}


@dataclass(frozen=True, eq=False)
class LinearLaw:
    """y = C x + D u + F tau, x+ = A x + B u + E tau (see the module docstring).

    Attributes:
        nv: joints.  T: sampling time [s].
        A (..., nx, nx), B (..., nx, 6nv), E (..., nx, nv), C (..., ny, nx),
        D (..., ny, 6nv), F (..., ny, nv): the matrices (``...``: an optional batch axis).
        X0: (nx, 2nv) initial state from [q0; v0].
        states: one name per (nv,) block of x.  outputs: ("tau",) or ("tau", "d_hat").
        acceleration: None, "sensor" or "ideal".  ideal_gain: G (..., nv, nv) or None.
        tau_limit: (nv,) the controller's own |tau_cmd| bound [N m] or None.
        name: the controller's name (for labels).
    """

    nv: int
    T: float
    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    C: np.ndarray
    D: np.ndarray
    F: np.ndarray
    X0: np.ndarray
    states: tuple[str, ...]
    outputs: tuple[str, ...]
    acceleration: AccelerationInput = None
    ideal_gain: np.ndarray | None = None
    tau_limit: np.ndarray | None = None
    name: str = "law"

    @property
    def nx(self) -> int:
        return len(self.states) * self.nv

    @property
    def batch(self) -> int | None:
        """B when the matrices are per arm, else None."""
        return int(self.D.shape[0]) if self.D.ndim == 3 else None

    @property
    def has_estimate(self) -> bool:
        return "d_hat" in self.outputs

    @property
    def post_output(self) -> bool:
        """True when an output beyond tau_cmd reads the applied torque (F != 0)."""
        return bool(np.any(self.F))

    def fingerprint(self) -> str:
        """A digest of everything the law is (matrices, initial state, acceleration input,
        ideal gain, limit, T): equal laws give equal fingerprints (a cache key)."""
        import hashlib

        h = hashlib.sha1(repr((self.nv, self.T, self.states, self.outputs, self.acceleration,
                               self.name)).encode())
        for arr in (self.A, self.B, self.E, self.C, self.D, self.F, self.X0,
                    self.ideal_gain, self.tau_limit):
            if arr is not None:
                a = np.ascontiguousarray(arr, dtype=float)
                h.update(repr(a.shape).encode())
                h.update(a.tobytes())
        return h.hexdigest()

    def output_gain(self) -> np.ndarray:
        """[C D F] (..., ny, nx + 7nv): outputs from the stacked [x; u; tau]."""
        return np.concatenate((self.C, self.D, self.F), axis=-1)

    def state_gain(self) -> np.ndarray:
        """[A B E] (..., nx, nx + 7nv): the next state from the stacked [x; u; tau]."""
        return np.concatenate((self.A, self.B, self.E), axis=-1)

    def initial_state(self, q0: np.ndarray, v0: np.ndarray) -> np.ndarray:
        """x_0 (..., nx) from q0, v0 (..., nv)."""
        return np.concatenate((q0, v0), axis=-1) @ self.X0.T

    def signal_columns(self, name: str) -> slice:
        """The columns of signal ``name`` in B and D."""
        i = SIGNALS.index(name)
        return slice(i * self.nv, (i + 1) * self.nv)

    def state_block(self, name: str) -> slice:
        i = self.states.index(name)
        return slice(i * self.nv, (i + 1) * self.nv)

    def input_names(self) -> list[str]:
        n = self.nv
        return [f"{s}[{j}]" for s in (*SIGNALS, "tau") for j in range(n)]

    def to_statespace(self) -> Any:
        """``control.StateSpace(A, [B E], C, [D F], dt=T)`` with named signals.

        Inputs: q_d[j], v_d[j], a_d[j], q[j], v[j], a[j], tau[j] (tau = the applied
        torque); outputs tau[j] (the command) and d_hat[j] when the law estimates one;
        states as ``states``. One arm only (a batched law raises ShapeError).
        """
        from tddob.errors import ShapeError

        if self.batch is not None:
            raise ShapeError(f"law: expected one arm's law, got a batch of {self.batch}")
        import control

        n = self.nv
        outputs = [f"{'tau_cmd' if o == 'tau' else o}[{j}]" for o in self.outputs
                   for j in range(n)]
        states = [f"{s}[{j}]" for s in self.states for j in range(n)]
        Bt = np.concatenate((self.B, self.E), axis=-1)
        Dt = np.concatenate((self.D, self.F), axis=-1)
        if not states:  # a static gain: python-control wants a (0, 0) A
            return control.ss(np.zeros((0, 0)), np.zeros((0, Bt.shape[1])),
                              np.zeros((Dt.shape[0], 0)), Dt, self.T,
                              inputs=self.input_names(), outputs=outputs,
                              name=self.name)
        return control.ss(self.A, Bt, self.C, Dt, self.T, inputs=self.input_names(),
                          outputs=outputs, states=states, name=self.name)


def stack_laws(laws: list[LinearLaw]) -> LinearLaw | None:
    """One per-arm law (B, ...) from B one-arm laws of the same shape (states, outputs,
    acceleration, T), or None when they differ (then each is stepped on its own)."""
    first = laws[0]
    same = all(law.batch is None and law.states == first.states
               and law.outputs == first.outputs and law.acceleration == first.acceleration
               and law.nv == first.nv and law.T == first.T
               and np.array_equal(law.X0, first.X0) for law in laws)
    if not same:
        return None
    stacked = {k: np.stack([getattr(law, k) for law in laws]) for k in "ABECDF"}
    limits = [law.tau_limit for law in laws]
    lim = None if all(x is None for x in limits) else np.stack(
        [np.full(first.nv, np.inf) if x is None else x for x in limits])
    G = None if first.ideal_gain is None else np.stack(
        [np.asarray(law.ideal_gain) for law in laws])
    return LinearLaw(first.nv, first.T, X0=first.X0, states=first.states,
                     outputs=first.outputs, acceleration=first.acceleration, ideal_gain=G,
                     tau_limit=lim, name=first.name, **stacked)


class LawBuilder:
    """Writes a :class:`LinearLaw` block by block.

    Args:
        nv: joints.  T: sampling time [s].  states: names of x's (nv,) blocks.
        outputs: ("tau",) or ("tau", "d_hat").  lead: the batch shape of the gains (()
            for one arm, (B,) for M̂ per arm).
    """

    def __init__(self, nv: int, T: float, states: tuple[str, ...],
                 outputs: tuple[str, ...] = ("tau",), lead: tuple[int, ...] = ()) -> None:
        self.nv, self.T, self.states, self.outputs, self.lead = nv, T, states, outputs, lead
        nx, ny, nu = len(states) * nv, len(outputs) * nv, len(SIGNALS) * nv
        self.xm = np.zeros(lead + (nx, nx + nu + nv))  # [A B E]
        self.ym = np.zeros(lead + (ny, nx + nu + nv))  # [C D F]
        self.X0 = np.zeros((nx, 2 * nv))

    def _col(self, key: str) -> int:
        nx = len(self.states)
        if key in self.states:
            return self.states.index(key)
        if key in SIGNALS:
            return nx + SIGNALS.index(key)
        if key == "tau":
            return nx + len(SIGNALS)
        raise AssertionError(f"law: unknown signal or state {key!r}")  # a law file's bug

    def _add(self, M: np.ndarray, row: int, terms: tuple[dict[str, Any], ...]) -> None:
        n = self.nv
        for term in terms:
            for key, g in term.items():
                g = np.asarray(g, dtype=np.float64)
                c = self._col(key)
                M[..., row * n:(row + 1) * n, c * n:(c + 1) * n] += (
                    np.diag(g) if g.ndim == 1 else g)

    def y(self, output: str, *terms: dict[str, Any]) -> None:
        """Output ``output`` += sum of gain @ source over ``terms`` (dicts summed)."""
        self._add(self.ym, self.outputs.index(output), terms)

    def x(self, state: str, *terms: dict[str, Any]) -> None:
        """Next value of state ``state`` += sum of gain @ source over ``terms``."""
        self._add(self.xm, self.states.index(state), terms)

    def init(self, state: str, q0: Any = 0.0, v0: Any = 0.0) -> None:
        """x_0 of ``state`` = q0 * q_0 + v0 * v_0 (scalars or (nv,) diagonals)."""
        n, i = self.nv, self.states.index(state)
        I = np.eye(n)
        self.X0[i * n:(i + 1) * n, :n] = np.asarray(q0, dtype=float) * I
        self.X0[i * n:(i + 1) * n, n:] = np.asarray(v0, dtype=float) * I

    def build(self, *, acceleration: AccelerationInput = None, ideal_gain: Any = None,
              tau_limit: Any = None, name: str = "law") -> LinearLaw:
        nx, nu = len(self.states) * self.nv, len(SIGNALS) * self.nv
        xm, ym = self.xm, self.ym
        arrays = {"A": xm[..., :nx], "B": xm[..., nx:nx + nu], "E": xm[..., nx + nu:],
                  "C": ym[..., :nx], "D": ym[..., nx:nx + nu], "F": ym[..., nx + nu:]}
        frozen = {k: np.ascontiguousarray(v) for k, v in arrays.items()}
        for v in (*frozen.values(), self.X0):
            v.setflags(write=False)
        G = None if ideal_gain is None else np.asarray(ideal_gain, dtype=float)
        return LinearLaw(self.nv, self.T, X0=self.X0, states=self.states,
                         outputs=self.outputs, acceleration=acceleration, ideal_gain=G,
                         tau_limit=tau_limit, name=name, **frozen)


class LinearController:
    """The controller protocol (:class:`~tddob.controllers.base.Controller`) of a law.

    ``step`` stacks [x; u] and applies [C D]; ``commit`` applies [A B E] with the applied
    torque. Works on (nv,) or (B, nv) arrays (a per-arm law needs (B, nv)). A subclass
    sets ``name`` and gives its spec and law.
    """

    name = "law"

    def __init__(self, spec: Any, law: LinearLaw) -> None:
        self.spec = spec
        self.law = law
        self.nv = law.nv
        self.acceleration: AccelerationInput = law.acceleration
        n, nx = law.nv, law.nx
        nu = len(SIGNALS) * n
        self._nx, self._nu = nx, nu
        self._Gy = cm.transpose_gain(law.output_gain()[..., :nx + nu])  # [C D]
        self._Ft = None if not law.post_output else cm.transpose_gain(law.F[..., n:, :])
        self._Gx = cm.transpose_gain(law.state_gain())
        self._apply = cm.gain_applier(self._Gx)
        self._sat = cm.Saturation(law.tau_limit) if law.tau_limit is not None else None
        self._phase = 0  # 0: not reset, 1: ready for step, 2: waiting for commit

    @property
    def ideal_gain(self) -> np.ndarray | None:
        """G of tau = tau0 - G a for ``acceleration == "ideal"``, else None."""
        return self.law.ideal_gain

    @property
    def disturbance_estimate(self) -> np.ndarray | None:
        """The law's d_hat output of the last step [N m] (None without one)."""
        if not self.law.has_estimate or not self._phase:
            return None
        return self._dhat

    @property
    def state(self) -> np.ndarray | None:
        """The law's state x for the next step (a view; None before reset)."""
        return self._xut[..., :self._nx] if self._phase else None

    def reset(self, q0: np.ndarray, v0: np.ndarray) -> None:
        q0, v0 = np.asarray(q0, dtype=np.float64), np.asarray(v0, dtype=np.float64)
        shape = cm.check_state_shape("q0", q0, self.nv, self.law.batch)
        cm.check_state_shape("v0", v0, self.nv, self.law.batch)
        n, nx, nu = self.nv, self._nx, self._nu
        lead = shape[:-1]
        self._xut = np.zeros(lead + (nx + nu + n,))  # [x | u | tau_applied]
        self._xu = self._xut[..., :nx + nu]
        self._u = self._xut[..., nx:nx + nu]
        self._a = self._xut[..., nx + 5 * n:nx + 6 * n]
        self._tau_app = self._xut[..., nx + nu:]
        self._xut[..., :nx] = self.law.initial_state(q0, v0)
        self._x_next = np.zeros(lead + (nx,))
        self._y = np.zeros(lead + (len(self.law.outputs) * n,))
        self._tau = self._y[..., :n]
        self._dhat = self._y[..., n:2 * n]
        self._phase = 1

    def step(self, measurement: Measurement, reference: ReferenceSample) -> np.ndarray:
        if self._phase != 1:
            raise cm.not_ready(self._phase, self.name)
        r, m = reference, measurement
        n = self.nv
        u = self._u
        for i, src in enumerate((r.q, r.v, r.a, m.q, m.v)):
            u[..., i * n:(i + 1) * n] = src
        if self.acceleration == "sensor":
            if m.a is None:
                raise SimulationError(f"{self.name}: acceleration='sensor' needs "
                                      "measurement.a, got None")
            self._a[...] = m.a
        self._apply(self._xu, self._Gy, out=self._y)
        if self._sat is not None:
            self._sat(self._tau)
        self._phase = 2
        return self._tau

    def commit(self, tau_applied: np.ndarray) -> None:
        """Advance the law's state with the torque actually applied."""
        self._tau_app[...] = tau_applied
        if self._Ft is not None:
            self._dhat += self._apply(self._tau_app, self._Ft, out=np.empty_like(self._dhat))
        if self._nx:
            self._apply(self._xut, self._Gx, out=self._x_next)
            self._xut[..., :self._nx] = self._x_next
        self._phase = 1
