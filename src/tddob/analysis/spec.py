"""What the analysis needs of a controller: :class:`LoopSpec`, and the conversions to it.

:func:`spec_from` converts a controller (or its spec) from ``tddob.controllers``;
:func:`loop_spec` builds one from ``tddob.controllers.build``'s arguments.

The analysis reads the spec's fields by name (``Mhat, T, Kp, Kd`` and the controller's own
``K, D, K_side, accel, estimator, accel_cutoff, g``), so it follows the registry
``tddob.controllers.CONTROLLERS`` without importing a controller class. Torque limits
(saturation) have no linearisation and are ignored; PD's optional feed-forward M̂ q̈_d
does not change the loop's eigenvalues.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.errors import ConfigError, ShapeError, UnknownNameError, closest_first

__all__ = ["LOOP_CONTROLLERS", "ACCEL_SOURCES", "LoopSpec", "spec_from", "loop_spec"]

#: the built-in controllers the analysis covers (any registered law is analysed too)
LOOP_CONTROLLERS: tuple[str, ...] = ("pd", "ct", "tddob", "stddob", "stddob_exact", "dob")
#: the acceleration sources of the TD DOB
ACCEL_SOURCES: tuple[str, ...] = ("sensor", "ideal", "estimated")
_ESTIMATORS: tuple[str, ...] = ("velocity", "position")
#: the LoopSpec fields a controller's parameters may name
_SPEC_FIELDS: tuple[str, ...] = ("K", "D", "K_side", "accel", "estimator", "accel_cutoff", "g")

_FIELDS = _SPEC_FIELDS


# ------------------------------------------------------------------------- controller
@dataclass(frozen=True)
class LoopSpec:
    """The controller parameters the analysis needs (names as in ``tddob.controllers``).

    Build it explicitly, or from a controller with :func:`tddob.analysis.spec_from`.

    Attributes:
        controller: one of ``LOOP_CONTROLLERS``.
        Mhat: (nv, nv) constant inertia estimate, SPD. The oracles "ct" and
            "stddob_exact" use M(q0) instead and take ``Mhat=None`` (then give ``nv``).
        T: sampling time [s].
        Kp, Kd: (nv,) PD gains [1/s^2], [1/s] (scalars broadcast).
        K: (nv,) STD DOB gain k (eq. 17); K_side "left" is K M̂, "right" M̂ K.
        D: (nv,) STD DOB damping [N m s/rad] applied outside the accumulator (not in the paper).
        accel: TD DOB acceleration source: "sensor", "ideal" or "estimated".
        estimator: "velocity" (backward difference) or "position" (second difference).
        accel_cutoff: (nv,) first-order low-pass cutoff of the estimated acceleration
            [rad/s], or None (the raw difference).
        g: (nv,) Ohnishi DOB Q-filter cutoff [rad/s].
        njoints: number of joints; only needed when ``Mhat`` is None.
        params: the parameters of a registered law beyond these fields (by name).
    """

    controller: str
    Mhat: Any
    T: float
    Kp: Any = 80.0
    Kd: Any = 40.0
    K: Any = 1.0
    D: Any = 0.0
    K_side: str = "left"
    accel: str = "sensor"
    estimator: str = "velocity"
    accel_cutoff: Any = 200.0
    g: Any = 100.0
    njoints: int | None = field(default=None, repr=False)
    params: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        from tddob.controllers import controller_names

        names = controller_names()
        if self.controller not in names:
            raise UnknownNameError(
                f"controller: unknown controller {self.controller!r}; choices (closest "
                f"first): {', '.join(closest_first(str(self.controller), names))}")
        s = object.__setattr__
        if self.Mhat is None:
            if not _is_oracle(self.controller) or self.njoints is None:
                raise ConfigError(f"Mhat: controller {self.controller!r} needs the constant "
                                  "inertia estimate (nv, nv), got None")
            n = val.joint_count("nv", self.njoints)
        else:
            s(self, "Mhat", _check_mhat(self.Mhat))
            n = self.Mhat.shape[0]
        s(self, "njoints", n)
        s(self, "T", _CHECKS["T"](self.T, n))
        s(self, "Kp", _CHECKS["Kp"](self.Kp, n))
        s(self, "Kd", _CHECKS["Kd"](self.Kd, n))
        s(self, "K", _CHECKS["K"](self.K, n))
        s(self, "D", _CHECKS["D"](self.D, n))
        val.choice("K_side", self.K_side, ("left", "right"))
        val.choice("accel", self.accel, ACCEL_SOURCES)
        val.choice("estimator", self.estimator, _ESTIMATORS)
        if self.accel_cutoff is not None:
            s(self, "accel_cutoff", _CHECKS["accel_cutoff"](self.accel_cutoff, n))
        s(self, "g", _CHECKS["g"](self.g, n))

    def with_field(self, name: str, value: Any) -> LoopSpec:
        """``dataclasses.replace(self, **{name: value})`` for one of the numeric fields
        ``Kp, Kd, K, D, accel_cutoff, g, T, Mhat`` (not None), validating that field alone:
        the same spec, the same error (the other fields passed their checks when this spec
        was made, and each check returns its own output unchanged, M̂'s symmetrisation
        too, verified here; where it would not be, or a new M̂ has another size, or the
        controller left the registry, the whole replace runs). A fifth of replace's cost
        (the diagnosis varies one field at a time, hundreds of times)."""
        from dataclasses import replace

        from tddob.controllers import CONTROLLERS

        Mh = self.Mhat
        if (name not in _CHECKS and name != "Mhat") or value is None or (
                self.controller not in CONTROLLERS) or (
                name != "Mhat" and Mh is not None
                and (0.5 * Mh + 0.5 * Mh.T).tobytes() != Mh.tobytes()):
            return replace(self, **{name: value})
        if name == "Mhat":
            if Mh is None:
                return replace(self, **{name: value})
            checked = _check_mhat(value)
            if checked.shape != Mh.shape:
                return replace(self, **{name: value})
        else:
            checked = _CHECKS[name](value, self.nv)
        new = copy.copy(self)
        object.__setattr__(new, name, checked)
        return new

    @property
    def nv(self) -> int:
        return int(self.njoints)  # type: ignore[arg-type]

    @property
    def label(self) -> str:
        """A short name: "tddob[sensor]", "stddob k=2", "stddob k=1 D=1", ..."""
        c = self.controller
        if c == "tddob":
            extra = f", {self.estimator}" if self.accel == "estimated" else ""
            return f"tddob[{self.accel}{extra}]"
        if c in ("stddob", "stddob_exact"):
            s = f"{c} k={_fmt(self.K)}"
            return s + (f" D={_fmt(self.D)}" if np.any(self.D > 0) else "")
        return c

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready parameters."""
        ac = self.accel_cutoff
        return {"controller": self.controller, "label": self.label, "T": self.T,
                "Mhat": None if self.Mhat is None else self.Mhat.tolist(),
                "Kp": self.Kp.tolist(), "Kd": self.Kd.tolist(), "K": self.K.tolist(),
                "D": self.D.tolist(), "K_side": self.K_side, "accel": self.accel,
                "estimator": self.estimator,
                "accel_cutoff": None if ac is None else np.asarray(ac).tolist(),
                "g": np.asarray(self.g).tolist()}


def _check_mhat(value: Any) -> np.ndarray:
    """LoopSpec's M̂: one SPD (n, n) matrix, exactly symmetrised (read-only)."""
    Mh = np.atleast_2d(val.finite_array("Mhat", value))
    if Mh.ndim != 2:
        raise ShapeError(f"Mhat: expected one (nv, nv) matrix (analyse one arm at a "
                         f"time), got shape {Mh.shape}")
    return val.spd_matrix("Mhat", Mh, Mh.shape[0])


#: the checks of LoopSpec's numeric fields (value, nv) -> the stored value
_CHECKS: dict[str, Any] = {
    "T": lambda v, n: val.sampling_time("T", v),
    "Kp": lambda v, n: val.joint_vector("Kp", v, n, minimum=0.0, strict=True),
    "Kd": lambda v, n: val.joint_vector("Kd", v, n, minimum=0.0),
    "K": lambda v, n: val.joint_vector("K", v, n, minimum=0.0, strict=True),
    "D": lambda v, n: val.joint_vector("D", v, n, minimum=0.0),
    "accel_cutoff": lambda v, n: val.joint_vector("accel_cutoff", v, n, minimum=0.0,
                                                  strict=True),
    "g": lambda v, n: val.joint_vector("g", v, n, minimum=0.0, strict=True),
}


def _is_oracle(name: str) -> bool:
    from tddob.controllers import CONTROLLERS

    return CONTROLLERS[name].needs_robot


def _fmt(x: np.ndarray) -> str:
    return f"{x[0]:g}" if np.all(x == x[0]) else str(np.round(x, 4).tolist())


def spec_from(obj: Any) -> LoopSpec:
    """A LoopSpec from a controller (anything with ``.spec``) or a controller spec.

    Raises:
        ConfigError: not a controller the analysis knows.
        ShapeError: a batch M̂ (B, nv, nv): analyse one arm at a time.
    """
    if isinstance(obj, LoopSpec):
        return obj
    from tddob.controllers import CONTROLLERS

    spec = getattr(obj, "spec", obj)
    name = getattr(spec, "name", None)
    if name not in CONTROLLERS:
        raise ConfigError(f"spec: expected a LoopSpec or a controller from tddob.controllers "
                          f"({', '.join(CONTROLLERS)}), got {type(obj).__name__}")
    Mhat = getattr(spec, "Mhat", None)
    if Mhat is not None and np.ndim(Mhat) != 2:
        raise ShapeError(f"Mhat: expected one (nv, nv) matrix (analyse one arm at a time), "
                         f"got shape {np.shape(Mhat)}")
    kw = {f: getattr(spec, f) for f in _FIELDS if hasattr(spec, f)}
    extra = {f: getattr(spec, f) for f in CONTROLLERS[name].params
             if f not in _FIELDS and hasattr(spec, f)}
    return LoopSpec(name, Mhat, spec.T, Kp=spec.Kp, Kd=spec.Kd,
                    njoints=int(spec.nv), params=extra, **kw)


def loop_spec(name: str, *, Mhat: Any = None, T: float, Kp: Any = 80.0, Kd: Any = 40.0,
              nv: int | None = None, **params: Any) -> LoopSpec:
    """A LoopSpec with the arguments of ``tddob.controllers.build`` (no Robot needed).

    ``params`` are the controller's own parameters, as in ``CONTROLLERS[name].params``.
    """
    if nv is None and Mhat is None:
        raise ConfigError("nv: give nv or Mhat")
    from tddob.controllers import CONTROLLERS

    own = set(CONTROLLERS[name].params) if name in CONTROLLERS else set()
    unknown = sorted(set(params) - set(_FIELDS) - own - {"feedforward"})
    if unknown:
        raise ConfigError(f"{unknown[0]}: not a parameter the analysis knows; "
                          f"known: {', '.join(_FIELDS)}")
    params.pop("feedforward", None)
    extra = {k: params.pop(k) for k in list(params) if k not in _FIELDS}
    return LoopSpec(name, Mhat, T, Kp=Kp, Kd=Kd, njoints=nv, params=extra, **params)
