"""Desired motions q_d(t), q̇_d(t), q̈_d(t) in joint coordinates (nv,).

Every reference is a frozen spec with two ways to evaluate it:

* ``sample(t, out)`` fills a :class:`~tddob.controllers.base.ReferenceSample` in place
  (the simulator's hot loop: no allocation beyond a few scalars, no validation);
* ``evaluate(t)`` returns (q, v, a), each (len(t), nv), for plotting and checking.

``check(robot)`` compares the reference with the robot's position and velocity limits
and raises :class:`~tddob.errors.ReferenceLimitError` (``on_violation="error"``) or
warns with :class:`ReferenceLimitWarning` (``"warn"``; turn it into an error with
``warnings.simplefilter("error", ReferenceLimitWarning)``).

Before its start time each reference holds its initial point, after its end its final
point (with zero velocity and acceleration).
"""

from __future__ import annotations

import bisect
import math
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from tddob import _validate as val
from tddob.controllers.base import ReferenceSample
from tddob.errors import ConfigError, ReferenceLimitError, ShapeError

if TYPE_CHECKING:
    from tddob.model.robot import Robot

__all__ = [
    "Reference",
    "Step",
    "Quintic",
    "Trapezoidal",
    "Sinusoid",
    "WaypointSpline",
    "ReferenceLimitWarning",
    "new_sample",
]


def move_time(name: str, value: Any) -> float:
    """A move's duration [s]: finite, >= MIN_T (shorter, its 1/D^2 terms underflow to 0 /
    0 before any limit can say what is wrong)."""
    D = val.positive_scalar(name, value)
    if D < val.MIN_T:
        raise ConfigError(f"{name}: expected a move time >= {val.MIN_T:g} s (the shortest "
                          f"sampling time), got {D!r}")
    return D


class ReferenceLimitWarning(UserWarning):
    """A reference leaves the joint limits (``on_violation="warn"``)."""


def new_sample(nv: int) -> ReferenceSample:
    """A zeroed ReferenceSample with (nv,) arrays, to be filled by ``sample``."""
    return ReferenceSample(np.zeros(nv), np.zeros(nv), np.zeros(nv))


def _vec(name: str, value: Any, nv: int | None = None) -> np.ndarray:
    arr = val.finite_array(name, value)
    if arr.ndim != 1 or (nv is not None and arr.shape != (nv,)):
        want = f"({nv},)" if nv is not None else "a 1-D sequence"
        raise ShapeError(f"{name}: expected shape {want}, got shape {arr.shape}")
    arr.setflags(write=False)
    return arr


#: Reference.check's messages, per (reference content, robot limits, horizon, grid): a
#: sweep, a batch's arms or a repeated run check the same move again (about 0.4 ms each)
_CHECKED: dict[Any, tuple[str, ...]] = {}
_CHECKED_MAX = 64


def content_key(ref: Reference) -> Any:
    """What a reference is, as a key (equal for references that give the same samples), or
    None for a reference class not defined here (whose to_dict need not say everything it
    is). Built-in references are frozen and say all of their parameters in to_dict."""
    if type(ref).__module__ != __name__:
        return None
    return (type(ref), repr(ref.to_dict()))


def _check_key(ref: Reference, robot: Robot, horizon: float, n: int) -> Any:
    """The cache key of a check, or None for a reference class not defined here; the
    limits are the model's own arrays."""
    content = content_key(ref)
    if content is None:
        return None
    m = robot.model
    return (*content, robot.name, m.nq, tuple(robot.joint_names),
            m.lowerPositionLimit.tobytes(), m.upperPositionLimit.tobytes(),
            m.velocityLimit.tobytes(), float(horizon), n)


def _set(obj: Any, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


class Reference:
    """Base class: subclasses define ``nv``, ``t_end``, ``sample``, ``_evaluate``, ``to_dict``."""

    nv: int

    @property
    def t_end(self) -> float | None:
        """When the motion ends [s] (None for a periodic reference)."""
        raise NotImplementedError

    def sample(self, t: float, out: ReferenceSample) -> None:
        """Fill ``out.q``, ``out.v``, ``out.a`` (each (nv,)) with the reference at t [s]."""
        raise NotImplementedError

    def _evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        out = new_sample(self.nv)
        q, v, a = (np.empty((t.size, self.nv)) for _ in range(3))
        for i, ti in enumerate(t):
            self.sample(float(ti), out)
            q[i], v[i], a[i] = out.q, out.v, out.a
        return q, v, a

    def evaluate(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_d, q̇_d, q̈_d) at the times t (N,) [s], each (N, nv)."""
        t = val.finite_array("t", t)
        return self._evaluate(np.atleast_1d(t).ravel())

    def to_dict(self) -> dict[str, Any]:
        raise NotImplementedError

    def check(self, robot: Robot, *, t_end: float | None = None, on_violation: str = "error",
              n: int = 2001) -> list[str]:
        """Compare the reference with the robot's position and velocity limits.

        Args:
            robot: gives nv and the limits (joint coordinates; inf = none).
            t_end: check over [0, t_end] [s]; default the reference's own end (one
                period past the start for a sinusoid).
            on_violation: ``"error"`` (raise), ``"warn"`` (ReferenceLimitWarning) or
                ``"ignore"``.
            n: grid points (the reference's key instants are added).

        Returns:
            One message per violated joint and kind (empty when within limits).

        Raises:
            ShapeError: nv differs from the robot's.
            ReferenceLimitError: a violation with ``on_violation="error"``.
        """
        from tddob.model.robot import Robot

        if not isinstance(robot, Robot):
            raise ConfigError(f"robot: expected a tddob Robot, got {type(robot).__name__}")
        val.choice("on_violation", on_violation, ("error", "warn", "ignore"))
        n = val.positive_int("n", n)
        if n < 2:
            raise ConfigError(f"n: expected at least 2 grid points, got {n}")
        if robot.nv != self.nv:
            raise ShapeError(f"reference: expected {robot.nv} joints for {robot.name}, "
                             f"got a reference with nv = {self.nv}")
        horizon = t_end if t_end is not None else self._check_horizon()
        horizon = val.nonnegative_scalar("t_end", horizon)
        key = _check_key(self, robot, horizon, n)
        found = _CHECKED.get(key) if key is not None else None
        if found is None:
            found = tuple(self._violations(robot, horizon, n))
            if key is not None:
                if len(_CHECKED) >= _CHECKED_MAX:
                    _CHECKED.pop(next(iter(_CHECKED)))
                _CHECKED[key] = found
        problems = list(found)
        if problems and on_violation == "error":
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            raise ReferenceLimitError(problems[0] + more)
        if problems and on_violation == "warn":
            for p in problems:
                warnings.warn(p, ReferenceLimitWarning, stacklevel=2)
        return problems

    def _violations(self, robot: Robot, horizon: float, n: int) -> list[str]:
        """:meth:`check`'s messages over [0, horizon] on n grid points and the key instants."""
        t = np.union1d(np.linspace(0.0, horizon, n),
                       [x for x in self._key_times() if 0.0 <= x <= horizon])
        q, v, _ = self._evaluate(t)
        lo, hi = robot.position_limits
        vmax = robot.velocity_limits
        names = robot.joint_names
        problems: list[str] = []
        tol = 1e-9
        for j in range(self.nv):
            for what, bad, val_, lim in (
                ("below the lower limit", q[:, j] < lo[j] - tol, q[:, j], lo[j]),
                ("above the upper limit", q[:, j] > hi[j] + tol, q[:, j], hi[j]),
                ("above the velocity limit", np.abs(v[:, j]) > vmax[j] * (1 + 1e-9) + tol,
                 np.abs(v[:, j]), vmax[j]),
            ):
                if np.any(bad):
                    i = int(np.argmax(bad))
                    sym = "|q̇_d|" if "velocity" in what else "q_d"
                    problems.append(f"reference: joint {names[j]!r} {sym} = {val_[i]:.6g} at "
                                    f"t = {t[i]:.6g} s is {what} {lim:.6g}")
        return problems

    def _check_horizon(self) -> float:
        return float(self.t_end or 0.0)

    def _key_times(self) -> list[float]:
        return []


# --------------------------------------------------------------------------- step
def _start_goal(obj: Any, q_start: Any, q_goal: Any, q0: Any, q1: Any, new: str) -> None:
    """Set a move's q0/q1 from q_start/q_goal (or the deprecated keywords q0=/q1=)."""
    if q0 is not None or q1 is not None:
        _deprecated(f"{type(obj).__name__}(q0=..., q1=...)", new)
        q_start = q0 if q0 is not None else q_start
        q_goal = q1 if q1 is not None else q_goal
    for name, value in (("q_start", q_start), ("q_goal", q_goal)):
        if value is None:
            raise ConfigError(f"{name}: required ({new})")
    object.__setattr__(obj, "q0", q_start)
    object.__setattr__(obj, "q1", q_goal)


class _StartGoal:
    """q_start / q_goal: the vocabulary every reference (and a Scenario) uses."""

    @property
    def q_start(self) -> np.ndarray:
        return self.q0  # type: ignore[attr-defined,no-any-return]

    @property
    def q_goal(self) -> np.ndarray:
        return self.q1  # type: ignore[attr-defined,no-any-return]


def _deprecated(old: str, new: str, stacklevel: int = 4) -> None:
    warnings.warn(f"{old} is deprecated; write {new} (every reference takes q_start, "
                  "q_goal in that order)", DeprecationWarning, stacklevel=stacklevel)


@dataclass(frozen=True, eq=False, init=False)
class Step(Reference):
    """The paper's reference: q_d jumps from ``q_start`` to ``q_goal`` at ``t0``
    (v_d = a_d = 0).

    ``Step(q_start, q_goal, t0=...)``: the same argument order as :class:`Quintic` and
    :class:`Trapezoidal`; ``Step(q)`` holds q from t = 0 (the paper's use: the goal from the
    first instant). The old spelling ``Step(q_final, t0, q_initial)`` (and the keywords
    ``q_final=``, ``q_initial=``) still works, with a DeprecationWarning.

    Attributes:
        q_goal (= q_final): (nv,) [rad or m], from t0 on.
        t0: the jump time [s], >= 0.
        q_start (= q_initial): (nv,) held for t < t0 (required when t0 > 0).
    """

    q_final: Any
    t0: float = 0.0
    q_initial: Any = None
    nv: int = field(init=False)

    def __init__(self, q_start: Any = None, q_goal: Any = None, t0: Any = 0.0, *,
                 q_final: Any = None, q_initial: Any = None) -> None:
        if q_goal is not None and np.ndim(q_goal) == 0:  # Step(q_final, t0[, q_initial])
            _deprecated("Step(q_final, t0, q_initial)", "Step(q_start, q_goal, t0=t0)", 3)
            goal, t0, start = q_start, q_goal, (t0 if np.ndim(t0) > 0 else q_initial)
        elif q_final is not None or q_initial is not None:
            _deprecated("Step(q_final=..., q_initial=...)", "Step(q_start, q_goal, t0=...)",
                        3)
            goal = q_final if q_final is not None else q_start
            start = q_initial if q_initial is not None else (
                q_start if q_final is not None else None)
        else:
            goal, start = (q_start, None) if q_goal is None else (q_goal, q_start)
        if goal is None:
            raise ConfigError("q_goal: required (Step(q_start, q_goal, t0=...), or Step(q) "
                              "to hold q)")
        object.__setattr__(self, "q_final", goal)
        object.__setattr__(self, "t0", t0)
        object.__setattr__(self, "q_initial", start)
        self.__post_init__()

    def __post_init__(self) -> None:
        qf = _vec("q_goal (q_final)", self.q_final)
        _set(self, "q_final", qf)
        _set(self, "nv", qf.size)
        _set(self, "t0", val.nonnegative_scalar("t0", self.t0))
        if self.q_initial is None:
            if self.t0 > 0:
                raise ConfigError("q_start (q_initial): required when t0 > 0 (what is held "
                                  "before the step)")
            _set(self, "q_initial", qf)
        else:
            _set(self, "q_initial", _vec("q_start (q_initial)", self.q_initial, qf.size))

    @property
    def q_goal(self) -> np.ndarray:
        return self.q_final  # type: ignore[no-any-return]

    @property
    def q_start(self) -> np.ndarray:
        return self.q_initial  # type: ignore[no-any-return]

    @property
    def t_end(self) -> float:
        return self.t0

    def sample(self, t: float, out: ReferenceSample) -> None:
        np.copyto(out.q, self.q_final if t >= self.t0 else self.q_initial)
        out.v.fill(0.0)
        out.a.fill(0.0)

    def _evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q = np.where((t >= self.t0)[:, None], self.q_final, self.q_initial)
        return q, np.zeros_like(q), np.zeros_like(q)

    def _key_times(self) -> list[float]:
        return [self.t0]

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "step", "q_final": self.q_final.tolist(), "t0": self.t0,
                "q_initial": self.q_initial.tolist()}


# ------------------------------------------------------------------------ quintic
@dataclass(frozen=True, eq=False, init=False)
class Quintic(_StartGoal, Reference):
    """Point-to-point minimum-jerk move: s(u) = 10u^3 - 15u^4 + 6u^5, u = (t - t0) / duration.

    q_d = q0 + (q1 - q0) s, with zero velocity and acceleration at both ends.
    ``Quintic(q_start, q_goal, duration, t0=0)``; the keywords ``q0=``/``q1=`` still work,
    with a DeprecationWarning.

    Attributes:
        q0 (= q_start), q1 (= q_goal): (nv,) start and goal [rad or m].
        duration: move time [s], > 0.
        t0: start time [s], >= 0.
    """

    q0: Any
    q1: Any
    duration: float
    t0: float = 0.0
    nv: int = field(init=False)

    def __init__(self, q_start: Any = None, q_goal: Any = None, duration: Any = None,
                 t0: Any = 0.0, *, q0: Any = None, q1: Any = None) -> None:
        _start_goal(self, q_start, q_goal, q0, q1, "Quintic(q_start, q_goal, duration)")
        object.__setattr__(self, "duration", duration)
        object.__setattr__(self, "t0", t0)
        self.__post_init__()

    def __post_init__(self) -> None:
        if self.duration is None:
            raise ConfigError("duration: required (the move time [s])")
        q0 = _vec("q0", self.q0)
        _set(self, "q0", q0)
        _set(self, "q1", _vec("q1", self.q1, q0.size))
        _set(self, "nv", q0.size)
        _set(self, "duration", move_time("duration", self.duration))
        _set(self, "t0", val.nonnegative_scalar("t0", self.t0))
        _set(self, "_dq", np.asarray(self.q1 - self.q0))

    @property
    def t_end(self) -> float:
        return self.t0 + self.duration

    def sample(self, t: float, out: ReferenceSample) -> None:
        u = (t - self.t0) / self.duration
        if u <= 0.0 or u >= 1.0:
            np.copyto(out.q, self.q0 if u <= 0.0 else self.q1)
            out.v.fill(0.0)
            out.a.fill(0.0)
            return
        D = self.duration
        s = u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
        sd = 30.0 * u * u * (1.0 - u) * (1.0 - u) / D
        sdd = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / (D * D)
        dq = self._dq  # type: ignore[attr-defined]
        np.multiply(dq, s, out=out.q)
        out.q += self.q0
        np.multiply(dq, sd, out=out.v)
        np.multiply(dq, sdd, out=out.a)

    def _evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        D = self.duration
        u = np.clip((t - self.t0) / D, 0.0, 1.0)[:, None]
        s = u ** 3 * (10.0 + u * (-15.0 + 6.0 * u))
        sd = 30.0 * u ** 2 * (1.0 - u) ** 2 / D
        sdd = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / D ** 2
        dq = self._dq  # type: ignore[attr-defined]
        return self.q0 + dq * s, dq * sd, dq * sdd

    def _key_times(self) -> list[float]:
        return [self.t0, self.t0 + 0.5 * self.duration, self.t_end]

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "quintic", "q0": self.q0.tolist(), "q1": self.q1.tolist(),
                "duration": self.duration, "t0": self.t0}


# ------------------------------------------------------------------- trapezoidal
@dataclass(frozen=True, eq=False, init=False)
class Trapezoidal(_StartGoal, Reference):
    """A straight joint-space move with a trapezoidal speed profile (accelerate, cruise, brake).

    All joints move along q_d = q0 + (q1 - q0) s(t), s from 0 to 1, so they start and
    stop together; the path speed and acceleration are the largest that keep every
    joint within ``v_max`` and ``a_max``. When the move is too short to reach v_max the
    profile is triangular (no cruise). During the cruise q̈_d = 0 (the regime where the
    paper argues acceleration feedback matters little).

    ``Trapezoidal(q_start, q_goal, v_max, a_max, t0=0)``; the keywords ``q0=``/``q1=``
    still work, with a DeprecationWarning.

    Attributes:
        q0 (= q_start), q1 (= q_goal): (nv,) start and goal [rad or m].
        v_max: joint speed limit [rad/s], scalar or (nv,), > 0.
        a_max: joint acceleration limit [rad/s^2], scalar or (nv,), > 0.
        t0: start time [s], >= 0.
        duration, t_accel, t_cruise: the profile's total, acceleration and cruise times [s].
    """

    q0: Any
    q1: Any
    v_max: Any
    a_max: Any
    t0: float = 0.0
    nv: int = field(init=False)
    duration: float = field(init=False)
    t_accel: float = field(init=False)
    t_cruise: float = field(init=False)

    def __init__(self, q_start: Any = None, q_goal: Any = None, v_max: Any = None,
                 a_max: Any = None, t0: Any = 0.0, *, q0: Any = None, q1: Any = None) -> None:
        _start_goal(self, q_start, q_goal, q0, q1, "Trapezoidal(q_start, q_goal, v_max, a_max)")
        for name, value in (("v_max", v_max), ("a_max", a_max)):
            if value is None:
                raise ConfigError(f"{name}: required")
            object.__setattr__(self, name, value)
        object.__setattr__(self, "t0", t0)
        self.__post_init__()

    def __post_init__(self) -> None:
        q0 = _vec("q0", self.q0)
        nv = q0.size
        q1 = _vec("q1", self.q1, nv)
        vmax = val.joint_vector("v_max", self.v_max, nv, minimum=0.0, strict=True)
        amax = val.joint_vector("a_max", self.a_max, nv, minimum=0.0, strict=True)
        for name, value in (("q0", q0), ("q1", q1), ("v_max", vmax), ("a_max", amax), ("nv", nv)):
            _set(self, name, value)
        _set(self, "t0", val.nonnegative_scalar("t0", self.t0))
        dq = q1 - q0
        moving = np.abs(dq) > 0
        if not np.any(moving):
            sv = sa = 1.0
            ta, tc = 0.0, 0.0
        else:
            sv = float(np.min(vmax[moving] / np.abs(dq[moving])))
            sa = float(np.min(amax[moving] / np.abs(dq[moving])))
            if sv * sv / sa >= 1.0:  # triangular: the peak speed sqrt(sa) <= sv
                ta, tc = math.sqrt(1.0 / sa), 0.0
                sv = sa * ta
            else:
                ta = sv / sa
                tc = (1.0 - sv * ta) / sv
        _set(self, "t_accel", ta)
        _set(self, "t_cruise", tc)
        _set(self, "duration", 2.0 * ta + tc)
        _set(self, "_dq", dq)
        _set(self, "_sv", sv)
        _set(self, "_sa", sa if np.any(moving) else 0.0)

    @property
    def t_end(self) -> float:
        return self.t0 + self.duration

    def _path(self, tau: float) -> tuple[float, float, float]:
        ta, tc, sa, sv = self.t_accel, self.t_cruise, self._sa, self._sv  # type: ignore[attr-defined]
        if tau <= 0.0:
            return 0.0, 0.0, 0.0
        if tau < ta:
            return 0.5 * sa * tau * tau, sa * tau, sa
        if tau < ta + tc:
            return 0.5 * sa * ta * ta + sv * (tau - ta), sv, 0.0
        rest = self.duration - tau
        if rest <= 0.0:
            return 1.0, 0.0, 0.0
        return 1.0 - 0.5 * sa * rest * rest, sa * rest, -sa

    def sample(self, t: float, out: ReferenceSample) -> None:
        s, sd, sdd = self._path(t - self.t0)
        dq = self._dq  # type: ignore[attr-defined]
        np.multiply(dq, s, out=out.q)
        out.q += self.q0
        np.multiply(dq, sd, out=out.v)
        np.multiply(dq, sdd, out=out.a)

    def _evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        path = np.array([self._path(float(ti) - self.t0) for ti in t]).reshape(-1, 3)
        dq = self._dq  # type: ignore[attr-defined]
        return (self.q0 + path[:, :1] * dq, path[:, 1:2] * dq, path[:, 2:3] * dq)

    def _key_times(self) -> list[float]:
        return [self.t0, self.t0 + self.t_accel, self.t0 + self.t_accel + self.t_cruise,
                self.t_end]

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "trapezoidal", "q0": self.q0.tolist(), "q1": self.q1.tolist(),
                "v_max": self.v_max.tolist(), "a_max": self.a_max.tolist(), "t0": self.t0,
                "duration": self.duration}


# ---------------------------------------------------------------------- sinusoid
@dataclass(frozen=True, eq=False)
class Sinusoid(Reference):
    """q_d = center + amplitude sin(2 pi freq t + phase), per joint.

    Attributes:
        center: (nv,) [rad or m].
        amplitude: scalar or (nv,) [rad or m].
        freq: scalar or (nv,) [Hz], >= 0.
        phase: scalar or (nv,) [rad].
    """

    center: Any
    amplitude: Any
    freq: Any
    phase: Any = 0.0
    nv: int = field(init=False)

    def __post_init__(self) -> None:
        c = _vec("center", self.center)
        nv = c.size
        _set(self, "center", c)
        _set(self, "nv", nv)
        _set(self, "amplitude", val.joint_vector("amplitude", self.amplitude, nv))
        _set(self, "freq", val.joint_vector("freq", self.freq, nv, minimum=0.0))
        _set(self, "phase", val.joint_vector("phase", self.phase, nv))
        w = 2.0 * math.pi * self.freq
        _set(self, "_w", w)
        _set(self, "_Aw", self.amplitude * w)
        _set(self, "_Aww", -self.amplitude * w * w)
        _set(self, "_tmp", np.empty(nv))
        _set(self, "_tmp2", np.empty(nv))

    @property
    def t_end(self) -> None:
        return None

    def _check_horizon(self) -> float:
        f = self.freq[self.freq > 0]
        return float(1.0 / np.min(f)) if f.size else 0.0

    def sample(self, t: float, out: ReferenceSample) -> None:
        arg, c = self._tmp, self._tmp2  # type: ignore[attr-defined]
        np.multiply(self._w, t, out=arg)  # type: ignore[attr-defined]
        arg += self.phase
        np.cos(arg, out=c)
        np.sin(arg, out=arg)
        np.multiply(self.amplitude, arg, out=out.q)
        out.q += self.center
        np.multiply(self._Aw, c, out=out.v)  # type: ignore[attr-defined]
        np.multiply(self._Aww, arg, out=out.a)  # type: ignore[attr-defined]

    def _evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        arg = t[:, None] * self._w + self.phase  # type: ignore[attr-defined]
        s, c = np.sin(arg), np.cos(arg)
        return (self.center + self.amplitude * s, self._Aw * c,  # type: ignore[attr-defined]
                self._Aww * s)  # type: ignore[attr-defined]

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "sinusoid", "center": self.center.tolist(),
                "amplitude": self.amplitude.tolist(), "freq": self.freq.tolist(),
                "phase": self.phase.tolist()}


# ---------------------------------------------------------------- waypoint spline
@dataclass(frozen=True, eq=False)
class WaypointSpline(Reference):
    """A C2 cubic spline through waypoints, at rest at the first and last one.

    ``scipy.interpolate.CubicSpline`` with ``bc_type="clamped"`` (zero end velocities)
    gives the coefficients; evaluation is a bisection plus Horner's rule.

    Attributes:
        times: (K,) strictly increasing [s], K >= 2, times[0] >= 0.
        points: (K, nv) joint coordinates at those times [rad or m].
    """

    times: Any
    points: Any
    nv: int = field(init=False)

    def __post_init__(self) -> None:
        t = _vec("times", self.times)
        if t.size < 2 or np.any(np.diff(t) <= 0) or t[0] < 0:
            raise ConfigError(f"times: expected >= 2 strictly increasing times >= 0, got "
                              f"{t.tolist()[:8]}")
        P = val.finite_array("points", self.points)
        if P.ndim != 2 or P.shape[0] != t.size:
            raise ShapeError(f"points: expected shape ({t.size}, nv), got {P.shape}")
        P.setflags(write=False)
        from scipy.interpolate import CubicSpline

        cs = CubicSpline(t, P, axis=0, bc_type="clamped")
        c = np.ascontiguousarray(cs.c)  # (4, K-1, nv): c[0] (x - x_i)^3 + ... + c[3]
        _set(self, "times", t)
        _set(self, "points", P)
        _set(self, "nv", P.shape[1])
        _set(self, "_c", c)
        _set(self, "_tlist", t.tolist())
        _set(self, "_zero", np.zeros(P.shape[1]))

    @property
    def t_end(self) -> float:
        return float(self.times[-1])

    def sample(self, t: float, out: ReferenceSample) -> None:
        tl = self._tlist  # type: ignore[attr-defined]
        if t <= tl[0] or t >= tl[-1]:
            np.copyto(out.q, self.points[0] if t <= tl[0] else self.points[-1])
            out.v.fill(0.0)
            out.a.fill(0.0)
            return
        i = bisect.bisect_right(tl, t) - 1
        x = t - tl[i]
        c = self._c  # type: ignore[attr-defined]
        c0, c1, c2, c3 = c[0, i], c[1, i], c[2, i], c[3, i]
        # q = ((c0 x + c1) x + c2) x + c3; v = (3 c0 x + 2 c1) x + c2; a = 6 c0 x + 2 c1
        np.multiply(c0, x, out=out.q)
        out.q += c1
        out.q *= x
        out.q += c2
        out.q *= x
        out.q += c3
        np.multiply(c0, 3.0 * x, out=out.v)
        out.v += 2.0 * c1
        out.v *= x
        out.v += c2
        np.multiply(c0, 6.0 * x, out=out.a)
        out.a += 2.0 * c1

    def _key_times(self) -> list[float]:
        return list(self._tlist)  # type: ignore[attr-defined]

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "waypoint_spline", "times": self.times.tolist(),
                "points": self.points.tolist()}
