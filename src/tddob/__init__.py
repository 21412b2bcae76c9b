"""tddob: time-delayed disturbance observers for joint-space position control of robot arms.

The plant gets the true dynamics of any fixed-base URDF from Pinocchio; the controllers
(PD, TD DOB, STD DOB, Ohnishi DOB, and two labelled oracles) get only measurements, gains,
the sampling time T and one constant M̂ (``tddob.inertia``). ``simulate`` closes the
sampled-data loop; ``tddob.analysis`` predicts its stability; ``tddob.paper`` is the
paper's reproduction (the toolkit never imports it). Heavy optional packages (matplotlib,
meshcat, pandas, dask) load lazily.
"""

from __future__ import annotations

__version__ = "0.1.0"

from tddob import metrics  # noqa: E402
from tddob.controllers import CONTROLLERS, build  # noqa: E402
from tddob.errors import TddobError  # noqa: E402
from tddob.loop import check_convergence, simulate, simulate_batch  # noqa: E402
from tddob.model import inertia  # noqa: E402
from tddob.model.load import load_robot  # noqa: E402
from tddob.model.robot import Payload, Robot  # noqa: E402
from tddob.plant import (  # noqa: E402
    Friction,
    Interface,
    Plant,
    Sensors,
    SinusoidDisturbance,
    StepDisturbance,
    Stribeck,
)
from tddob.references import Quintic, Sinusoid, Step, Trapezoidal, WaypointSpline  # noqa: E402
from tddob.result import Result  # noqa: E402
from tddob.scenario import Scenario  # noqa: E402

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
    if name in SUBMODULES:
        import importlib

        return importlib.import_module(f"tddob.{name}")
    raise AttributeError(f"module 'tddob' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(SUBMODULES))

