"""Discrete-time stability analysis of the sampled closed loops (see docs/analysis.md).

``linearize(spec, plant)`` gives the exact discrete closed loop of a controller with a
linear(ised) plant and its eigen summary; ``stability_map`` sweeps two parameters
(the paper's own loops are :mod:`tddob.paper.loops`); ``closed_forms`` holds the derived conditions;
``simulate_linear`` + ``measure_growth`` check the predictions independently;
``frequency`` gives the closed-loop frequency responses and margins from the same matrices
(python-control, imported lazily) and ``continuous`` the paper's eq. (12), (13), (16), (21).
"""

from __future__ import annotations

from tddob.analysis import closed_forms, continuous, frequency
from tddob.analysis.frequency import (
    FrequencyResponse,
    LoopIO,
    delay_growth,
    disturbance_rejection,
    frequency_response,
    loop_io,
    noise_to_torque_gain,
    stability_margins,
)
from tddob.analysis.interface import held_torque_loops, interface_growth, missed_cycle_growth
from tddob.analysis.linear_sim import LinearRun, measure_growth, simulate_linear
from tddob.analysis.loops import (
    ACCEL_SOURCES,
    LOOP_CONTROLLERS,
    Linearization,
    LinearPlant,
    LoopSpec,
    closed_loop,
    discretize,
    eigen_summary,
    gravity_stiffness,
    linearize,
    linearize_scalar,
)
from tddob.analysis.maps import MAP_PARAMETERS, StabilityMap, stability_map
from tddob.analysis.spec import loop_spec, spec_from

__all__ = [
    "held_torque_loops", "interface_growth", "missed_cycle_growth",
    "ACCEL_SOURCES", "LOOP_CONTROLLERS", "MAP_PARAMETERS",
    "LinearPlant", "Linearization", "LoopSpec", "StabilityMap", "LinearRun",
    "closed_loop", "discretize", "eigen_summary", "gravity_stiffness", "linearize",
    "linearize_scalar", "stability_map", "spec_from",
    "loop_spec", "simulate_linear", "measure_growth", "closed_forms", "frequency",
    "continuous", "LoopIO", "FrequencyResponse", "loop_io", "frequency_response",
    "stability_margins", "noise_to_torque_gain", "disturbance_rejection",
    "delay_growth",
]
