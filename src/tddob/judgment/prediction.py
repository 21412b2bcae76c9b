"""The analysis' side of a verdict: the run's loop, linearised, exact and as integrated.

:func:`linear_loop` builds the (LoopSpec, LinearPlant) pair of a run from its metadata
(the controller's spec dict, ``Plant.describe()``) at a configuration q: gravity
linearised (compensated when the drive adds it), viscous friction from the plant's
friction. :func:`predict` gives its eigen summary (``Linearization.summary()``), the
margins' fragility flags (:mod:`tddob.judgment.fragility`) and, when the run's plant step
is given, the same loop with the plant stepped by the run's integrator
(:func:`tddob.analysis.integrators.integrator_loop`): ``predicted["integrated"]``, whose
``integrator_only`` says that the exact loop is stable and the integrated one is not (the
instability is the integrator's, not the controller's).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from tddob.model.robot import Robot

__all__ = ["linear_loop", "predict", "left_out", "remembered"]


def linear_loop(robot: Robot, controller: dict[str, Any], plant: dict[str, Any], q: Any,
                controller_object: Any = None) -> tuple[Any, Any]:
    """(spec, LinearPlant) of a run at q, or raise (TddobError, ValueError, TypeError,
    LinAlgError) with why the analysis does not apply (a ConfigError when the controller
    has no linear analysis)."""
    from tddob.analysis.loops import LOOP_CONTROLLERS, LinearPlant, LoopSpec
    from tddob.controllers.linear import LinearLaw
    from tddob.errors import ConfigError

    name = controller.get("name")
    law = getattr(controller_object, "law", None)
    by_law = (name not in LOOP_CONTROLLERS and isinstance(law, LinearLaw)
              and law.batch is None)
    if name not in LOOP_CONTROLLERS and not by_law:
        raise ConfigError(f"no linear analysis for controller {name!r}")
    friction = plant.get("friction") or {}
    viscous = friction.get("Fv", 0.0) or 0.0
    spec: Any
    if by_law:
        spec = controller_object
    else:
        known = {f.name for f in fields(LoopSpec)} - {"controller", "njoints"}
        kw = {k: controller[k] for k in known if controller.get(k) is not None}
        if "accel" not in kw and controller.get("acceleration") in ("sensor", "ideal"):
            kw["accel"] = controller["acceleration"]
        spec = LoopSpec(str(name), kw.pop("Mhat", None), njoints=robot.nv, **kw)
    iface = plant.get("interface") or {}
    gravity = "compensated" if iface.get("drive_gravity") else "linearised"
    return spec, LinearPlant.from_robot(robot, q, viscous=viscous, gravity=gravity)


def left_out(plant: dict[str, Any]) -> list[str]:
    """What the linear analysis of a run leaves out."""
    friction = plant.get("friction") or {}
    iface = plant.get("interface") or {}
    return [what for what, on in (
        ("Coulomb friction", bool(np.any(friction.get("Fc") or 0.0))),
        ("torque limits", plant.get("tau_limit") is not None),
        ("sensor noise", plant.get("sensors") is not None),
        ("the torque-rate limit (saturation)", iface.get("tau_rate_limit") is not None),
        ("jitter and missed cycles (tddob.analysis.interface_growth)",
         bool(iface.get("jitter") or iface.get("missed_cycles")))) if on]


#: the last answers: (what, model id, spec, plant, q, the law's fingerprint or the
#: controller's id, extra) -> (model, controller, answer)
_PREDICTIONS: dict[Any, Any] = {}
_PREDICTIONS_MAX = 64


def remembered(what: str, robot: Robot, controller: dict[str, Any], plant: dict[str, Any],
               q: Any, controller_object: Any, extra: Any,
               compute: Callable[[], Any]) -> Any:
    """``compute()``, remembered for the same model object, spec, plant, q, law content
    (or controller object, for a controller without a LinearLaw) and ``extra``; each call
    gets its own copy. ``what`` names the answer (a prediction, a noise floor)."""
    law = getattr(controller_object, "law", None)
    fingerprint = getattr(law, "fingerprint", None)
    key = (what, id(robot.model), _content(controller), _content(plant),
           np.asarray(q, dtype=float).tobytes(),
           fingerprint() if callable(fingerprint) else id(controller_object), extra)
    hit = _PREDICTIONS.get(key)
    if hit is not None and hit[0] is robot.model and (callable(fingerprint)
                                                      or hit[1] is controller_object):
        return _copy(hit[2])
    answer = compute()
    if len(_PREDICTIONS) >= _PREDICTIONS_MAX:
        _PREDICTIONS.pop(next(iter(_PREDICTIONS)))
    _PREDICTIONS[key] = (robot.model, controller_object, _copy(answer))
    return answer


def _content(d: dict[str, Any]) -> Any:
    """A key that is equal only for equal content: the pickle of a metadata dict (a tenth of
    its repr's cost: floats are written as bytes, not as text), else its repr."""
    import pickle

    try:
        return pickle.dumps(d, protocol=5)
    except Exception:  # noqa: BLE001 - a value pickle cannot write: the repr says it
        return repr(d)


def _copy(x: Any) -> Any:
    """A deep copy of an answer: its dicts, lists, tuples and arrays anew, numbers and
    strings shared (immutable); anything else by copy.deepcopy (a fifth of its cost on a
    prediction's nested dicts of floats)."""
    tp = type(x)
    if tp is float or tp is str or tp is int or tp is bool or x is None:
        return x
    if tp is dict:
        return {k: _copy(v) for k, v in x.items()}
    if tp is list:
        return [_copy(v) for v in x]
    if tp is tuple:
        return tuple(_copy(v) for v in x)
    if tp is np.ndarray:
        return x.copy()
    import copy

    return copy.deepcopy(x)


def predict(robot: Robot, controller: dict[str, Any], plant: dict[str, Any],
            q: Any, controller_object: Any = None, *, integrator: str | None = None,
            substeps: int | None = None) -> tuple[dict[str, Any] | None, str]:
    """:func:`_predict`, remembered (:func:`remembered`: the linearisation is about 1.5 ms
    of a run's fixed cost; sweeps, repeats and the batch's arms ask the same question
    again); each call gets its own copy."""
    return remembered("prediction", robot, controller, plant, q, controller_object,
                      (integrator, substeps),
                      lambda: _predict(robot, controller, plant, q, controller_object,
                                       integrator=integrator, substeps=substeps))


def _predict(robot: Robot, controller: dict[str, Any], plant: dict[str, Any],
             q: Any, controller_object: Any = None, *, integrator: str | None = None,
             substeps: int | None = None) -> tuple[dict[str, Any] | None, str]:
    """The analysis' prediction for a run (controller and plant as in a Result's metadata).

    A controller outside the built-in analysis (a law added with
    :func:`tddob.controllers.register`) is linearised from its own LinearLaw when
    ``controller_object`` (the controller that ran) carries one.

    Returns:
        (prediction or None, note). The prediction is ``Linearization.summary()`` of the
        controller with ``robot`` linearised at ``q`` (gravity linearised, viscous friction
        from the plant's friction), the fragility flags, and with ``integrator`` and
        ``substeps`` the loop as integrated (``"integrated"``); None with the reason
        when the analysis does not apply.
    """
    from tddob.analysis.loops import linearize
    from tddob.errors import TddobError

    try:
        spec, lplant = linear_loop(robot, controller, plant, q, controller_object)
        lin = linearize(spec, lplant)
    except (TddobError, ValueError, TypeError, np.linalg.LinAlgError) as e:
        text = " ".join(str(e).split())[:120]
        if text.startswith("no linear analysis"):
            return None, text
        return None, f"no prediction: {type(e).__name__}: {text}"
    out = left_out(plant)
    note = "linearised at the final reference" + (f"; leaves out {', '.join(out)}"
                                                  if out else "")
    from tddob.judgment.fragility import assess  # the margins' flags (fragility.py)

    pred = {**lin.summary(), **assess(spec, lplant, stable=lin.stable,
                                      joint_names=list(robot.joint_names))}
    if integrator is not None and substeps:
        from tddob.analysis.integrators import integrator_loop

        try:
            il = integrator_loop(lin.spec, lplant, integrator, int(substeps))
            pred["integrated"] = {"integrator": integrator, "substeps": int(substeps),
                                  "h": il["h"], "rho": il["integrated"]["rho"],
                                  "growth": il["integrated"]["growth"],
                                  "stable": il["integrated"]["stable"],
                                  "integrator_only": il["integrator_only"],
                                  "mode_error": il["mode_error"]}
        except (TddobError, ValueError, np.linalg.LinAlgError):
            pass
    return pred, note
