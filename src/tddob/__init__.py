"""tddob: time-delayed disturbance observers for joint-space position control of robot arms.

The plant gets the true dynamics of any fixed-base URDF from Pinocchio; the controllers
(PD, TD DOB, STD DOB, Ohnishi DOB, and two labelled oracles) get only measurements, gains,
the sampling time T and one constant M̂ (``tddob.inertia``). ``simulate`` closes the
sampled-data loop; ``tddob.analysis`` predicts its stability; ``tddob.paper`` is the
paper's reproduction (the toolkit never imports it). ``import tddob`` itself loads
nothing: each public name and submodule loads on first access (Pinocchio with ``Robot``),
and heavy optional packages (matplotlib, meshcat, pandas, dask) only where they are used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

__version__ = "0.1.0"

#: the public names and the module each comes from: loaded on first access (module
#: ``__getattr__``, PEP 562, as SPEC 1 does for scientific packages), so ``import tddob``
#: loads neither Pinocchio nor numpy; ``benchmarks/import_time.py`` measures it
_EXPORTS: dict[str, str] = {
    "TddobError": "tddob.errors", "Robot": "tddob.model.robot",
    "Payload": "tddob.model.robot", "inertia": "tddob.model", "metrics": "tddob",
    "CONTROLLERS": "tddob.controllers", "build": "tddob.controllers",
    "Plant": "tddob.plant", "Interface": "tddob.plant", "Friction": "tddob.plant",
    "Stribeck": "tddob.plant", "Sensors": "tddob.plant", "StepDisturbance": "tddob.plant",
    "SinusoidDisturbance": "tddob.plant", "Step": "tddob.references",
    "Quintic": "tddob.references", "Trapezoidal": "tddob.references",
    "Sinusoid": "tddob.references", "WaypointSpline": "tddob.references",
    "Result": "tddob.result", "simulate": "tddob.loop", "simulate_batch": "tddob.loop",
    "check_convergence": "tddob.loop", "Scenario": "tddob.scenario",
    "load_robot": "tddob.model.load",
}

if TYPE_CHECKING:  # the same names, eagerly, for type checkers
    from tddob import metrics
    from tddob.controllers import CONTROLLERS, build
    from tddob.errors import TddobError
    from tddob.loop import check_convergence, simulate, simulate_batch
    from tddob.model import inertia
    from tddob.model.load import load_robot
    from tddob.model.robot import Payload, Robot
    from tddob.plant import (
        Friction,
        Interface,
        Plant,
        Sensors,
        SinusoidDisturbance,
        StepDisturbance,
        Stribeck,
    )
    from tddob.references import Quintic, Sinusoid, Step, Trapezoidal, WaypointSpline
    from tddob.result import Result
    from tddob.scenario import Scenario

__all__ = [
    "__version__", "TddobError", "Robot", "Payload", "inertia", "metrics",
    "CONTROLLERS", "build", "Plant", "Interface", "Friction", "Stribeck", "Sensors",
    "StepDisturbance", "SinusoidDisturbance", "Step", "Quintic", "Trapezoidal", "Sinusoid",
    "WaypointSpline", "Result", "simulate", "simulate_batch", "check_convergence", "Scenario",
    "load_robot",
]

#: the documented submodules that ``import tddob`` does not load: ``tddob.gains`` etc.
#: import them on first access (module ``__getattr__``, PEP 562), so the package stays light
SUBMODULES: tuple[str, ...] = (
    "analysis", "benchmark", "compare", "controllers", "errors", "gains", "io", "judgment",
    "loop", "metrics", "model", "paper", "plant", "plotting", "references", "result",
    "scenario", "sweep", "viz",
)


def __getattr__(name: str) -> object:
    import importlib

    if name in SUBMODULES:
        return importlib.import_module(f"tddob.{name}")
    if name in _EXPORTS:
        home = _EXPORTS[name]
        value = (importlib.import_module(f"tddob.{name}") if home == "tddob"
                 else getattr(importlib.import_module(home), name))
        globals()[name] = value  # once: later lookups do not come here
        return value
    raise AttributeError(f"module 'tddob' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(SUBMODULES))

