"""The plant's default step: chosen for accuracy, from the closed loop's modes.

``simulate(..., substeps="auto")`` (the default everywhere: :func:`tddob.simulate`,
:func:`tddob.simulate_batch`, :class:`~tddob.scenario.Scenario`, the CLI) takes the
fewest plant sub-steps per period (1, 2, 4, ... 128) at which the loop *as integrated*
(semi-implicit Euler or RK4 with step h = T / substeps, the torque held) has every mode
within 1 % of the exact zero-order-hold loop's
(:func:`tddob.analysis.integrators.choose_substeps`), with the arm linearised at the start
and at the final reference (gravity linearised; viscous friction, plus the slope Fc /
smooth_velocity of a smoothed Coulomb term). A controller the analysis does not know
gets the plant's own modes instead (``rule = "plant"``); a plant that cannot be
linearised keeps one sub-step (``rule = "fallback"``, said in the note). What was chosen,
and why, is ``Result.metadata["step"]``. An explicit integer is used as given
(``rule = "given"``).
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np

from tddob.errors import ConfigError, TddobError

__all__ = ["resolve_substeps", "auto_substeps", "AUTO"]

AUTO = "auto"


def _viscous(plant: Any) -> np.ndarray:
    nv = plant.robot.nv
    fr = plant.friction
    if fr is None:
        return np.zeros(nv)
    b = np.broadcast_to(np.asarray(fr.Fv, dtype=float), (nv,)).copy()
    if fr.smooth_velocity is not None:  # d/dv Fc tanh(v / vs) at 0
        b += np.broadcast_to(np.asarray(fr.Fc, dtype=float), (nv,)) / fr.smooth_velocity
    return b


def resolve_substeps(substeps: Any, plant: Any, controllers: list[Any], T: float,
                     integrator: str, qs: list[np.ndarray], *,
                     max_substeps: int | None = None) -> tuple[int, dict[str, Any]]:
    """(substeps, the ``metadata["step"]`` dict) for ``substeps`` = ``"auto"`` or an int.

    Args:
        plant: the Plant (one; for a batch, the first: the arms share the robot).
        controllers: the controllers whose loops must be accurate (one, or a batch's).
        qs: the joint coordinates to linearise at (the start, the final reference).
        max_substeps: the most the run's step budget allows.

    The answer is remembered for the same model object, plant, controller specs (and laws),
    T, integrator and configurations; each call gets its own copy of the dict.
    """
    if not (isinstance(substeps, str) and substeps == AUTO):
        if isinstance(substeps, str):
            raise ConfigError(f"substeps: expected an integer >= 1 or 'auto', got {substeps!r}")
        return substeps, {}  # validated (and described) by configure
    key = _cache_key(plant, controllers, T, integrator, qs, max_substeps)
    hit = _CHOICES.get(key[0])
    if hit is not None and len(hit[0]) == len(key[1]) and all(
            a is b for a, b in zip(hit[0], key[1], strict=True)):
        return hit[1], copy.deepcopy(hit[2])
    n, step = _resolve(plant, controllers, T, integrator, qs, max_substeps=max_substeps)
    if len(_CHOICES) >= 64:
        _CHOICES.pop(next(iter(_CHOICES)))
    _CHOICES[key[0]] = (key[1], n, copy.deepcopy(step))
    return n, step


#: the last choices: key -> (the objects the key's ids name, substeps, the step dict)
_CHOICES: dict[Any, Any] = {}


def _cache_key(plant: Any, controllers: list[Any], T: float, integrator: str,
               qs: list[np.ndarray], max_substeps: int | None) -> tuple[Any, tuple[Any, ...]]:
    """The question resolve_substeps answers, as a hashable key (the model's id, the plant,
    each controller's spec and its law's fingerprint: a step analysis costs ~15 ms of a
    run's fixed cost, and sweeps, repeats and a batch's arms ask it again), and the objects
    whose ids it holds (kept alive beside it, so an id is never reused)."""
    held: list[Any] = [plant.robot.model]
    specs = []
    for c in controllers:
        spec: Any = getattr(c, "spec", None)
        d = spec.to_dict() if hasattr(spec, "to_dict") else None
        fingerprint = getattr(getattr(c, "law", None), "fingerprint", None)
        if callable(fingerprint):  # the law's content: new controllers of one law hit
            specs.append((repr(d), fingerprint(), 0))
        else:  # no law: the controller object itself (kept alive beside the key)
            held.append(c)
            specs.append((repr(d), "", id(c)))
    key = (id(plant.robot.model), repr(plant.describe()), tuple(specs), float(T), integrator,
           b"".join(np.asarray(q, dtype=float).tobytes() for q in qs), max_substeps)
    return key, tuple(held)


def _resolve(plant: Any, controllers: list[Any], T: float, integrator: str,
             qs: list[np.ndarray], *, max_substeps: int | None) -> tuple[int, dict[str, Any]]:
    from tddob.analysis.integrators import StepChoice, choose_substeps, plant_substeps
    from tddob.analysis.loops import LinearPlant
    from tddob.analysis.spec import spec_from

    robot = plant.robot
    try:
        b = _viscous(plant)
        plants = [LinearPlant.from_robot(robot, q, viscous=b, gravity="linearised")
                  for q in qs]
    except (TddobError, ValueError, np.linalg.LinAlgError) as e:
        c = StepChoice(1, T, integrator, "fallback", math.nan, False,
                       note=f"h = T: the plant has no linearisation ({type(e).__name__}: "
                            f"{' '.join(str(e).split())[:100]}); the step is not checked")
        return 1, c.to_dict()
    specs: list[Any] = []
    for ctrl in controllers:
        try:
            spec = spec_from(ctrl)
            if spec.nv != robot.nv or not math.isclose(spec.T, T, rel_tol=1e-9):
                raise ConfigError("not this arm's loop")
            specs.append(spec)
        except (TddobError, ValueError, TypeError):
            specs = []
            break
    try:
        if specs:
            choice = choose_substeps([(s, p) for s in _distinct(specs) for p in plants], T,
                                     integrator, max_substeps=max_substeps)
        else:
            choice = max((plant_substeps(p, T, integrator, max_substeps=max_substeps)
                          for p in plants), key=lambda c: c.substeps)
    except (TddobError, ValueError, np.linalg.LinAlgError) as e:
        choice = StepChoice(1, T, integrator, "fallback", math.nan, False,
                            note=f"h = T: the step analysis failed ({type(e).__name__}: "
                                 f"{' '.join(str(e).split())[:100]})")
    return choice.substeps, choice.to_dict()


def _distinct(specs: list[Any]) -> list[Any]:
    """One of each distinct spec (a batch of identical laws is analysed once)."""
    seen: dict[str, Any] = {}
    for s in specs:
        seen.setdefault(repr(s.to_dict()), s)
    return list(seen.values())


def auto_substeps(plant: Any, controller: Any, reference: Any, *, T: float, duration: float,
                  integrator: str = "euler", q0: Any = None) -> int:
    """What ``simulate(plant, controller, reference, T=T, duration=duration,
    substeps="auto", q0=q0)`` takes (a sweep groups its cases by it: a batch shares one
    step, so only cases of one step are batched together)."""
    from tddob import _validate as val
    from tddob.references import new_sample

    n = max(1, int(math.floor(float(duration) / float(T) + 1e-9)))
    start, end = new_sample(plant.robot.nv), new_sample(plant.robot.nv)
    reference.sample(0.0, start)
    reference.sample(n * float(T), end)
    q = start.q.copy() if q0 is None else np.asarray(q0, dtype=float)
    return resolve_substeps(AUTO, plant, [controller], float(T), integrator,
                            [q, end.q.copy()],
                            max_substeps=max(1, int(val.MAX_STEPS // n)))[0]
