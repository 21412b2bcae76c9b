"""Discrete-time stability analysis of the sampled closed loops (see docs/analysis.md).

``linearize(spec, plant)`` gives the exact discrete closed loop of a controller with a
linear(ised) plant and its eigen summary; ``stability_map`` sweeps two parameters;
``paper_loops`` states the paper's loops; ``closed_forms`` holds the derived conditions;
``simulate_linear`` + ``measure_growth`` check the predictions independently.
"""

from __future__ import annotations

from tddob.analysis import closed_forms
from tddob.analysis.adapt import loop_spec, spec_from
from tddob.analysis.linear_sim import LawController, LinearRun, measure_growth, simulate_linear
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
from tddob.analysis.paper import PAPER_GOAL, PAPER_Q0, paper_loops, paper_specs

__all__ = [
    "ACCEL_SOURCES", "LOOP_CONTROLLERS", "MAP_PARAMETERS", "PAPER_GOAL", "PAPER_Q0",
    "LinearPlant", "Linearization", "LoopSpec", "StabilityMap", "LinearRun", "LawController",
    "closed_loop", "discretize", "eigen_summary", "gravity_stiffness", "linearize",
    "linearize_scalar", "stability_map", "paper_loops", "paper_specs", "spec_from",
    "loop_spec", "simulate_linear", "measure_growth", "closed_forms",
]
