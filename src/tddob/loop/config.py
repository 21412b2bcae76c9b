"""The loop's settings, validated once, and the checks every strategy shares.

:class:`LoopConfig` holds what a run is (T, N, sub-steps, integrator, logging, bounds,
seed); :func:`configure` builds it from the keyword arguments of :func:`tddob.simulate`
(T may come from the controller's spec: "T given once"). The controller protocol checks
(:func:`check_protocol`, :func:`check_torque`, :func:`ideal_gain`) serve every strategy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.errors import ConfigError, ShapeError, SimulationError

__all__ = ["LoopConfig", "configure", "INTEGRATORS", "CHECK_REFERENCE", "LOOPS",
           "check_controller_T", "controller_T", "check_protocol", "check_torque",
           "ideal_gain", "acceleration_mode", "auto_step"]

INTEGRATORS = ("euler", "rk4")
CHECK_REFERENCE = ("warn", "error", "ignore")
#: the single-arm strategies (the batched one is :func:`tddob.simulate_batch`)
LOOPS = ("auto", "reference", "fused", "kernel")


@dataclass(frozen=True)
class LoopConfig:
    """One run's loop settings (see :func:`tddob.simulate` for their meaning).

    Attributes:
        T [s], duration [s], n (periods: instants 0..n), substeps, integrator,
        log_every, q_bound [rad], v_bound [rad/s], progress.
    """

    T: float
    duration: float
    n: int
    substeps: int
    integrator: str
    log_every: int
    q_bound: float
    v_bound: float
    progress: bool = False

    @property
    def h(self) -> float:
        """The plant's step T / substeps [s]."""
        return self.T / self.substeps

    @property
    def n_rows(self) -> int:
        """Logged rows of a run that does not diverge."""
        return self.n // self.log_every + 1

    def metadata(self) -> dict[str, Any]:
        """The settings as metadata (``n`` as ``n_steps``; progress left out). Every field
        is a scalar: read as it is (asdict's deep copy cost more than the rest)."""
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "progress"}
        d["n_steps"] = d.pop("n")
        return d


def controller_T(controller: Any) -> float | None:
    """The numeric ``spec.T`` of a controller, or None."""
    Tc = getattr(getattr(controller, "spec", None), "T", None)
    if isinstance(Tc, bool) or not isinstance(Tc, (int, float, np.floating, np.integer)):
        return None
    return float(Tc)


def check_controller_T(controller: Any, T: float, name: str = "controller") -> None:
    """Refuse a controller whose ``spec.T`` differs from the loop's sampling time ``T``.

    A law built for another T (gains discretised for it, filter coefficients, the
    delay of tau(t - T)) would run silently at the wrong rate. Controllers without a
    numeric ``spec.T`` are not checked.

    Raises:
        ConfigError: ``spec.T`` and ``T`` differ by more than 1e-9 relative.
    """
    Tc = controller_T(controller)
    if Tc is not None and not math.isclose(Tc, T, rel_tol=1e-9, abs_tol=0.0):
        raise ConfigError(f"T: expected the sampling time the controller was built for, "
                          f"{name}.spec.T = {Tc:g} s, got T = {T:g} s")


def configure(T: Any, controllers: list[Any], *, duration: Any, nv: int, batch: int = 1,
              substeps: Any = 1, integrator: str = "euler", log_every: Any = 1,
              q_bound: Any = 1e3, v_bound: Any = 1e4, progress: bool = False) -> LoopConfig:
    """Validate the loop's arguments (and bound the run before anything is allocated).
    ``T=None`` takes the controllers' ``spec.T``."""
    if T is None:
        Ts = {controller_T(c) for c in controllers}
        if None in Ts or len(Ts) != 1:
            raise ConfigError("T: expected the sampling time [s] (the controller has no "
                              "spec.T to take it from), got None")
        T = Ts.pop()
    T = val.positive_scalar("T", T)
    duration = val.positive_scalar("duration", duration)
    substeps = val.positive_int("substeps", substeps)
    integrator = val.choice("integrator", integrator, INTEGRATORS)
    log_every = val.positive_int("log_every", log_every)
    q_bound = val.positive_scalar("q_bound", q_bound)
    v_bound = val.positive_scalar("v_bound", v_bound)
    val.step_count(T, duration, nv=nv, log_every=log_every, batch=batch, substeps=substeps)
    n = int(math.floor(duration / T + 1e-9))
    if n < 1:
        raise ConfigError(f"duration: expected >= T = {T:g} s, got {duration:g} s")
    return LoopConfig(T=T, duration=duration, n=n, substeps=substeps, integrator=integrator,
                      log_every=log_every, q_bound=q_bound, v_bound=v_bound,
                      progress=bool(progress))


def auto_step(substeps: Any, cfg: LoopConfig, plant: Any, controllers: list[Any],
              reference: Any, starts: list[np.ndarray]) -> tuple[LoopConfig, dict[str, Any]]:
    """The config with its sub-steps resolved (``"auto"``: :mod:`tddob.loop.step`, from
    the loops at the ``starts`` and at the reference's final sample) and the
    ``metadata["step"]`` dict saying what was chosen and why."""
    from dataclasses import replace

    from tddob.loop.step import resolve_substeps

    if not isinstance(substeps, str):
        return cfg, {"substeps": cfg.substeps, "h": cfg.h, "integrator": cfg.integrator,
                     "rule": "given", "note": f"h = T/{cfg.substeps} = {cfg.h:.3g} s, as given"}
    from tddob.references import new_sample

    end = new_sample(plant.robot.nv)
    reference.sample(cfg.n * cfg.T, end)
    budget = max(1, int(val.MAX_STEPS // max(cfg.n, 1)))
    s, step = resolve_substeps(substeps, plant, controllers, cfg.T, cfg.integrator,
                               [*starts[:1], end.q.copy()], max_substeps=budget)
    return replace(cfg, substeps=int(s)), step


def check_protocol(controller: Any, nv: int, robot_name: str) -> None:
    """The controller has step / commit / reset and the robot's nv."""
    for attr in ("step", "commit", "reset"):
        if not callable(getattr(controller, attr, None)):
            raise SimulationError(f"controller: {type(controller).__name__} has no {attr}() "
                                  "(see tddob.controllers.base.Controller)")
    if getattr(controller, "nv", None) != nv:
        raise ShapeError(f"controller: expected nv = {nv} for {robot_name}, "
                         f"got nv = {getattr(controller, 'nv', None)}")


def acceleration_mode(controllers: list[Any]) -> Any:
    """The one acceleration input (None, "sensor", "ideal") the controllers share."""
    modes = {getattr(c, "acceleration", None) for c in controllers}
    if len(modes) != 1 or not modes <= {None, "sensor", "ideal"}:
        got = sorted(map(repr, modes))
        raise SimulationError(f"controller.acceleration: expected None, 'sensor' or 'ideal'"
                              f"{' shared by the batch' if len(controllers) > 1 else ''}, "
                              f"got {', '.join(got)}")
    return modes.pop()


def check_torque(tau: Any, shape: tuple[int, ...], controller: Any) -> None:
    """The first torque a controller returns must be finite, of the expected shape
    ((nv,), or (B, nv) for a batched controller)."""
    arr = np.asarray(tau)
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise SimulationError(f"controller: {type(controller).__name__}.step returned shape "
                              f"{arr.shape} (finite: {bool(np.all(np.isfinite(arr)))}); "
                              f"expected a finite {shape} torque")


def ideal_gain(controller: Any, nv: int, *, batched: bool = False) -> np.ndarray:
    """The ``ideal_gain`` G of an ``"ideal"`` controller as a finite (nv, nv) matrix (a
    (nv,) diagonal is expanded; ``batched`` also accepts (B, nv, nv))."""
    G = getattr(controller, "ideal_gain", None)
    if G is None:
        raise SimulationError("controller: acceleration == 'ideal' but ideal_gain is None")
    G = np.asarray(G, dtype=float)
    if G.shape == (nv,):
        G = np.diag(G)
    ndims = (2, 3) if batched else (2,)
    if G.shape[-2:] != (nv, nv) or G.ndim not in ndims or not np.all(np.isfinite(G)):
        also = f" or (B, {nv}, {nv})" if batched else ""
        raise SimulationError(f"controller.ideal_gain: expected a finite ({nv}, {nv}){also}, "
                              f"got shape {G.shape}")
    return G


def seed_of(seed: Any) -> int:
    """A run's seed: fresh entropy for None (stored, so the run can be repeated)."""
    if seed is None:
        return int(np.random.SeedSequence().entropy)  # type: ignore[arg-type]
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed: expected an integer >= 0 or None, got {seed!r}")
    return int(seed)
