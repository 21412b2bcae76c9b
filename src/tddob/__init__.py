"""tddob: time-delayed disturbance observers for joint-space position control of robot arms."""

from __future__ import annotations

__version__ = "0.1.0"

from tddob import inertia  # noqa: E402
from tddob.errors import TddobError  # noqa: E402
from tddob.robot import Payload, Robot  # noqa: E402

__all__ = ["__version__", "TddobError", "Robot", "Payload", "inertia"]
