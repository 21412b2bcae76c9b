"""Discrete-time closed loops: a linear(ised) plant, ZOH-discretised exactly, with a controller.

The plant is linear in the deviation y from a configuration q0 (joint coordinates, (nv,)):

    M y'' + B y' + Kg y = u            (continuous time, u held constant over each period)

with M = M(q0), B the viscous friction (diagonal; Coulomb friction is dropped) and Kg =
dG/dq(q0) (zero when gravity is compensated, the default). Coriolis terms vanish to first
order about v = 0, and dM/dq y'' vanishes at an equilibrium. The plant is discretised
over T by the matrix exponential of the augmented matrix [[Ac, Bc], [0, 0]] T (no
approximation), giving x_{k+1} = Ad x_k + Bd u_k with x = [y; v].

Every controller is written as

    u_k     = Lx x_k + Lc c_k
    c_{k+1} = Nx x_k + Nc c_k

with c its own discrete state (delayed torque, filter states), so the closed loop is
z_{k+1} = A z_k with z = [x; c] and A = [[Ad + Bd Lx, Bd Lc], [Nx, Nc]]. The regulated
reference is y = 0 (q_d = q0, q̇_d = q̈_d = 0), so e = -y, ė = -v and
Ū = Kd ė + Kp e = F0 x with F0 = -[Kp, Kd]. The exact discrete equations of each
controller are listed in ``docs/analysis.md``; they are those of ``tddob.controllers``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from tddob import _validate as val
from tddob.analysis.spec import (
    _SPEC_FIELDS,
    ACCEL_SOURCES,
    LOOP_CONTROLLERS,
    LoopSpec,
    spec_from,
)
from tddob.errors import ConfigError

if TYPE_CHECKING:
    from tddob.model.robot import Robot

__all__ = [
    "LOOP_CONTROLLERS", "ACCEL_SOURCES", "LinearPlant", "LoopSpec", "Linearization",
    "discretize", "closed_loop", "linearize", "linearize_scalar", "gravity_stiffness",
]

_GRAVITY: tuple[str, ...] = ("compensated", "linearised")


# ------------------------------------------------------------------------------- plant
@dataclass(frozen=True)
class LinearPlant:
    """The plant linearised about q0: M y'' + B y' + Kg y = u.

    Attributes:
        M: (nv, nv) inertia M(q0) [kg m^2], SPD.
        B: (nv, nv) viscous friction [N m s/rad] (diagonal in practice; any PSD accepted).
        Kg: (nv, nv) gravity stiffness dG/dq(q0) [N m/rad]; zeros when compensated.
        q0: (nv,) the configuration in joint coordinates, or None (scalar design form).
        label: where it came from (robot name / "scalar").
    """

    M: np.ndarray
    B: np.ndarray
    Kg: np.ndarray
    q0: np.ndarray | None = None
    label: str = ""

    def __post_init__(self) -> None:
        M = np.atleast_2d(np.asarray(self.M, dtype=float))
        n = M.shape[0]
        object.__setattr__(self, "M", val.spd_matrix("M", M, n))
        B = _check_viscous(self.B, n)
        Kg = val.finite_array("Kg", np.atleast_2d(np.asarray(self.Kg, dtype=float)), (n, n))
        Kg.setflags(write=False)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "Kg", Kg)
        if self.q0 is not None:
            q0 = val.finite_array("q0", self.q0, (n,))
            q0.setflags(write=False)
            object.__setattr__(self, "q0", q0)

    @property
    def nv(self) -> int:
        return int(self.M.shape[0])

    @classmethod
    def scalar(cls, m: float, b: float = 0.0, kg: float = 0.0) -> LinearPlant:
        """One joint: m y'' + b y' + kg y = u (m [kg m^2], b [N m s/rad], kg [N m/rad])."""
        m = val.positive_scalar("m", m)
        b = val.nonnegative_scalar("b", b)
        kg = float(val.finite_array("kg", kg, ()))
        return cls(np.array([[m]]), np.array([[b]]), np.array([[kg]]), label="scalar")

    @classmethod
    def from_robot(cls, robot: Robot, q: Any, *, viscous: Any = 0.0,
                   gravity: str = "compensated") -> LinearPlant:
        """Linearise ``robot`` about the joint coordinates ``q`` (nv,).

        Args:
            viscous: viscous friction per joint [N m s/rad], scalar or (nv,) (the Coulomb
                part of a friction model has no linearisation and is dropped).
            gravity: "compensated" (Kg = 0) or "linearised" (Kg = dG/dq(q), Pinocchio's
                analytical derivative).
        """
        theta = val.finite_array("q", q, (robot.nv,))
        gravity = val.choice("gravity", gravity, _GRAVITY)
        b = val.joint_vector("viscous", viscous, robot.nv, minimum=0.0)
        qc = robot.configuration(theta)
        M = robot.mass_matrix(qc)
        Kg = gravity_stiffness(robot, theta) if gravity == "linearised" else np.zeros_like(M)
        return cls(M, np.diag(b), Kg, q0=theta, label=f"{robot.name} ({gravity} gravity)")

    def with_viscous(self, b: Any) -> LinearPlant:
        """The same plant with viscous friction b (scalar or (nv,)) on every joint: what
        ``replace(self, B=diag(b))`` gives, with B's check alone (the other fields passed
        theirs when this plant was made and each returns its own output unchanged, M's
        symmetrisation verified here bit for bit; else the whole replace runs)."""
        B = np.diag(val.joint_vector("b", b, self.nv, minimum=0.0))
        M = self.M
        if (0.5 * M + 0.5 * M.T).tobytes() != M.tobytes():
            return replace(self, B=B)
        new = copy.copy(self)
        object.__setattr__(new, "B", _check_viscous(B, self.nv))
        return new


def _check_viscous(value: Any, n: int) -> np.ndarray:
    """LinearPlant's B: finite (n, n), at most 1e150, positive semi-definite; read-only."""
    B = val.finite_array("B", np.atleast_2d(np.asarray(value, dtype=float)), (n, n))
    if np.max(np.abs(B)) > 1e150:  # beyond this its products (B + B^T, M^-1 B T) overflow
        raise ConfigError(f"B: the viscous friction is absurdly large (max |B| = "
                          f"{float(np.max(np.abs(B))):.3g}; expected <= 1e150)")
    if np.min(np.linalg.eigvalsh(0.5 * (B + B.T))) < -1e-12 * max(1.0, np.abs(B).max()):
        raise ConfigError(f"B: expected a positive semi-definite viscous matrix, "
                          f"got {B.tolist()}")
    B.setflags(write=False)
    return B


def gravity_stiffness(robot: Robot, q: Any, *, method: str = "analytic",
                      eps: float = 1e-6) -> np.ndarray:
    """dG/dq at joint coordinates q (nv,): (nv, nv) [N m/rad].

    ``method="analytic"`` uses ``pinocchio.computeGeneralizedGravityDerivatives``;
    ``"fd"`` central finite differences of ``robot.gravity`` (the two are tested equal;
    an arm with mimic joints takes ``"fd"``: Pinocchio's derivatives have no mimic joint).
    """
    import pinocchio as pin

    theta = val.finite_array("q", q, (robot.nv,))
    method = val.choice("method", method, ("analytic", "fd"))
    if method == "analytic" and not len(robot.model.mimicking_joints):
        qc = robot.configuration(theta)
        data = robot.model.createData()
        return np.array(pin.computeGeneralizedGravityDerivatives(robot.model, data, qc))
    K = np.empty((robot.nv, robot.nv))
    for j in range(robot.nv):
        d = np.zeros(robot.nv)
        d[j] = eps
        K[:, j] = (robot.gravity(robot.configuration(theta + d))
                   - robot.gravity(robot.configuration(theta - d))) / (2 * eps)
    return K


#: the last discretisations (a run's verdict linearises, then its margins rebuild the
#: same loop: one matrix exponential instead of three), keyed by the plant's bytes and T
_DISCRETE: dict[tuple[bytes, bytes, bytes, float], tuple[np.ndarray, np.ndarray]] = {}
_DISCRETE_MAX = 16


def discretize(plant: LinearPlant, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: (Ad (2n, 2n), Bd (2n, n)) over T [s].

    The arrays are read-only (the last few are remembered and shared)."""
    T = val.positive_scalar("T", T)
    key = (plant.M.tobytes(), plant.B.tobytes(), plant.Kg.tobytes(), T)
    hit = _DISCRETE.get(key)
    if hit is not None:
        return hit
    out = _discretize(plant, T)
    for a in out:
        a.setflags(write=False)
    if len(_DISCRETE) >= _DISCRETE_MAX:
        _DISCRETE.pop(next(iter(_DISCRETE)))
    _DISCRETE[key] = out
    return out


def _discretize(plant: LinearPlant, T: float) -> tuple[np.ndarray, np.ndarray]:
    from scipy.linalg import expm

    n = plant.nv
    Minv = np.linalg.inv(plant.M)
    Z = np.zeros((3 * n, 3 * n))
    with np.errstate(all="ignore"):
        Z[:n, n:2 * n] = np.eye(n)
        Z[n:2 * n, :n] = -Minv @ plant.Kg
        Z[n:2 * n, n:2 * n] = -Minv @ plant.B
        Z[n:2 * n, 2 * n:] = Minv
        ZT = Z * T
    if not np.all(np.isfinite(ZT)):
        raise ConfigError(f"plant: its continuous dynamics times T = {T:g} s overflow (is the "
                          "viscous friction or the stiffness absurdly large?)")
    try:
        with np.errstate(all="ignore"):
            E = expm(ZT)
    except (ValueError, np.linalg.LinAlgError) as e:
        raise ConfigError(f"plant: its zero-order-hold discretisation at T = {T:g} s fails "
                          f"({e}); is the viscous friction or the stiffness absurdly large?") from e
    if not np.all(np.isfinite(E)):
        raise ConfigError(f"plant: its zero-order-hold discretisation at T = {T:g} s "
                          "overflows (is the viscous friction or the stiffness absurdly large?)")
    return E[:2 * n, :2 * n], E[:2 * n, 2 * n:]


def controller_law(spec: LoopSpec, plant: LinearPlant) -> Any:
    """The :class:`~tddob.controllers.linear.LinearLaw` the analysis closes (from the
    registry: the controller's own law, or an oracle's linearisation at the plant's M, Kg)."""
    from tddob.controllers import CONTROLLERS, linear_law

    info = CONTROLLERS[spec.controller]
    known = {f: getattr(spec, f) for f in info.params if f in _SPEC_FIELDS}
    params = {**known, **{k: v for k, v in spec.params.items() if k in info.params}}
    params.pop("feedforward", None)  # M̂ q̈_d: no effect on the regulation loop
    return linear_law(spec.controller, nv=spec.nv, Mhat=spec.Mhat, T=spec.T, Kp=spec.Kp,
                      Kd=spec.Kd, M=plant.M, Kg=plant.Kg, **params)


def _memory_block(law: Any) -> slice | None:
    """The state block that is exactly the applied torque of the last period (A, B rows
    zero, E = I), or None."""
    n = law.nv
    for name in law.states:
        sl = law.state_block(name)
        if (not np.any(law.A[sl]) and not np.any(law.B[sl])
                and np.array_equal(law.E[sl], np.eye(n))):
            return sl
    return None


def _controller_blocks(spec: LoopSpec, plant: LinearPlant, law: Any = None) -> tuple[
        np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """(Lx, Lc, Nx, Nc, names): :func:`controller_parts` with the applied torque u."""
    Lx, Lc, N0x, N0c, Ec, names = controller_parts(spec, plant, law)
    return Lx, Lc, N0x + Ec @ Lx, N0c + Ec @ Lc, names


#: per plant object, the last few: (plant, M^-1, H = -[Kg, B], M^-1 H), read-only
_PLANT_PARTS: dict[int, tuple[LinearPlant, np.ndarray, np.ndarray, np.ndarray]] = {}


def _plant_parts(plant: LinearPlant) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M^-1, H, M^-1 H) of ``plant`` (M a = u + H x), computed once per plant object (a
    scan over a controller's parameters closes the same plant hundreds of times)."""
    hit = _PLANT_PARTS.get(id(plant))
    if hit is not None and hit[0] is plant:
        return hit[1], hit[2], hit[3]
    Minv = np.linalg.inv(plant.M)
    H = -np.hstack([plant.Kg, plant.B])
    MinvH = Minv @ H
    for a in (Minv, H, MinvH):
        a.setflags(write=False)
    if len(_PLANT_PARTS) >= 16:
        _PLANT_PARTS.clear()
    _PLANT_PARTS[id(plant)] = (plant, Minv, H, MinvH)
    return Minv, H, MinvH


def controller_parts(spec: LoopSpec, plant: LinearPlant, law: Any = None) -> tuple[
        np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """(Lx, Lc, N0x, N0c, Ec, names of the controller states) of the command
    u = Lx x + Lc c and c+ = N0x x + N0c c + Ec tau_applied (tau_applied = u but for a
    held torque, :mod:`tddob.analysis.interface`), derived from the controller's LinearLaw
    with the reference at rest (q_d = q0): its
    signals are q = y, v, and a (the accelerometer reads M^-1 (u_{k-1} + H x), the ideal
    loop closes (M + G) a = tau0 + H x). ``law``: :func:`controller_law` of (spec, plant)
    when the caller has it already (it reads the plant's M and Kg only, not B)."""
    if law is None:
        law = controller_law(spec, plant)
    n, nx = plant.nv, law.nx
    M = plant.M
    Minv, H, MinvH = _plant_parts(plant)  # M a = u + H x  (plant acceleration, linear part)
    cq, cv, ca = (law.signal_columns(s) for s in ("q", "v", "a"))
    mem = _memory_block(law) if law.acceleration == "sensor" else None
    extra = n if law.acceleration == "sensor" and mem is None else 0  # a state p = u_{k-1}
    nc = nx + extra
    names = list(law.states) + (["u_prev"] if extra else [])
    # a = Ax x + Ac c (z = [x; c]); zero when the law reads no accelerometer
    Ax, Ac = np.zeros((n, 2 * n)), np.zeros((n, nc))
    if law.acceleration == "sensor":
        Ax = MinvH
        Pc = np.zeros((n, nc))
        if mem is not None:
            Pc[:, mem] = np.eye(n)
        else:
            Pc[:, nx:] = np.eye(n)
        Ac = Minv @ Pc

    def signals(Dm: np.ndarray, Cm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cm c + Dm u as (of x, of c), with u's q, v, a substituted."""
        of_x = np.hstack([Dm[:, cq], Dm[:, cv]]) + Dm[:, ca] @ Ax
        of_c = np.hstack([Cm, np.zeros((Cm.shape[0], extra))]) + Dm[:, ca] @ Ac
        return of_x, of_c

    Lx, Lc = signals(law.D[:n], law.C[:n])
    if law.acceleration == "ideal":  # tau = tau0 - G a, (M + G) a = tau0 + H x
        G = np.asarray(law.ideal_gain, dtype=float)
        S = np.linalg.inv(M + G)
        P = np.eye(n) - G @ S
        Lx, Lc = P @ Lx - G @ S @ H, P @ Lc
    N0x, N0c = signals(law.B, law.A)
    Ec = np.asarray(law.E, dtype=float)
    if extra:  # u_prev, the accelerometer's memory, is the applied torque
        N0x, N0c = np.vstack([N0x, np.zeros_like(Lx)]), np.vstack([N0c, np.zeros_like(Lc)])
        Ec = np.vstack([Ec, np.eye(n)])
    return Lx, Lc, N0x, N0c, Ec, names


def closed_loop(spec: LoopSpec, plant: LinearPlant) -> tuple[np.ndarray, list[str]]:
    """The discrete closed-loop matrix A and its state layout (names, one per entry)."""
    if spec.nv != plant.nv:
        raise ConfigError(f"spec: expected {plant.nv} joints like the plant, got {spec.nv}")
    n = plant.nv
    Ad, Bd = discretize(plant, spec.T)
    Lx, Lc, Nx, Nc, names = _controller_blocks(spec, plant)
    top = np.hstack([Ad + Bd @ Lx, Bd @ Lc])
    A = np.vstack([top, np.hstack([Nx, Nc])]) if Nc.size else top
    layout = [f"{s}[{j}]" for s in ["y", "v", *names] for j in range(n)]
    return A, layout


# ------------------------------------------------------------------------ linearize
@dataclass(frozen=True)
class Linearization:
    """The closed loop z_{k+1} = A z_k and its eigen summary.

    Attributes:
        A: (N, N) discrete state matrix.
        eigenvalues: (N,) complex, sorted by decreasing modulus.
        rho: spectral radius max |lambda|.
        growth: dominant growth rate ln(rho) / T [1/s] (< 0: decays).
        freq: oscillation frequency of the dominant eigenvalue |arg lambda| / (2 pi T) [Hz]
            (the Nyquist frequency 1/(2T) for a negative real one).
        stable: rho < 1.
        layout: the name of each state entry ("y[0]", "v[1]", "u_prev[0]", ...).
        spec, plant: what was linearised.
    """

    A: np.ndarray
    eigenvalues: np.ndarray
    rho: float
    growth: float
    freq: float
    stable: bool
    layout: list[str]
    spec: LoopSpec
    plant: LinearPlant

    @property
    def T(self) -> float:
        return self.spec.T

    def summary(self) -> dict[str, Any]:
        """JSON-ready: controller, rho, growth [1/s], freq [Hz], stable, time constant."""
        return {"controller": self.spec.label, "T": self.spec.T, "rho": self.rho,
                "growth": self.growth, "freq": self.freq, "stable": self.stable,
                "doubling_or_halving_time": (math.log(2) / abs(self.growth)
                                             if self.growth != 0 else math.inf),
                "q": None if self.plant.q0 is None else self.plant.q0.tolist()}


def eigen_summary(A: np.ndarray, T: float) -> tuple[np.ndarray, float, float, float]:
    """(eigenvalues sorted by decreasing modulus, rho, growth [1/s], freq [Hz])."""
    lam = np.linalg.eigvals(A)
    order = np.lexsort((-np.abs(np.angle(lam)), -np.abs(lam)))
    lam = lam[order]
    rho = float(np.abs(lam[0]))
    growth = math.log(rho) / T if rho > 0 else -math.inf
    freq = float(abs(np.angle(lam[0]))) / (2 * math.pi * T)
    return lam, rho, growth, freq


def linearize(spec: Any, plant: LinearPlant, **overrides: Any) -> Linearization:
    """The discrete closed loop of a controller with a linear(ised) plant.

    Args:
        spec: a :class:`LoopSpec`, or a controller / controller spec from
            ``tddob.controllers`` (converted by :func:`tddob.analysis.spec_from`).
        plant: from :meth:`LinearPlant.scalar` or :meth:`LinearPlant.from_robot`.
        **overrides: LoopSpec fields to replace (e.g. ``T=5e-3``, ``K=2``).

    Returns:
        A :class:`Linearization` (A, eigenvalues, rho, growth, freq, stable, layout).
    """
    if not isinstance(spec, LoopSpec):
        spec = spec_from(spec)
    if overrides:
        spec = replace(spec, **overrides)
    if not isinstance(plant, LinearPlant):
        raise ConfigError(f"plant: expected a LinearPlant, got {type(plant).__name__}")
    A, layout = closed_loop(spec, plant)
    lam, rho, growth, freq = eigen_summary(A, spec.T)
    A.setflags(write=False)
    return Linearization(A=A, eigenvalues=lam, rho=rho, growth=growth, freq=freq,
                         stable=bool(rho < 1.0), layout=layout, spec=spec, plant=plant)


def linearize_scalar(controller: str, *, m: float, mhat: float, T: float, kp: float = 80.0,
                     kd: float = 40.0, b: float = 0.0, kg: float = 0.0,
                     **params: Any) -> Linearization:
    """Per-joint design form: plant m y'' + b y' + kg y = u, estimate m̂ = ``mhat``.

    ``params`` are the other :class:`LoopSpec` fields (K, D, K_side, accel, estimator,
    accel_cutoff, g).
    """
    plant = LinearPlant.scalar(m, b, kg)
    mhat = val.positive_scalar("mhat", mhat)
    spec = LoopSpec(controller, np.array([[mhat]]), T, Kp=kp, Kd=kd, **params)
    return linearize(spec, plant)
