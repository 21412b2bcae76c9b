"""Shared fixtures: the paper's two-link arm, and a tiny PD that follows the controller protocol.

The PD lives here (not in tddob.controllers) so that the simulator's tests do not depend
on the controllers package.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from tddob.controllers.base import Measurement, ReferenceSample
from tddob.model.robot import Robot


@pytest.fixture(scope="session")
def two_link() -> Robot:
    """The paper's two-link arm (robots/two_link.urdf), loaded once per session."""
    return Robot.from_name("two_link")


class SimplePD:
    """tau = Mhat (Kd (v_d - v) + Kp (q_d - q)): the base.py protocol, nothing else."""

    acceleration = None
    ideal_gain = None
    disturbance_estimate = None

    def __init__(self, nv: int, Mhat: Any = None, Kp: Any = 80.0, Kd: Any = 40.0) -> None:
        self.nv = nv
        self.Mhat = np.eye(nv) if Mhat is None else np.asarray(Mhat, dtype=float)
        self.Kp = np.broadcast_to(np.asarray(Kp, dtype=float), (nv,)).copy()
        self.Kd = np.broadcast_to(np.asarray(Kd, dtype=float), (nv,)).copy()
        self.committed: list[np.ndarray] = []
        self.record = False

    def reset(self, q0: np.ndarray, v0: np.ndarray) -> None:
        self.committed.clear()

    def step(self, measurement: Measurement, reference: ReferenceSample) -> np.ndarray:
        u = self.Kd * (reference.v - measurement.v) + self.Kp * (reference.q - measurement.q)
        return self.Mhat @ u

    def commit(self, tau_applied: np.ndarray) -> None:
        if self.record:
            self.committed.append(tau_applied.copy())


@pytest.fixture()
def make_pd() -> Callable[..., SimplePD]:
    """``make_pd(nv, Mhat=None, Kp=80, Kd=40)`` -> a SimplePD."""
    return SimplePD
