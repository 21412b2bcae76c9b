"""One Scenario: a frozen, serialisable description of one closed-loop run.

A :class:`Scenario` says everything a run needs, in plain JSON / TOML values: the robot
(a catalog name or a URDF path, with ``package_dirs`` and ``locked_joints``), M̂ (an
extractor of :mod:`tddob.model.inertia` or a matrix, and a scale: a number or ``"tde_safe"``),
the controller (a registry name and its parameters, Kp, Kd, its own torque bound), the
plant (friction, payload, torque limit, disturbance, sensors), the reference, the loop
(T, duration, sub-steps, integrator, logging, divergence bounds, seed) and the metrics'
windows. ``Scenario.build()`` gives the objects (Plant, controller, Reference and the
arguments of :func:`tddob.simulate`), ``Scenario.run()`` the :class:`~tddob.result.Result`
(whose ``metadata["scenario"]`` is the scenario, so a saved run can be repeated and
``tddob viz`` finds its robot).

The CLI's ``simulate``, every sweep case (a case *is* a scenario's dict), ``compare``
and the benchmark build their runs here, with **one set of defaults** (:data:`DEFAULTS`):

* T = 1 ms, duration 3 s, Kp = 80, Kd = 40 (the paper's), M̂ = ``constant_part``,
  no friction, no payload, no torque limit, exact sensors, an ideal interface (no
  torque-rate limit, no drive gravity, no jitter, no missed cycles), Euler, the plant step
  chosen for accuracy (``substeps = "auto"``, :mod:`tddob.loop.step`);
* **the start and the goal**: where ``reference.q_start`` is not given, the start is the
  neutral configuration, and the middle of a joint's range where neutral lies outside
  it; where ``q_goal`` is not given, the goal is start + 0.5 rad, or start - 0.5 rad
  where + leaves the range, or the middle of [start, upper] where both do. Values the
  user *gives* are never moved: nothing is silently clamped;
* **out-of-limit references** (a given start, or a reference leaving the position or
  velocity limits): ``check_reference = "error"`` refuses them (one line naming the
  joint), everywhere: the CLI, sweeps (an error row), Python. ``"warn"`` or ``"ignore"``
  runs them anyway.

A Scenario is checked once, at the boundary, against one declared schema
(:data:`SCHEMA`, built of :mod:`tddob._input`'s specs over :mod:`tddob._validate`'s
validators): every key's type, and its range where the range does not depend on the
robot (T, duration, bounds, counts, friction and noise >= 0, ...); what depends on the
robot (a vector's length, joint limits, M̂'s size) is checked where it is used. A dict
from Python goes through the same bounds as a file (nesting depth, integer width,
string keys). :func:`normalise` alone (what a sweep does to every case before running
it) checks the structure only: a case whose values are invalid is an error row, not a
sweep that stops. ``from_dict`` accepts the
shortcuts ``K`` / ``D`` (into ``params``), ``friction = "paper"``, ``reference =
"paper"`` and ``payload = 0.5`` (kg at the last frame).
"""

from __future__ import annotations

import copy
import json
import math
import re
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from tddob import _input as inp
from tddob import _validate as val
from tddob.errors import ConfigError, ReferenceLimitError, closest_first

__all__ = ["Scenario", "BuiltScenario", "DEFAULTS", "REFERENCE_KINDS", "normalise",
           "canonical_json", "default_start", "default_goal", "CHECK_REFERENCE",
           "parse_controller", "controller_label", "mhat_of", "save_run", "SCHEMA", "validate",
           "to_toml"]

#: every key of a scenario with its default (``robot`` has none: it is required); the
#: one set of defaults, read from :class:`Scenario`'s fields (filled in at the end of the module)
DEFAULTS: dict[str, Any] = {}
#: shortcuts that land in ``params`` when the controller has that parameter
_PARAM_SHORTCUTS = ("K", "D")

REFERENCE_KINDS: dict[str, dict[str, Any]] = {
    "step": {"q_start": None, "q_goal": None, "t0": 0.0},
    "quintic": {"q_start": None, "q_goal": None, "move_time": 1.0, "t0": 0.0},
    "trapezoidal": {"q_start": None, "q_goal": None, "v_max": 1.0, "a_max": 2.0, "t0": 0.0},
    "sinusoid": {"q_start": None, "amplitude": 0.2, "freq": 0.5},
}
_FRICTION = {"Fc": 0.0, "Fv": 0.0, "smooth_velocity": None}
_PAYLOAD = {"mass": None, "frame": None, "com": [0.0, 0.0, 0.0]}
_NOISE = {"position": 0.0, "velocity": 0.0, "acceleration": 0.0, "counts_per_rev": None,
          "velocity_from_position": False}
_DISTURBANCE = {
    "step": {"value": 0.0, "t0": 0.0},
    "sinusoid": {"amplitude": 0.0, "freq": 0.0, "phase": 0.0, "offset": 0.0},
}
_METRICS = {"t_start": 0.0, "ss_window": 0.5}
_INT_KEYS = {"seed", "substeps", "counts_per_rev", "log_every"}
#: the keywords of ``controllers.build`` that a scenario sets itself (never ``params``)
_BUILD_KEYS = {"Kp": "Kp", "Kd": "Kd", "T": "T", "tau_limit": "controller_tau_limit",
               "Mhat": "mhat", "nv": "", "robot": "", "name": "controller"}
#: what a reference outside the joint limits does (the one policy: refuse it)
CHECK_REFERENCE = ("error", "warn", "ignore")
#: the named M̂ scalings (``mhat_scale``): the TDE-safe alpha, or its upper side only
MHAT_SCALES = ("tde_safe", "tde_safe_upper")
#: the loop strategies of :func:`tddob.simulate` (``loop=``)
LOOPS = ("auto", "reference", "fused", "kernel")
#: the paper's scenario (Section V), as ``reference = "paper"`` / ``friction = "paper"``
PAPER_REFERENCE = {"kind": "step", "q_start": [0.7854, -0.7854], "q_goal": [1.355, 0.7854],
                   "t0": 0.0}
PAPER_FRICTION = {"Fc": 5.0, "Fv": 3.0, "smooth_velocity": None}


# ----------------------------------------------------------------------- canonical
def _canon(x: Any, key: str = "") -> Any:
    """JSON-canonical value: floats (ints where ``key`` is an integer key), sorted dicts."""
    if isinstance(x, bool) or x is None or isinstance(x, str):
        return x
    if isinstance(x, Mapping):
        return {str(k): _canon(v, str(k)) for k, v in sorted(x.items(), key=lambda kv: str(kv[0]))}
    if isinstance(x, (list, tuple)):
        return [_canon(v, key) for v in x]
    if hasattr(x, "tolist") and not isinstance(x, (int, float)):  # numpy arrays / scalars
        return _canon(x.tolist(), key)
    if isinstance(x, (int, float)):
        f = float(x)
        if not math.isfinite(f):
            return "nan" if math.isnan(f) else ("inf" if f > 0 else "-inf")
        if key in _INT_KEYS and f.is_integer():
            return int(f)
        return 0.0 if f == 0.0 else f  # -0.0 -> 0.0
    raise ConfigError(f"{key or 'value'}: expected numbers, strings, booleans, lists or "
                      f"tables, got {type(x).__name__}")


def canonical_json(obj: Any) -> str:
    """The canonical JSON text of a normalised case (sorted keys, no spaces)."""
    return json.dumps(_canon(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)


def _unknown(where: str, keys: Iterable[str], known: Iterable[str]) -> None:
    known = list(known)
    bad = sorted(set(keys) - set(known))
    if bad:
        raise ConfigError(f"{where}{bad[0]}: unknown key; known (closest first): "
                          f"{', '.join(closest_first(bad[0], known))}")


def _table(where: str, value: Any, defaults: Mapping[str, Any]) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where}: expected a table, got {value!r}")
    _unknown(f"{where}.", value, defaults)
    return {**copy.deepcopy(dict(defaults)), **value}


def _kinded(where: str, value: Mapping[str, Any],
            kinds: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """A table with a ``kind`` (default "step") among ``kinds``, filled from its defaults."""
    kind = value.get("kind", "step")
    if not isinstance(kind, str) or kind not in kinds:
        raise ConfigError(f"{where}.kind: expected one of {', '.join(kinds)}; got {kind!r}")
    rest = {k: v for k, v in value.items() if k != "kind"}
    return {"kind": kind, **_table(f"{where} ({kind})", rest, kinds[kind])}


def _norm_reference(value: Any) -> dict[str, Any]:
    if value == "paper":
        return copy.deepcopy(PAPER_REFERENCE)
    if not isinstance(value, Mapping):
        raise ConfigError(f"reference: expected a table or \"paper\", got {value!r}")
    return _kinded("reference", value, REFERENCE_KINDS)


def _norm_friction(value: Any) -> dict[str, Any] | None:
    if value is None or value is False or value == "none":
        return None
    if value == "paper":
        return dict(PAPER_FRICTION)
    return _table("friction", value, _FRICTION)


def _norm_payload(value: Any) -> dict[str, Any] | None:
    if value is None or value is False:
        return None
    if not isinstance(value, Mapping):
        value = {"mass": value}
    out = _table("payload", value, _PAYLOAD)
    if isinstance(out["mass"], (int, float)) and not isinstance(out["mass"], bool) \
            and out["mass"] == 0:
        return None  # a grid over masses may include 0: no payload
    return out


def _norm_noise(value: Any) -> dict[str, Any] | None:
    if value is None or value is False:
        return None
    out = _table("noise", value, _NOISE)
    if all(out[k] == _NOISE[k] for k in _NOISE):
        return None  # exact sensors: the same case as no noise table
    return out


def _norm_disturbance(value: Any) -> dict[str, Any] | None:
    if value is None or value is False:
        return None
    if not isinstance(value, Mapping):
        raise ConfigError(f"disturbance: expected a table, got {value!r}")
    return _kinded("disturbance", value, _DISTURBANCE)


def _strings(key: str, value: Any) -> list[str]:
    if isinstance(value, (str, Path)):
        value = [value]
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, (str, Path))
                                                        for v in value):
        raise ConfigError(f"{key}: expected a list of strings, got {value!r}"[:200])
    return [str(v) for v in value]


def normalise(case: Mapping[str, Any]) -> dict[str, Any]:
    """The canonical form of a scenario's dict: defaults filled in, shortcuts expanded,
    numbers as floats (ints for seed, substeps, counts_per_rev, log_every), sorted keys.

    Raises:
        ConfigError: an unknown key, a missing robot, a malformed table, or ``K`` / ``D``
            given both as a shortcut and in ``params``.
    """
    if not isinstance(case, Mapping):
        raise ConfigError(f"case: expected a table of parameters, got {type(case).__name__}")
    inp.check_tree(case, "")  # depth, self-reference, integer width, string keys
    _unknown("", case, [*DEFAULTS, *_PARAM_SHORTCUTS])
    if case.get("robot") is None:
        raise ConfigError("robot: every case needs a robot (a catalog name or a URDF path)")
    out: dict[str, Any] = {k: copy.deepcopy(v) for k, v in DEFAULTS.items()}
    out.update({k: copy.deepcopy(v) for k, v in case.items() if k not in _PARAM_SHORTCUTS})
    if not isinstance(out["robot"], str):
        raise ConfigError(f"robot: expected a catalog name or a URDF path, got {out['robot']!r}")
    if not isinstance(out["controller"], str):
        raise ConfigError(f"controller: expected a registry name, got {out['controller']!r}")
    params = out["params"]
    if not isinstance(params, Mapping):
        raise ConfigError(f"params: expected a table of controller parameters, got {params!r}")
    params = dict(params)
    if ":" in out["controller"]:  # "stddob:K=2": the spelling of every surface
        name, inline = parse_controller(out["controller"])
        both = sorted(set(inline) & set(params))
        if both:
            raise ConfigError(f"controller: {both[0]} given both in {out['controller']!r} "
                              f"and in params")
        out["controller"], params = name, {**inline, **params}
    from tddob.controllers import CONTROLLERS

    info = CONTROLLERS.get(out["controller"])
    for key in _PARAM_SHORTCUTS:
        if key in case:
            if key in params:
                raise ConfigError(f"{key}: given both as {key} and as params.{key}")
            if info is not None and key in info.params:
                params[key] = case[key]
            # a controller without K / D: dropped, so a grid over K runs PD once
    clash = sorted(set(params) & set(_BUILD_KEYS))
    if clash:
        own = _BUILD_KEYS[clash[0]]
        raise ConfigError(f"{clash[0]}: not a parameter of controller {out['controller']!r} "
                          "(given in params or NAME:KEY=VALUE); "
                          + (f"set the scenario's {own} instead" if own else
                             "tddob sets it from the robot"))
    if info is not None:
        params = {**copy.deepcopy(dict(info.params)), **params}
    out["params"] = params
    out["reference"] = _norm_reference(out["reference"])
    out["friction"] = _norm_friction(out["friction"])
    out["payload"] = _norm_payload(out["payload"])
    out["noise"] = _norm_noise(out["noise"])
    out["disturbance"] = _norm_disturbance(out["disturbance"])
    out["metrics"] = _table("metrics", out["metrics"], _METRICS)
    if out["tau_limit"] is None:  # off, spelt one way (None would read as "the default")
        out["tau_limit"] = "none"
    for key in ("package_dirs", "locked_joints"):
        out[key] = _strings(key, out[key])
    if out["check_reference"] not in CHECK_REFERENCE:
        raise ConfigError(f"check_reference: expected one of {', '.join(CHECK_REFERENCE)}; "
                          f"got {out['check_reference']!r}")
    if out["loop"] not in LOOPS:
        raise ConfigError(f"loop: expected one of {', '.join(LOOPS)}; got {out['loop']!r}")
    return _canon(out)  # type: ignore[no-any-return]


# ------------------------------------------------------------------------ schema
def _move_time(name: str, value: Any) -> float:
    from tddob.references import move_time

    return move_time(name, value)


def _schema() -> inp.Table:
    """The one declared schema of a normalised scenario (see the module docstring)."""
    from tddob.loop.config import INTEGRATORS

    num = inp.Num(finite=False)  # any number: its use decides (a per-joint check, ...)
    vec = inp.Vec(num)  # a number or one per joint
    nonneg = inp.Vec(inp.Num(0.0))
    positive = inp.Vec(inp.Num(0.0, strict=True))
    opt = lambda spec: inp.AnyOf(inp.Null(), spec)  # noqa: E731
    nums = inp.Vec(num, scalar=False)
    time = inp.Num()
    reference = inp.Kinded({
        "step": inp.Table({"q_start": opt(vec), "q_goal": opt(vec), "t0": time}),
        "quintic": inp.Table({"q_start": opt(vec), "q_goal": opt(vec), "t0": time,
                              "move_time": inp.Num(checker=_move_time)}),
        "trapezoidal": inp.Table({"q_start": opt(vec), "q_goal": opt(vec), "t0": time,
                                  "v_max": positive, "a_max": positive}),
        "sinusoid": inp.Table({"q_start": opt(vec), "amplitude": vec, "freq": nonneg}),
    }, "step")
    disturbance = inp.Kinded({
        "step": inp.Table({"value": vec, "t0": time}),
        "sinusoid": inp.Table({"amplitude": vec, "freq": nonneg, "phase": vec, "offset": vec}),
    }, "step")
    param = inp.AnyOf(num, inp.Bool(), inp.Str(), nums, inp.Mat(), inp.Null())
    return inp.Table({
        "robot": inp.Str(nonempty=True),
        "package_dirs": inp.ListOf(inp.Str(nonempty=True)),
        "locked_joints": inp.ListOf(inp.Str(nonempty=True)),
        "controller": inp.Str(nonempty=True),
        "params": inp.Table({}, extra=param),
        "Kp": vec, "Kd": vec,
        "T": inp.Num(checker=val.sampling_time),
        "duration": inp.Num(checker=val.positive_scalar),
        "mhat": inp.AnyOf(inp.Str(nonempty=True), inp.Mat()),
        "mhat_scale": inp.AnyOf(inp.Num(0.0, strict=True), inp.Str(MHAT_SCALES)),
        "friction": opt(inp.Table({"Fc": nonneg, "Fv": nonneg,
                                   "smooth_velocity": opt(inp.Num(0.0, strict=True))})),
        "payload": opt(inp.Table({"mass": inp.Num(0.0), "frame": opt(inp.Str()),
                                  "com": inp.Vec(inp.Num(), scalar=False)})),
        "reference": reference,
        "noise": opt(inp.Table({"position": vec, "velocity": vec,  # ranges: the Sensors'
                                "acceleration": vec,
                                "counts_per_rev": opt(inp.Int(1)),
                                "velocity_from_position": inp.Bool()})),
        "seed": inp.Int(0),
        "tau_limit": inp.AnyOf(inp.Str(("urdf", "none")), positive),
        "tau_rate_limit": opt(positive),
        "drive_gravity": inp.Bool(),
        "jitter": inp.Num(0.0),
        "missed_cycles": inp.Num(0.0),  # < 1: the Interface's (its message says why)
        "controller_tau_limit": opt(positive),
        "disturbance": opt(disturbance),
        "substeps": inp.AnyOf(inp.Int(1, val.MAX_STEPS), inp.Str(("auto",))),
        "integrator": inp.Str(INTEGRATORS),
        "q_bound": inp.Num(0.0, strict=True, finite=False),
        "v_bound": inp.Num(0.0, strict=True, finite=False),
        "log_every": inp.Int(1, val.MAX_STEPS),
        "check_reference": inp.Str(CHECK_REFERENCE),
        "loop": inp.Str(LOOPS),
        "metrics": inp.Table({"t_start": inp.Num(0.0), "ss_window": inp.Num(0.0, strict=True)}),
    }, required=("robot",))


#: the declared schema of a scenario (:func:`validate`); a sweep case is checked against
#: it when it is built, so a bad value is that case's error row
SCHEMA = _schema()


def validate(case: Mapping[str, Any]) -> dict[str, Any]:
    """The normalised case, checked against :data:`SCHEMA` (one ConfigError line)."""
    norm = normalise(case)
    inp.validate(SCHEMA, norm)
    return norm


# ----------------------------------------------------------------------- TOML text
_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(k: str) -> str:
    return k if _BARE.match(k) else _toml_str(k)


def _toml_str(x: str) -> str:
    return json.dumps(x, ensure_ascii=False).replace("\x7f", "\\u007f")  # DEL: TOML escapes it


def _toml_value(x: Any, where: str) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, str):
        return _toml_str(x)
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        if not math.isfinite(x):
            return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
        return repr(x)
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_toml_value(v, where) for v in x) + "]"
    if isinstance(x, Mapping):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(v, where)}"
                               for k, v in x.items() if v is not None) + "}"
    raise ConfigError(f"{where}: {type(x).__name__} has no TOML spelling")


def to_toml(data: Mapping[str, Any]) -> str:
    """A scenario's dict as TOML text (None left out: TOML has no null; every key that may
    be None defaults to None, so the meaning is kept); ``tomllib`` reads it back equal."""
    head, tables = [], []
    for k, v in data.items():
        if v is None:
            continue
        if isinstance(v, Mapping):
            tables.append((k, v))
        else:
            head.append(f"{_toml_key(k)} = {_toml_value(v, k)}")
    out = head
    for k, v in tables:
        out += ["", f"[{_toml_key(k)}]"]
        out += [f"{_toml_key(kk)} = {_toml_value(vv, f'{k}.{kk}')}" for kk, vv in v.items()
                if vv is not None]
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------- start and goal
def default_start(robot: Any) -> np.ndarray:
    """The default start: neutral, or the middle of a joint's range where neutral is
    outside it (unlimited joints keep neutral)."""
    lo, hi = robot.position_limits
    q = robot.coordinates(robot.neutral())
    with np.errstate(invalid="ignore"):  # unlimited joints (inf - inf) are never outside
        return np.asarray(np.where((q < lo) | (q > hi), 0.5 * (lo + hi), q), dtype=float)


def default_goal(robot: Any, q_start: np.ndarray) -> np.ndarray:
    """The default goal: start + 0.5 rad, or - 0.5 rad where + leaves the range, or the
    middle of [start, upper] where both do."""
    lo, hi = robot.position_limits
    return np.asarray(np.where(q_start + 0.5 <= hi, q_start + 0.5,
                               np.where(q_start - 0.5 >= lo, q_start - 0.5,
                                        0.5 * (q_start + hi))), dtype=float)


def _vec(name: str, value: Any, nv: int) -> Any:
    """Scalar or length-nv list as given, refused otherwise (validation happens downstream)."""
    if value is None or isinstance(value, (int, float)) and not isinstance(value, bool):
        return value
    arr = np.asarray(value, dtype=float)
    if arr.shape not in ((), (nv,)):
        got = arr.shape[0] if arr.ndim == 1 else arr.shape
        raise ConfigError(f"{name}: expected a scalar or {nv} values, got {got}")
    return arr


def _joints(name: str, value: Any, nv: int) -> np.ndarray:
    return np.asarray(_vec(name, value, nv), dtype=float) * np.ones(nv)


def _check_start(robot: Any, q_start: np.ndarray, policy: str) -> None:
    """A given start outside the position limits: refused ("error") or warned about."""
    lo, hi = robot.position_limits
    bad = np.flatnonzero((q_start < lo) | (q_start > hi))
    if not bad.size or policy == "ignore":
        return
    j = int(bad[0])
    text = (f"reference.q_start: joint {robot.joint_names[j]!r} = {q_start[j]:g} is outside "
            f"its limits [{lo[j]:g}, {hi[j]:g}]")
    if policy == "error":
        raise ReferenceLimitError(text + " (check_reference = \"warn\" to run it anyway)")
    from tddob.references import ReferenceLimitWarning

    warnings.warn(text, ReferenceLimitWarning, stacklevel=3)


def _reference(ref: Mapping[str, Any], robot: Any, policy: str
               ) -> tuple[Any, np.ndarray, np.ndarray]:
    from tddob import references as R

    nv = robot.nv
    start = ref.get("q_start")
    if start is None:
        q_start = default_start(robot)
    else:
        q_start = _joints("reference.q_start", start, nv)
        _check_start(robot, q_start, policy)
    kind = ref["kind"]
    obj: Any
    if kind == "sinusoid":
        obj = R.Sinusoid(q_start, _vec("reference.amplitude", ref["amplitude"], nv),
                         _vec("reference.freq", ref["freq"], nv))
        return obj, q_start, q_start
    goal = ref.get("q_goal")
    q_goal = (default_goal(robot, q_start) if goal is None
              else _joints("reference.q_goal", goal, nv))
    t0 = ref["t0"]
    if kind == "step":
        obj = R.Step(q_start if t0 else None, q_goal, t0=t0)
    elif kind == "quintic":
        obj = R.Quintic(q_start, q_goal, ref["move_time"], t0=t0)
    else:
        obj = R.Trapezoidal(q_start, q_goal, _vec("reference.v_max", ref["v_max"], nv),
                            _vec("reference.a_max", ref["a_max"], nv), t0=t0)
    return obj, q_start, q_goal


_mhats: dict[str, np.ndarray] = {}


def mhat_of(robot: Any, mhat: Any, scale: Any, *, cache: bool = False) -> np.ndarray:
    """M̂ = scale · (extractor ``mhat`` of ``robot``, or the user's matrix); ``scale`` a
    number > 0, ``"tde_safe"`` (:func:`tddob.model.inertia.tde_safe`, margin 0.1, side both)
    or ``"tde_safe_upper"`` (the same, bounding only the upper side)."""
    from tddob.model import inertia

    key = canonical_json([robot.name, robot.variant, robot.locked_joints, mhat, scale])
    if cache and key in _mhats:
        return _mhats[key]
    M = inertia.extract(mhat, robot) if isinstance(mhat, str) else \
        inertia.user_matrix(mhat, robot.nv)
    if scale in MHAT_SCALES:
        try:
            alpha = inertia.tde_safe(robot, M, side="both" if scale == "tde_safe" else "upper")
        except ConfigError as e:  # inertia's words (margin, side=) are not this key's
            why = str(e).removeprefix("margin: ").removesuffix("; or use side='upper')")
            hint = "; tde_safe_upper bounds only the upper side)" if scale == "tde_safe" else ")"
            raise ConfigError(f"mhat_scale: {scale}: {why}{hint}") from e
    elif isinstance(scale, str):
        raise ConfigError(f"mhat_scale: expected a number > 0, \"tde_safe\" or "
                          f"\"tde_safe_upper\", got {scale!r}")
    else:
        alpha = scale
    M = inertia.scaled(M, alpha)
    if cache:
        _mhats[key] = M
    return M


# ------------------------------------------------------------------------ built
@dataclass
class BuiltScenario:
    """The objects of one scenario (what :func:`tddob.simulate` takes).

    Attributes:
        robot: the nominal Robot (M̂ comes from it).
        plant: the Plant (its robot carries the payload, if any).
        controller, reference: the built objects.
        q0, q_goal: (nv,) start and goal [rad].
        sim_kwargs: the keyword arguments of :func:`tddob.simulate` (T, duration, q0, v0,
            substeps, integrator, log_every, seed, q_bound, v_bound, check_reference).
        metric_kwargs: of :func:`tddob.metrics.joint_metrics`.
    """

    robot: Any
    plant: Any
    controller: Any
    reference: Any
    q0: np.ndarray
    q_goal: np.ndarray
    sim_kwargs: dict[str, Any]
    metric_kwargs: dict[str, Any]


def _plant(s: Scenario, robot: Any, true_robot: Any) -> Any:
    from tddob.plant import (
        Friction,
        Interface,
        Plant,
        Sensors,
        SinusoidDisturbance,
        StepDisturbance,
    )

    nv = robot.nv
    fr = s.friction
    friction = None if fr is None else Friction(Fc=_vec("friction.Fc", fr["Fc"], nv),
                                                Fv=_vec("friction.Fv", fr["Fv"], nv),
                                                smooth_velocity=fr["smooth_velocity"])
    nz = s.noise
    sensors = None
    if nz is not None:
        sensors = Sensors(position_noise=_vec("noise.position", nz["position"], nv),
                          velocity_noise=_vec("noise.velocity", nz["velocity"], nv),
                          acceleration_noise=_vec("noise.acceleration", nz["acceleration"], nv),
                          counts_per_rev=nz["counts_per_rev"],
                          velocity="difference" if nz["velocity_from_position"] else "measured")
    ds = s.disturbance
    dist: Any = None
    if ds is not None:
        if ds["kind"] == "step":
            dist = StepDisturbance(_vec("disturbance.value", ds["value"], nv), t0=ds["t0"])
        else:
            dist = SinusoidDisturbance(_vec("disturbance.amplitude", ds["amplitude"], nv),
                                       _vec("disturbance.freq", ds["freq"], nv),
                                       _vec("disturbance.phase", ds["phase"], nv),
                                       _vec("disturbance.offset", ds["offset"], nv))
    tl = s.tau_limit
    interface = Interface(tau_rate_limit=_vec("tau_rate_limit", s.tau_rate_limit, nv),
                          drive_gravity=s.drive_gravity, jitter=s.jitter,
                          missed_cycles=s.missed_cycles)
    return Plant(true_robot, friction=friction,
                 tau_limit=tl if isinstance(tl, str) or tl is None else _vec("tau_limit", tl, nv),
                 disturbance=dist, sensors=sensors, interface=interface)


# --------------------------------------------------------------------- scenario
@dataclass(frozen=True)
class Scenario:
    """One closed-loop run, described in plain values (see the module docstring).

    Every field is normalised in ``__post_init__`` (defaults filled in, the controller's
    own parameter defaults too, tables completed, numbers as floats), so two scenarios
    that mean the same run compare equal and have the same :attr:`id`. Treat the nested
    tables as read-only; change a scenario with :meth:`replace`.

    Attributes:
        robot: a catalog name (``tddob robots``) or a URDF path.
        package_dirs: folders ``package://`` resolves against.
        locked_joints: joints locked at neutral (added to a catalog arm's own locks).
        controller: a registry name (``tddob controllers``); params: its parameters.
        Kp, Kd: [1/s^2], [1/s], scalar or per joint.
        mhat: an extractor name (``tddob.model.inertia.EXTRACTORS``) or an (nv, nv) matrix.
        mhat_scale: a number > 0, ``"tde_safe"`` or ``"tde_safe_upper"``.
        controller_tau_limit: the controller's own |tau| bound [N m] (None: none).
        friction: None or ``{Fc, Fv, smooth_velocity}`` (``"paper"``: Fc = 5, Fv = 3).
        payload: None or ``{mass, frame, com}`` (a number: kg at the last frame).
        tau_limit: the plant's torque limit: ``"urdf"`` (the default: the URDF's effort
            limits), [N m], or ``"none"`` / None (off).
        tau_rate_limit, drive_gravity, jitter, missed_cycles: the real interface
            (:class:`tddob.plant.Interface`): the drive's torque-rate limit [N m/s] (None:
            none), whether the drive adds g(q) itself, the commands' lateness bound [s],
            the probability of a missed cycle.
        disturbance: None or ``{kind: step | sinusoid, ...}``.
        noise: the sensors: None (exact) or ``{position, velocity, acceleration,
            counts_per_rev, velocity_from_position}``.
        reference: ``{kind: step | quintic | trapezoidal | sinusoid, q_start, q_goal, ...}``.
        T, duration: [s]. substeps: int or ``"auto"`` (the default: the step chosen for
            accuracy from the closed loop's modes, :mod:`tddob.loop.step`).
        integrator: ``"euler"`` or ``"rk4"``. log_every: log every n-th instant.
        seed: the sensors' seed. q_bound, v_bound: the divergence bounds.
        check_reference: ``"error"`` | ``"warn"`` | ``"ignore"`` (out-of-limit references).
        loop: the strategy of :func:`tddob.simulate`: ``"auto"`` | ``"reference"`` |
            ``"fused"`` | ``"kernel"`` (the Result's ``metadata["loop"]`` says which ran).
        metrics: ``{t_start, ss_window}`` of :func:`tddob.metrics.joint_metrics`.
    """

    robot: str
    package_dirs: list[str] = field(default_factory=list)
    locked_joints: list[str] = field(default_factory=list)
    controller: str = "pd"
    params: dict[str, Any] = field(default_factory=dict)
    Kp: Any = 80.0
    Kd: Any = 40.0
    T: float = 1e-3
    duration: float = 3.0
    mhat: Any = "constant_part"
    mhat_scale: Any = 1.0
    friction: Any = None
    payload: Any = None
    reference: Any = field(default_factory=lambda: {"kind": "step"})
    noise: Any = None
    seed: int = 0
    tau_limit: Any = "urdf"
    tau_rate_limit: Any = None
    drive_gravity: bool = False
    jitter: float = 0.0
    missed_cycles: float = 0.0
    controller_tau_limit: Any = None
    disturbance: Any = None
    substeps: Any = "auto"
    integrator: str = "euler"
    q_bound: float = 1e3
    v_bound: float = 1e4
    log_every: int = 1
    check_reference: str = "error"
    loop: str = "auto"
    metrics: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        norm = validate({f.name: getattr(self, f.name) for f in fields(self)})
        for k, v in norm.items():
            object.__setattr__(self, k, v)

    def __hash__(self) -> int:
        return hash(self.to_json())

    # ------------------------------------------------------------ serialisation
    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Scenario:
        """From plain values (a sweep case, a TOML table, :meth:`to_dict`'s output);
        accepts the shortcuts ``K`` / ``D`` and ``"paper"`` (see the module docstring)."""
        return cls(**normalise(data))

    def to_dict(self, *, drop_none: bool = False) -> dict[str, Any]:
        """The normalised scenario as JSON values (every key; :meth:`from_dict` inverts it).

        Args:
            drop_none: leave out the keys whose value is None (TOML has no null; every
                key that may be None defaults to None, so the meaning is the same: an
                unlimited plant is ``tau_limit = "none"``, never None, after normalising).
        """
        out = copy.deepcopy({f.name: getattr(self, f.name) for f in fields(self)})
        return _drop_none(out) if drop_none else out

    def to_json(self) -> str:
        """Canonical JSON (sorted keys, no spaces): equal scenarios, equal text."""
        return canonical_json(self.to_dict())

    @classmethod
    def from_json(cls, text: str, *, label: str = "scenario") -> Scenario:
        """From JSON text (bounded depth and integers, :mod:`tddob._input`)."""
        if not isinstance(text, str):
            raise ConfigError(f"text: expected JSON text, got {type(text).__name__}")
        return cls.from_dict(inp.json_loads(text, label))

    @classmethod
    def load(cls, path: str | Path) -> Scenario:
        """From a ``.toml`` file (a table of the scenario's keys) or JSON (any other suffix).

        Only a regular UTF-8 file of at most 16 MiB is read (:mod:`tddob._input`).
        """
        if not isinstance(path, (str, Path)):
            raise ConfigError(f"path: expected a file path, got {type(path).__name__}")
        text = inp.read_text(path, what="scenario")
        label = inp.label_of(path)
        data = (inp.toml_loads(text, label) if Path(path).suffix.lower() == ".toml"
                else inp.json_loads(text, label))
        return _named(label, cls.from_dict, data)

    def save(self, path: str | Path) -> Path:
        """Write the scenario (atomically): TOML for a ``.toml`` path, JSON otherwise;
        :meth:`load` reads either back equal."""
        from tddob.io import write_json, write_text

        if Path(path).suffix.lower() == ".toml":
            return Path(write_text(path, to_toml(self.to_dict(drop_none=True))))
        return Path(write_json(path, self.to_dict()))

    @property
    def label(self) -> str:
        """The controller in the one spelling, parameters at their defaults left out
        (``"stddob:K=2"``; :func:`controller_label`)."""
        return controller_label(self.controller, self.params, omit_defaults=True)

    @property
    def id(self) -> str:
        """16 hex digits of SHA-256 of :meth:`to_json` (a sweep case's id)."""
        import hashlib

        return hashlib.sha256(self.to_json().encode()).hexdigest()[:16]

    def replace(self, **changes: Any) -> Scenario:
        """A copy with ``changes`` (shortcuts accepted), normalised again."""
        data = {**self.to_dict(), **changes}
        for key in _PARAM_SHORTCUTS:  # K = 3 replaces params.K
            if key in changes and key in data["params"]:
                data["params"] = {**data["params"], key: data.pop(key)}
        return Scenario.from_dict(data)

    # ----------------------------------------------------------------- running
    def build(self, *, cache: bool = False) -> BuiltScenario:
        """The Plant, controller, reference and :func:`tddob.simulate` arguments.

        Args:
            cache: reuse the Robot and M̂ loaded earlier in this process for the same
                arguments (sweeps build many cases of one arm).

        Raises:
            TddobError (ConfigError, UnknownNameError, URDFError, ReferenceLimitError...):
                invalid values, named by their key.
        """
        from tddob.controllers import CONTROLLERS, build
        from tddob.model.load import load_robot

        robot = load_robot(self.robot, package_dirs=self.package_dirs,
                           locked_joints=self.locked_joints, cache=cache)
        nv = robot.nv
        pl = self.payload
        true_robot = robot if pl is None else robot.with_payload(pl["mass"], pl["frame"],
                                                                 com=pl["com"])
        info = CONTROLLERS.get(self.controller)
        common = {"nv": nv, "T": self.T, "Kp": _vec("Kp", self.Kp, nv),
                  "Kd": _vec("Kd", self.Kd, nv),
                  "tau_limit": _vec("controller_tau_limit", self.controller_tau_limit, nv)}
        if info is not None and info.needs_robot:
            # the oracles are given the arm they control, i.e. the true one (with payload)
            controller = build(self.controller, robot=true_robot, **common, **self.params)
        else:
            controller = build(self.controller,
                               Mhat=mhat_of(robot, self.mhat, self.mhat_scale, cache=cache),
                               **common, **self.params)
        plant = _plant(self, robot, true_robot)
        reference, q0, q_goal = _reference(self.reference, robot, self.check_reference)
        substeps = self.substeps  # "auto" is resolved by simulate (tddob.loop.step)
        sim_kwargs = {"T": self.T, "duration": self.duration, "q0": q0, "v0": np.zeros(nv),
                      "substeps": substeps, "integrator": self.integrator,
                      "log_every": self.log_every, "seed": self.seed, "q_bound": self.q_bound,
                      "v_bound": self.v_bound, "check_reference": self.check_reference,
                      "loop": self.loop}
        return BuiltScenario(robot, plant, controller, reference, q0, q_goal, sim_kwargs,
                             dict(self.metrics))

    def run(self, *, progress: bool = False, cache: bool = False) -> Any:
        """Build and simulate; the Result's ``metadata["scenario"]`` is :meth:`to_dict`.

        Args:
            progress: a tqdm bar.  cache: as in :meth:`build`.
        """
        from tddob.loop import simulate

        b = self.build(cache=cache)
        result = simulate(b.plant, b.controller, b.reference, progress=progress,
                          **b.sim_kwargs)
        result.metadata["scenario"] = self.to_dict()
        return result


def _named(label: str, fn: Any, data: Any) -> Any:
    """``fn(data)``, a refusal's message prefixed with the file it came from."""
    from tddob.errors import TddobError

    try:
        return fn(data)
    except TddobError as e:
        if str(e).startswith(label):
            raise
        raise type(e)(f"{label}: {e}") from None


def _drop_none(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _drop_none(v) for k, v in x.items() if v is not None}
    return x


def _field_defaults() -> dict[str, Any]:
    from dataclasses import MISSING

    out: dict[str, Any] = {}
    for f in fields(Scenario):
        if f.default is not MISSING:
            out[f.name] = f.default
        elif f.default_factory is not MISSING:
            out[f.name] = f.default_factory()
        else:
            out[f.name] = None  # robot: required
    return out


DEFAULTS.update(_field_defaults())


# ------------------------------------------------------------------------ outputs
def save_run(result: Any, out: str | Path, *, plots: bool = True
             ) -> tuple[dict[str, str], list[dict[str, Any]]]:
    """A run's files in the folder ``out`` (what ``tddob simulate`` writes), atomically:
    result.npz and result.json (:meth:`Result.save`), metrics.csv and metrics.md
    (:func:`tddob.metrics.joint_metrics`), and with ``plots`` (and at least one logged
    row) tracking.png and friction.png.

    Returns:
        (files: key -> path written, the metrics rows).
    """
    from tddob import metrics

    d = Path(out)
    files = {"result": str(result.save(d / "result.npz")), "metadata": str(d / "result.json")}
    rows = metrics.joint_metrics(result)
    run_rows = metrics.with_run(rows, result)  # the files say whether (and when) it diverged
    files["metrics_csv"] = str(metrics.write_csv(d / "metrics.csv", run_rows))
    files["metrics_md"] = str(metrics.write_markdown(d / "metrics.md", run_rows))
    if plots and len(result) > 0:
        result.plot(d / "tracking.png")
        files["tracking_png"] = str(d / "tracking.png")
        result.plot_friction(d / "friction.png")
        files["friction_png"] = str(d / "friction.png")
    return files, rows


# -------------------------------------------------------------- controller spellings
def parse_controller(text: str) -> tuple[str, dict[str, Any]]:
    """``"stddob:K=2,D=10"`` -> ``("stddob", {"K": 2.0, "D": 10.0})``: the one spelling
    of a controller with parameters on every surface (``tddob simulate --controller``,
    ``compare --controllers``, a sweep's ``controller``, the benchmark's rows). Values
    are read as JSON (numbers, true / false), else kept as text (``accel=sensor``).

    Raises:
        ConfigError: an empty name or a parameter without ``=``.
    """
    if not isinstance(text, str):
        raise ConfigError(f"controller: expected a registry name, got {text!r}")
    name, _, rest = text.partition(":")
    name = name.strip()
    if not name:
        raise ConfigError(f"controller: expected NAME or NAME:KEY=VALUE,..., got {text!r}")
    params: dict[str, Any] = {}
    for item in filter(None, (p.strip() for p in rest.split(","))):
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise ConfigError(f"controller: expected KEY=VALUE after {name + ':'!r}, got "
                              f"{item!r} (e.g. stddob:K=2,D=10)")
        if key.strip() in params:
            raise ConfigError(f"controller: {key.strip()} given twice in {inp.short(text)}")
        parsed = inp.json_value(value, f"controller: {key.strip()}")
        params[key.strip()] = parsed.strip() if isinstance(parsed, str) else parsed
    return name, params


def _fmt(x: Any) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, float):
        return f"{x:g}"
    if isinstance(x, (list, tuple)):
        return json.dumps(list(x), separators=(",", ":"))
    return str(x)


def controller_label(name: str, params: Mapping[str, Any] | None = None, *,
                     omit_defaults: bool = False) -> str:
    """The inverse of :func:`parse_controller`: ``("stddob", {"K": 2.0})`` ->
    ``"stddob:K=2"`` (numbers in ``%g`` form, keys in the registry's order).

    Args:
        omit_defaults: leave out parameters at the registry's default (a sweep row's
            ``stddob`` with every default is ``"stddob"``).
    """
    from tddob.controllers import CONTROLLERS

    items = dict(params or {})
    info = CONTROLLERS.get(name)
    defaults = dict(info.params) if info is not None else {}
    if omit_defaults:
        items = {k: v for k, v in items.items() if k not in defaults or defaults[k] != v}
    order = list(defaults)  # the registry's order (K before D), then any other key
    items = dict(sorted(items.items(), key=lambda kv: (order.index(kv[0]) if kv[0] in order
                                                       else len(order), kv[0])))
    if not items:
        return name
    return name + ":" + ",".join(f"{k}={_fmt(v)}" for k, v in items.items())
