"""The words of a claim's verdict and the rounding of the numbers behind it (claims.json).

Shared by the report and the studies (noise, Section VI, large amplitude), below all of them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["REPRODUCED", "NOT_REPRODUCED", "IDEAL_ONLY", "WINDOW_ONLY", "UNCONVERGED",
           "VERDICTS", "verdict_of", "rounded"]

REPRODUCED = "reproduced"
NOT_REPRODUCED = "not reproduced"
IDEAL_ONLY = "reproduced only under the idealisation"
WINDOW_ONLY = "reproduced only within the paper's time window"
#: a verdict that changes when the plant step is halved belongs to the integrator
UNCONVERGED = "undetermined: the verdict changes at half the plant step"
VERDICTS = (REPRODUCED, NOT_REPRODUCED, IDEAL_ONLY, WINDOW_ONLY, UNCONVERGED)


def verdict_of(window_ok: bool, long_ok: bool, *, ideal_ok: bool | None = None) -> str:
    """The verdict from "holds over 5 s", "holds over 20 s" and (TD DOB) the ideal reading."""
    if window_ok and long_ok:
        return REPRODUCED
    if window_ok:
        return WINDOW_ONLY
    if ideal_ok:
        return IDEAL_ONLY
    return NOT_REPRODUCED


def rounded(x: Any) -> Any:
    """Numbers to 6 significant digits (non-finite -> None), through arrays, lists, dicts."""
    if isinstance(x, np.ndarray):
        return [rounded(v) for v in x.tolist()]
    if isinstance(x, (list, tuple)):
        return [rounded(v) for v in x]
    if isinstance(x, dict):
        return {k: rounded(v) for k, v in x.items()}
    if isinstance(x, np.floating):
        x = float(x)
    if isinstance(x, float):
        return float(f"{x:.6g}") if math.isfinite(x) else None
    return x
