"""The plant: a Robot plus what the controller does not know about it.

A :class:`Plant` adds to the rigid-body dynamics of a :class:`~tddob.model.robot.Robot`

* joint friction (:class:`Friction`: Coulomb + viscous, optional smooth sign and Stribeck),
* actuator torque limits (none, the URDF effort limits, or user values),
* external torque disturbances (:class:`StepDisturbance`, :class:`SinusoidDisturbance`,
  or any callable of t),
* sensors (:class:`Sensors`: position / velocity noise, encoder quantisation, velocity by
  differencing positions, an accelerometer), all drawn from one ``numpy`` Generator,
* the real interface between the law and the drive (:class:`Interface`: a torque-rate
  limit, a drive that adds gravity compensation itself, period jitter and missed cycles;
  the rules are :mod:`tddob.loop.contract`'s, the same on every loop strategy).

The plant's equation of motion, in joint coordinates (nv,), is::

    M(q) a + h(q, v) + f(v) = tau_applied + d(t)

so the friction f opposes motion and the disturbance d is an external torque acting *with*
the actuators. Model mismatch (payload, scaled masses) is a Robot variant
(:meth:`Robot.with_payload`, :meth:`Robot.with_scaled_inertia`): the controller's M̂ comes
from the nominal arm, the plant carries the variant.

Friction and chattering. With the hard sign (``smooth_velocity=None``) f(0) = 0, and
for v != 0 the Coulomb term is ±Fc. An explicit integrator does not stop a joint at
v = 0: where |tau - h| < Fc the velocity flips sign every sub-step, f alternates
between ±Fc and the joint "chatters" about rest with a velocity amplitude of the order
of h (M^-1 Fc)_i (h = T / substeps; measured on the two-link arm without gravity at
T = 1 ms: 0.014 and 0.024 rad/s, against h Fc (M^-1)_ii = 0.006 and 0.031). More
``substeps`` shrink that amplitude about proportionally (10 sub-steps: 4e-4 and
2.4e-3 rad/s) but never remove it; ``smooth_velocity`` = v_s replaces sgn(v) by
tanh(v / v_s), which removes the chattering once v_s is well above that amplitude
(v_s = 0.05 rad/s: |v| ~ 1e-6 rad/s), at the price of a friction that is viscous-like
(slope Fc / v_s) rather than sticking near rest.
The friction logged by the simulator is the value at each sampling instant, so on a
chattering joint the logged friction jumps between about ±Fc (the paper's Fig. 6 shows
the same ±5 N m switching at rest).

The small pure functions (:func:`friction_torque`, :func:`quantise`) work on the last
axis, so they serve one arm (nv,) or a batch (B, nv) alike.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from tddob import _validate as val
from tddob.errors import ConfigError, ShapeError
from tddob.model.robot import Robot

__all__ = [
    "Friction",
    "Stribeck",
    "StepDisturbance",
    "SinusoidDisturbance",
    "Sensors",
    "Interface",
    "Plant",
    "friction_torque",
    "quantise",
    "sign_or_tanh",
]

ArrayLike = Any


def _per_joint_or_scalar(name: str, value: Any, *, minimum: float | None = 0.0,
                         strict: bool = False) -> float | tuple[float, ...]:
    """A scalar or a 1-D sequence, validated, stored as a float or a tuple (hashable)."""
    arr = val.finite_array(name, value)
    if arr.ndim > 1:
        raise ShapeError(f"{name}: expected a scalar or a 1-D sequence, got shape {arr.shape}")
    if minimum is not None:
        bad = arr <= minimum if strict else arr < minimum
        if np.any(bad):
            op = ">" if strict else ">="
            raise ConfigError(f"{name}: expected every entry {op} {minimum}, got {arr.tolist()}")
    return float(arr) if arr.ndim == 0 else tuple(float(x) for x in arr)


# ---------------------------------------------------------------------------- friction
@dataclass(frozen=True)
class Stribeck:
    """The Stribeck effect: friction falls from the static level Fs to Fc as |v| grows.

    The Coulomb level becomes Fc + (Fs - Fc) exp(-(v / vs)^2).

    Attributes:
        Fs: static (breakaway) friction [N m], scalar or (nv,), >= Fc.
        vs: Stribeck velocity [rad/s], scalar or (nv,), > 0.
    """

    Fs: float | tuple[float, ...]
    vs: float | tuple[float, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "Fs", _per_joint_or_scalar("Fs", self.Fs))
        object.__setattr__(self, "vs", _per_joint_or_scalar("vs", self.vs, strict=True))


@dataclass(frozen=True)
class Friction:
    """Joint friction f(v) = Fc sgn(v) + Fv v (the paper's eq. 22: Fc = 5, Fv = 3).

    Attributes:
        Fc: Coulomb level [N m], scalar or (nv,), >= 0.
        Fv: viscous coefficient [N m s/rad], scalar or (nv,), >= 0.
        smooth_velocity: if given, sgn(v) is replaced by tanh(v / smooth_velocity)
            [rad/s] (see the module docstring on chattering); None keeps the hard sign
            with sgn(0) = 0.
        stribeck: an optional :class:`Stribeck` term (Fs >= Fc checked against Fc).
    """

    Fc: float | tuple[float, ...] = 0.0
    Fv: float | tuple[float, ...] = 0.0
    smooth_velocity: float | None = None
    stribeck: Stribeck | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "Fc", _per_joint_or_scalar("Fc", self.Fc))
        object.__setattr__(self, "Fv", _per_joint_or_scalar("Fv", self.Fv))
        if self.smooth_velocity is not None:
            object.__setattr__(self, "smooth_velocity",
                               val.positive_scalar("smooth_velocity", self.smooth_velocity))
        if self.stribeck is not None:
            if not isinstance(self.stribeck, Stribeck):
                raise ConfigError(f"stribeck: expected a Stribeck or None, "
                                  f"got {type(self.stribeck).__name__}")
            Fs, Fc = np.asarray(self.stribeck.Fs), np.asarray(self.Fc)
            try:
                low = bool(np.any(Fs < Fc))
            except ValueError:
                raise ShapeError(f"stribeck.Fs: shape {Fs.shape} does not match Fc's "
                                 f"{Fc.shape}") from None
            if low:
                raise ConfigError(f"stribeck.Fs: expected >= Fc = {self.Fc}, "
                                  f"got {self.stribeck.Fs}")

    @classmethod
    def paper(cls) -> Friction:
        """The paper's eq. (22): f = 5 sgn(q̇) + 3 q̇ on every joint."""
        return cls(Fc=5.0, Fv=3.0)

    def to_dict(self) -> dict[str, Any]:
        return {"Fc": _jsonable(self.Fc), "Fv": _jsonable(self.Fv),
                "smooth_velocity": self.smooth_velocity,
                "stribeck": None if self.stribeck is None else
                {"Fs": _jsonable(self.stribeck.Fs), "vs": _jsonable(self.stribeck.vs)}}


def sign_or_tanh(v: np.ndarray, smooth_velocity: float | None, out: np.ndarray) -> np.ndarray:
    """sgn(v) (with sgn(0) = 0) or tanh(v / smooth_velocity), written into ``out``."""
    if smooth_velocity is None:
        return np.sign(v, out=out)
    np.multiply(v, 1.0 / smooth_velocity, out=out)
    return np.tanh(out, out=out)


def friction_torque(v: np.ndarray, Fc: ArrayLike, Fv: ArrayLike, *,
                    smooth_velocity: float | None = None, Fs: ArrayLike = None,
                    vs: ArrayLike = None, out: np.ndarray | None = None) -> np.ndarray:
    """f(v) = c(v) s(v) + Fv v on the last axis, (nv,) or (B, nv) [N m].

    s(v) = sgn(v) or tanh(v / smooth_velocity); c(v) = Fc, or with a Stribeck term
    Fc + (Fs - Fc) exp(-(v / vs)^2).
    """
    if out is None:
        out = np.empty_like(v, dtype=np.float64)
    sign_or_tanh(v, smooth_velocity, out)
    if Fs is None:
        out *= Fc
    else:
        level = Fc + (np.asarray(Fs) - Fc) * np.exp(-np.square(v / np.asarray(vs)))
        out *= level
    out += np.multiply(v, Fv)
    return out


class _FrictionKernel:
    """Friction bound to one arm: preallocated scratch, no validation per call."""

    __slots__ = ("Fc", "Fv", "smooth", "Fs", "vs", "tmp", "plain")

    Fs: np.ndarray | None
    vs: np.ndarray | None

    def __init__(self, friction: Friction, nv: int) -> None:
        self.Fc = np.array(val.joint_vector("Fc", friction.Fc, nv))
        self.Fv = np.array(val.joint_vector("Fv", friction.Fv, nv))
        self.smooth = friction.smooth_velocity
        if friction.stribeck is not None:
            self.Fs = np.array(val.joint_vector("stribeck.Fs", friction.stribeck.Fs, nv))
            self.vs = np.array(val.joint_vector("stribeck.vs", friction.stribeck.vs, nv))
        else:
            self.Fs = self.vs = None
        self.tmp = np.empty(nv)
        self.plain = self.Fs is None

    @property
    def level(self) -> np.ndarray:
        """L of f = L g(v) + Fv v with g = :meth:`nonlinear` (Fc, or ones with Stribeck)."""
        return self.Fc if self.plain else np.ones_like(self.Fc)

    def nonlinear(self, v: np.ndarray, out: np.ndarray) -> None:
        """g(v): sgn / tanh (plain; Fc is in :attr:`level`) or c(v) s(v) (Stribeck)."""
        if self.plain:
            sign_or_tanh(v, self.smooth, out)
        else:
            friction_torque(v, self.Fc, 0.0, smooth_velocity=self.smooth, Fs=self.Fs,
                            vs=self.vs, out=out)

    def __call__(self, v: np.ndarray, out: np.ndarray) -> None:
        if self.plain:
            sign_or_tanh(v, self.smooth, out)
            out *= self.Fc
            np.multiply(v, self.Fv, out=self.tmp)
            out += self.tmp
        else:
            friction_torque(v, self.Fc, self.Fv, smooth_velocity=self.smooth, Fs=self.Fs,
                            vs=self.vs, out=out)


# ------------------------------------------------------------------------ disturbances
@dataclass(frozen=True)
class StepDisturbance:
    """d(t) = value for t >= t0, else 0 [N m].

    Attributes:
        value: scalar or (nv,) [N m].
        t0: switch-on time [s], >= 0.
    """

    value: float | tuple[float, ...]
    t0: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "value", _per_joint_or_scalar("value", self.value, minimum=None))
        object.__setattr__(self, "t0", val.nonnegative_scalar("t0", self.t0))

    def fill(self, t: float, out: np.ndarray) -> None:
        """Write d(t) into ``out`` (nv,)."""
        if t >= self.t0:
            out[...] = self.value
        else:
            out.fill(0.0)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "step", "value": _jsonable(self.value), "t0": self.t0}


@dataclass(frozen=True)
class SinusoidDisturbance:
    """d(t) = offset + amplitude sin(2 pi freq t + phase) [N m].

    Attributes:
        amplitude: scalar or (nv,) [N m].
        freq: frequency [Hz], scalar or (nv,), >= 0.
        phase: [rad], scalar or (nv,).
        offset: constant part [N m], scalar or (nv,).
    """

    amplitude: float | tuple[float, ...]
    freq: float | tuple[float, ...]
    phase: float | tuple[float, ...] = 0.0
    offset: float | tuple[float, ...] = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude",
                           _per_joint_or_scalar("amplitude", self.amplitude, minimum=None))
        object.__setattr__(self, "freq", _per_joint_or_scalar("freq", self.freq))
        object.__setattr__(self, "phase", _per_joint_or_scalar("phase", self.phase, minimum=None))
        object.__setattr__(self, "offset",
                           _per_joint_or_scalar("offset", self.offset, minimum=None))

    def fill(self, t: float, out: np.ndarray) -> None:
        out[...] = np.add(self.offset, np.multiply(self.amplitude, np.sin(
            np.add(np.multiply(2.0 * math.pi * t, self.freq), self.phase))))

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "sinusoid", "amplitude": _jsonable(self.amplitude),
                "freq": _jsonable(self.freq), "phase": _jsonable(self.phase),
                "offset": _jsonable(self.offset)}


class _CallableDisturbance:
    __slots__ = ("fn",)

    def __init__(self, fn: Callable[[float], Any]) -> None:
        self.fn = fn

    def fill(self, t: float, out: np.ndarray) -> None:
        out[...] = self.fn(t)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "callable", "repr": repr(self.fn)[:120]}


class _DisturbanceKernel:
    """The sum of the plant's disturbance terms at t, written into ``out``."""

    __slots__ = ("terms", "tmp", "single")

    def __init__(self, terms: Sequence[Any], nv: int) -> None:
        self.terms = tuple(terms)
        self.tmp = np.empty(nv)
        self.single = len(self.terms) == 1

    def __call__(self, t: float, out: np.ndarray) -> None:
        if self.single:
            self.terms[0].fill(t, out)
            return
        out.fill(0.0)
        for term in self.terms:
            term.fill(t, self.tmp)
            out += self.tmp


# ---------------------------------------------------------------------------- sensors
def quantise(x: np.ndarray, resolution: ArrayLike, out: np.ndarray | None = None) -> np.ndarray:
    """Round ``x`` to the nearest multiple of ``resolution`` (an encoder), last axis."""
    if out is None:
        out = np.empty_like(x, dtype=np.float64)
    np.divide(x, resolution, out=out)
    np.rint(out, out=out)
    out *= resolution
    return out


@dataclass(frozen=True)
class Sensors:
    """What the encoders, tachometers and accelerometers report (noise is Gaussian).

    Position: theta + N(0, position_noise^2), then quantised to the encoder resolution.
    Velocity: ``"measured"`` -> v + N(0, velocity_noise^2); ``"difference"`` -> the
    backward difference of the measured positions over T, plus the same velocity noise
    (at t = 0 the previous position is taken as theta_0 - T v_0, so the first difference
    is v_0 plus noise). Acceleration (only for controllers with
    ``acceleration == "sensor"``): the plant's acceleration at t_k (caused by the torque
    held over the previous period) + N(0, acceleration_noise^2).

    All draws come from the one Generator the simulator builds from its ``seed``, in
    the order position, velocity, acceleration at each sampling instant.

    Attributes:
        position_noise: std [rad or m], scalar or (nv,), >= 0.
        velocity_noise: std [rad/s], scalar or (nv,), >= 0.
        acceleration_noise: std [rad/s^2], scalar or (nv,), >= 0.
        counts_per_rev: encoder counts per revolution (resolution 2 pi / counts, for
            revolute joints), or None.
        resolution: the encoder step per joint [rad or m] (scalar or (nv,)), an
            alternative to counts_per_rev for prismatic joints; None for none.
        velocity: ``"measured"`` or ``"difference"``.
    """

    position_noise: float | tuple[float, ...] = 0.0
    velocity_noise: float | tuple[float, ...] = 0.0
    acceleration_noise: float | tuple[float, ...] = 0.0
    counts_per_rev: int | None = None
    resolution: float | tuple[float, ...] | None = None
    velocity: Literal["measured", "difference"] = "measured"

    def __post_init__(self) -> None:
        for name in ("position_noise", "velocity_noise", "acceleration_noise"):
            object.__setattr__(self, name, _per_joint_or_scalar(name, getattr(self, name)))
        if self.counts_per_rev is not None:
            object.__setattr__(self, "counts_per_rev",
                               val.positive_int("counts_per_rev", self.counts_per_rev))
            if self.resolution is not None:
                raise ConfigError("resolution: give counts_per_rev or resolution, not both")
        if self.resolution is not None:
            object.__setattr__(self, "resolution",
                               _per_joint_or_scalar("resolution", self.resolution, strict=True))
        val.choice("velocity", self.velocity, ("measured", "difference"))

    @property
    def step(self) -> float | tuple[float, ...] | None:
        """The encoder resolution [rad or m], or None."""
        if self.counts_per_rev is not None:
            return 2.0 * math.pi / self.counts_per_rev
        return self.resolution

    @property
    def ideal(self) -> bool:
        """True when the positions and velocities are reported exactly."""
        return (self.step is None and self.velocity == "measured"
                and not np.any(self.position_noise) and not np.any(self.velocity_noise))

    def to_dict(self) -> dict[str, Any]:
        return {"position_noise": _jsonable(self.position_noise),
                "velocity_noise": _jsonable(self.velocity_noise),
                "acceleration_noise": _jsonable(self.acceleration_noise),
                "counts_per_rev": self.counts_per_rev,
                "resolution": _jsonable(self.resolution), "velocity": self.velocity}


class SensorState:
    """The sensors of one run: the Generator, scratch buffers, the differencer's memory.

    Built by :meth:`Plant.start_sensors`; ``read`` and ``read_acceleration`` fill
    preallocated outputs and do no validation (they run once per sampling instant). The
    noise is drawn from the run's Generator per chunk of ``CHUNK`` instants, one row per
    instant laid out [position | velocity | acceleration] (the blocks that are noisy):
    the same stream as drawing each instant's noise in that order, on every loop.
    """

    CHUNK = 256

    __slots__ = ("spec", "rng", "T", "pos_std", "vel_std", "acc_std", "res", "diff",
                 "q_prev", "noisy_pos", "noisy_vel", "noisy_acc", "_draws", "_std", "_noise",
                 "_i", "_cur", "_blocks")

    def __init__(self, spec: Sensors, nv: int, T: float, rng: np.random.Generator,
                 accelerometer: bool = False) -> None:
        self.spec = spec
        self.rng = rng
        self.T = T
        self.pos_std = np.array(val.joint_vector("position_noise", spec.position_noise, nv))
        self.vel_std = np.array(val.joint_vector("velocity_noise", spec.velocity_noise, nv))
        self.acc_std = np.array(val.joint_vector("acceleration_noise", spec.acceleration_noise,
                                                 nv))
        step = spec.step
        self.res = None if step is None else np.array(val.joint_vector("resolution", step, nv))
        self.diff = spec.velocity == "difference"
        self.q_prev = np.zeros(nv)
        self.noisy_pos = bool(np.any(self.pos_std))
        self.noisy_vel = bool(np.any(self.vel_std))
        self.noisy_acc = bool(np.any(self.acc_std)) and accelerometer
        blocks = [(name, std) for name, std, on in (
            ("pos", self.pos_std, self.noisy_pos), ("vel", self.vel_std, self.noisy_vel),
            ("acc", self.acc_std, self.noisy_acc)) if on]
        self._std = np.concatenate([std for _, std in blocks]) if blocks else np.zeros(0)
        self._blocks = [name for name, _ in blocks]
        self._draws = np.zeros((0, self._std.size))  # (the first read makes the buffers:
        self._noise: dict[str, list[np.ndarray]] = {}  # the kernel reads none of them)
        self._i = self.CHUNK  # the first read draws a chunk
        self._cur = 0

    def _buffers(self) -> None:
        """The chunk's draws and, per block, one view per row (refilled in place: no
        slicing per read)."""
        nv = self.q_prev.size
        self._draws = np.zeros((self.CHUNK, self._std.size))
        self._noise = {name: [self._draws[r, i * nv:(i + 1) * nv] for r in range(self.CHUNK)]
                       for i, name in enumerate(self._blocks)}

    def _next_instant(self) -> int:
        if self._i == self.CHUNK:
            if not len(self._draws):
                self._buffers()
            if self._std.size:
                self.rng.standard_normal(out=self._draws)
                self._draws *= self._std
            self._i = 0
        self._cur = i = self._i
        self._i = i + 1
        return i

    def reset(self, theta0: np.ndarray, v0: np.ndarray, q_meas: np.ndarray,
              v_meas: np.ndarray) -> None:
        """Take the first reading at t = 0 (fills q_meas / v_meas)."""
        self.read(theta0, v0, q_meas, v_meas, first=True, v_true0=v0)

    def read(self, theta: np.ndarray, v: np.ndarray, q_meas: np.ndarray, v_meas: np.ndarray,
             *, first: bool = False, v_true0: np.ndarray | None = None) -> None:
        """Measured positions and velocities at one sampling instant, in place."""
        i = self._next_instant()
        if self.noisy_pos:
            np.add(theta, self._noise["pos"][i], out=q_meas)
        else:
            np.copyto(q_meas, theta)
        if self.res is not None:
            quantise(q_meas, self.res, out=q_meas)
        if self.diff:
            if first:
                assert v_true0 is not None
                np.multiply(v_true0, -self.T, out=self.q_prev)
                self.q_prev += q_meas
            np.subtract(q_meas, self.q_prev, out=v_meas)
            v_meas *= 1.0 / self.T
            np.copyto(self.q_prev, q_meas)
            if self.noisy_vel:
                v_meas += self._noise["vel"][i]
        elif self.noisy_vel:
            np.add(v, self._noise["vel"][i], out=v_meas)
        else:
            np.copyto(v_meas, v)

    def read_acceleration(self, a_true: np.ndarray, a_meas: np.ndarray) -> None:
        """The accelerometer: a_true plus noise, into ``a_meas`` (after this instant's
        ``read``)."""
        if self.noisy_acc:
            np.add(a_true, self._noise["acc"][self._cur], out=a_meas)
        else:
            np.copyto(a_meas, a_true)


# -------------------------------------------------------------------------- interface
@dataclass(frozen=True)
class Interface:
    """What lies between the law's command and the arm on a real robot (all off by default).

    The rules, the same on every loop strategy, are :mod:`tddob.loop.contract`'s
    (``drive_torque``, ``interface_schedule``, ``late_segments``):

    * ``tau_rate_limit`` [N m/s], scalar or (nv,), > 0: the drive limits the change of the
      applied torque per period to ``tau_rate_limit * T`` against the torque it applied over
      the previous period (0 before the run), after the effort limit, as libfranka's
      ``limitRate`` does against the last command (``kMaxTorqueRate`` = 1000 N m/s on a
      Panda); the instants where it acted are counted (``metadata["interface"]``).
    * ``drive_gravity``: the drive adds g(q_k) (of the plant's arm, evaluated at the sampling
      instant and held over the period) to the torque it applies, as Franka's does
      (libfranka's ``Torques`` are "joint-level torque commands without gravity and
      friction"): the law then commands torque without gravity. The limits apply to the
      commanded part (as libfranka's ``limitRate`` does); ``tau_applied`` is that part
      (what the law records), and the arm feels tau_applied + g(q_k).
    * ``jitter`` [s], >= 0: the command of instant k reaches the drive late by
      delta_k ~ U(0, jitter) (the measurements are taken on time): the previous applied
      torque is held over [t_k, t_k + delta_k); a command later than T is a missed cycle.
    * ``missed_cycles``, in [0, 1): the probability that the command of an instant never
      reaches the drive (a lost packet, an overrun): the drive holds the previous applied
      torque over the whole period, and the law records that held torque as applied.

    Lateness and misses are drawn from their own Generator, seeded from the run's seed
    (the sensors' stream is not touched).
    """

    tau_rate_limit: float | tuple[float, ...] | None = None
    drive_gravity: bool = False
    jitter: float = 0.0
    missed_cycles: float = 0.0

    def __post_init__(self) -> None:
        if self.tau_rate_limit is not None:
            object.__setattr__(self, "tau_rate_limit", _per_joint_or_scalar(
                "tau_rate_limit", self.tau_rate_limit, strict=True))
        if not isinstance(self.drive_gravity, (bool, np.bool_)):
            raise ConfigError(f"drive_gravity: expected true or false, got "
                              f"{self.drive_gravity!r}")
        object.__setattr__(self, "drive_gravity", bool(self.drive_gravity))
        object.__setattr__(self, "jitter", val.nonnegative_scalar("jitter", self.jitter))
        p = val.nonnegative_scalar("missed_cycles", self.missed_cycles)
        if p >= 1.0:
            raise ConfigError(f"missed_cycles: expected a probability in [0, 1), got {p:g}")
        object.__setattr__(self, "missed_cycles", p)

    @property
    def active(self) -> bool:
        """True when anything differs from the ideal interface."""
        return (self.tau_rate_limit is not None or self.drive_gravity or self.jitter > 0
                or self.missed_cycles > 0)

    @property
    def timed(self) -> bool:
        """True when the instants' timing is random (jitter or missed cycles)."""
        return self.jitter > 0 or self.missed_cycles > 0

    def to_dict(self) -> dict[str, Any]:
        return {"tau_rate_limit": _jsonable(self.tau_rate_limit),
                "drive_gravity": self.drive_gravity, "jitter": self.jitter,
                "missed_cycles": self.missed_cycles}


# ------------------------------------------------------------------------------ plant
class Plant:
    """A Robot with friction, torque limits, disturbances and sensors.

    Args:
        robot: the true arm (a variant such as ``robot.with_payload(...)`` for mismatch).
        friction: a :class:`Friction`, or None for none.
        tau_limit: ``"urdf"`` (the default: the URDF effort limits; inf where the URDF
            gives none), a scalar / (nv,) of positive limits [N m], or None (or
            ``"none"``) to turn the limits off explicitly (then ``describe()`` says
            ``tau_limit_source: "off"``): the applied torque is
            clip(tau_cmd, -tau_limit, tau_limit).
        disturbance: None, a :class:`StepDisturbance` / :class:`SinusoidDisturbance`, a
            callable ``d(t) -> (nv,)`` [N m], or a sequence of these (summed).
        sensors: a :class:`Sensors`, or None for exact measurements.
        interface: an :class:`Interface` (torque-rate limit, drive gravity, jitter, missed
            cycles), or None for the ideal one.

    Attributes:
        robot, friction, disturbances (tuple), sensors, interface (an :class:`Interface`,
        ``Interface()`` when ideal);
        tau_rate_limit: (nv,) the drive's torque-rate limits [N m/s] (inf = none) or None.
        tau_limit: (nv,) limits [N m] (inf = none) or None when unlimited.
    """

    def __init__(self, robot: Robot, *, friction: Friction | None = None,
                 tau_limit: None | str | ArrayLike = "urdf",
                 disturbance: Any = None, sensors: Sensors | None = None,
                 interface: Interface | None = None) -> None:
        if not isinstance(robot, Robot):
            raise ConfigError(f"robot: expected a tddob Robot, got {type(robot).__name__}")
        self.robot = robot
        nv = robot.nv
        if friction is not None and not isinstance(friction, Friction):
            raise ConfigError(f"friction: expected a Friction or None, got "
                              f"{type(friction).__name__}")
        self.friction = friction
        self._friction_kernel = None if friction is None else _FrictionKernel(friction, nv)

        if isinstance(tau_limit, str):
            tau_limit = val.choice("tau_limit", tau_limit, ("urdf", "none"))
            tau_limit = None if tau_limit == "none" else tau_limit
        self.tau_limit_source = ("off" if tau_limit is None else
                                 "urdf" if isinstance(tau_limit, str) else "user")
        if tau_limit is None:
            lim = None
        elif isinstance(tau_limit, str):
            lim = robot.effort_limits.copy()
        else:
            lim = np.array(val.joint_vector("tau_limit", tau_limit, nv, minimum=0.0, strict=True))
        if lim is not None and not np.any(np.isfinite(lim)):
            lim = None
        if lim is not None:
            lim.setflags(write=False)
        self.tau_limit: np.ndarray | None = lim

        self.disturbances = self._disturbance_terms(disturbance, nv)
        self._disturbance_kernel = (None if not self.disturbances
                                    else _DisturbanceKernel(self.disturbances, nv))

        if sensors is not None and not isinstance(sensors, Sensors):
            raise ConfigError(f"sensors: expected a Sensors or None, got {type(sensors).__name__}")
        self.sensors = sensors
        if sensors is not None:  # broadcast check against nv now, not in the first step
            SensorState(sensors, nv, 1.0, np.random.default_rng(0))
        if interface is not None and not isinstance(interface, Interface):
            raise ConfigError(f"interface: expected an Interface or None, got "
                              f"{type(interface).__name__}")
        self.interface = Interface() if interface is None else interface
        rate = self.interface.tau_rate_limit
        self.tau_rate_limit: np.ndarray | None = (
            None if rate is None else np.array(val.joint_vector("tau_rate_limit", rate, nv)))
        if self.tau_rate_limit is not None:
            self.tau_rate_limit.setflags(write=False)

    @staticmethod
    def _disturbance_terms(disturbance: Any, nv: int) -> tuple[Any, ...]:
        if disturbance is None:
            return ()
        items = (list(disturbance) if isinstance(disturbance, (list, tuple)) else [disturbance])
        terms: list[Any] = []
        for i, item in enumerate(items):
            if isinstance(item, (StepDisturbance, SinusoidDisturbance)):
                term: Any = item
            elif callable(item):
                term = _CallableDisturbance(item)
            else:
                raise ConfigError(f"disturbance[{i}]: expected a StepDisturbance, "
                                  f"SinusoidDisturbance or a callable d(t), got "
                                  f"{type(item).__name__}")
            out = np.zeros(nv)
            try:
                term.fill(0.0, out)
            except (ValueError, TypeError) as e:
                raise ShapeError(f"disturbance[{i}]: expected values broadcastable to ({nv},), "
                                 f"got an error: {_one_line(e)}") from e
            except Exception as e:  # a user callable that fails: say so, in the error tree
                raise ConfigError(f"disturbance[{i}]: d(0) raised {type(e).__name__}: "
                                  f"{_one_line(e)}") from e
            if not np.all(np.isfinite(out)):
                raise ConfigError(f"disturbance[{i}]: d(0) is not finite: {out.tolist()}")
            terms.append(term)
        return tuple(terms)

    # -------------------------------------------------------------- public helpers
    @property
    def nv(self) -> int:
        return self.robot.nv

    def friction_torque(self, v: ArrayLike) -> np.ndarray:
        """f(v), (nv,) [N m] (zeros without friction)."""
        v = val.finite_array("v", v, (self.nv,))
        out = np.zeros(self.nv)
        if self._friction_kernel is not None:
            self._friction_kernel(v, out)
        return out

    def disturbance_torque(self, t: float) -> np.ndarray:
        """d(t), (nv,) [N m] (zeros without disturbances)."""
        t = float(val.finite_array("t", t, ()))
        out = np.zeros(self.nv)
        if self._disturbance_kernel is not None:
            self._disturbance_kernel(t, out)
        return out

    def saturate(self, tau: ArrayLike) -> np.ndarray:
        """clip(tau, -tau_limit, tau_limit), (nv,) [N m]."""
        tau = val.finite_array("tau", tau, (self.nv,))
        return tau if self.tau_limit is None else np.clip(tau, -self.tau_limit, self.tau_limit)

    def start_sensors(self, T: float, rng: np.random.Generator | None,
                      accelerometer: bool = False) -> SensorState | None:
        """The run-time sensor state for one run (None when the sensors are exact);
        ``accelerometer``: the controller reads the accelerometer (its noise is drawn).
        ``rng`` may be None only when the sensors are exact (nothing is drawn then)."""
        if self.sensors is None:
            return None
        if rng is None:
            raise ValueError("start_sensors: these sensors draw noise: rng is required")
        return SensorState(self.sensors, self.nv, T, rng, accelerometer)

    def describe(self) -> dict[str, Any]:
        """A JSON-ready description (stored in a Result's metadata)."""
        return {
            "robot": self.robot.name, "variant": self.robot.variant,
            "friction": None if self.friction is None else self.friction.to_dict(),
            "tau_limit": None if self.tau_limit is None else _jsonable(tuple(self.tau_limit)),
            "tau_limit_source": self.tau_limit_source,
            "disturbances": [d.to_dict() for d in self.disturbances],
            "sensors": None if self.sensors is None else self.sensors.to_dict(),
            "interface": self.interface.to_dict() if self.interface.active else None,
        }

    def __repr__(self) -> str:
        parts = [repr(self.robot)]
        if self.friction is not None:
            parts.append(f"friction={self.friction}")
        if self.tau_limit is not None:
            parts.append(f"tau_limit={self.tau_limit_source}")
        if self.disturbances:
            parts.append(f"{len(self.disturbances)} disturbance(s)")
        if self.sensors is not None:
            parts.append("sensors")
        if self.interface.active:
            parts.append(f"interface={self.interface}")
        return f"Plant({', '.join(parts)})"


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text if len(text) <= 160 else text[:157] + "..."


def _jsonable(x: Any) -> Any:
    """Floats / tuples of floats as JSON numbers (inf -> None)."""
    if x is None:
        return None
    if isinstance(x, (tuple, list)):
        return [_jsonable(v) for v in x]
    f = float(x)
    return f if math.isfinite(f) else None

