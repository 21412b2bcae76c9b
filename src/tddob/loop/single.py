"""``simulate``: one arm, the strategy chosen by ``loop=`` (see :mod:`tddob.loop`)."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.errors import ConfigError
from tddob.loop.config import (
    CHECK_REFERENCE,
    LOOPS,
    acceleration_mode,
    auto_step,
    check_controller_T,
    check_protocol,
    configure,
    ideal_gain,
    seed_of,
)
from tddob.loop.contract import Arm, clock, finish, one_blas_thread
from tddob.loop.fused import law_of, run_fused
from tddob.loop.kernel import run_kernel, unsupported
from tddob.loop.reference import run_reference
from tddob.plant import Plant
from tddob.references import Reference, new_sample
from tddob.result import Result

__all__ = ["simulate"]


def simulate(plant: Plant, controller: Any, reference: Reference, *, T: float | None = None,
             duration: float, q0: Any = None, v0: Any = None, substeps: int | str = "auto",
             integrator: str = "euler", log_every: int = 1, seed: int | None = None,
             progress: bool = False, q_bound: float = 1e3, v_bound: float = 1e4,
             check_reference: str = "error", loop: str = "auto") -> Result:
    """Run ``controller`` against ``plant`` following ``reference`` (rules:
    :mod:`tddob.loop.contract`).

    Args:
        plant: the arm and its friction, limits, disturbances, sensors.
        controller: follows :mod:`tddob.controllers.base` (never receives the Robot).
        reference: a :class:`~tddob.references.Reference` with the plant's nv.
        T: sampling time [s], > 0; None (default) takes the controller's ``spec.T``
            (a T that differs from it is refused).
        duration: simulated time [s]; N = floor(duration / T) periods (>= 1).
        q0, v0: (nv,) initial joint coordinates [rad] and velocities [rad/s]; default
            the reference at t = 0.
        substeps: plant steps per sampling period (h = T / substeps), or ``"auto"`` (the
            default): the fewest at which the integrated closed loop's modes are within
            1 % of the exact zero-order-hold loop's (:mod:`tddob.loop.step`); what was
            chosen and why is ``metadata["step"]``.
        integrator: ``"euler"`` (semi-implicit) or ``"rk4"``.
        log_every: log every n-th sampling instant. Memory is the log: about
            13 nv x 8 bytes per logged row (N / log_every + 1 rows); a larger log_every
            keeps less (the loop still runs every instant; metrics see fewer samples).
        seed: seeds the one Generator the sensors draw from; None draws fresh entropy
            (the seed actually used is stored in the metadata, so any run can be repeated).
        progress: show a tqdm bar.
        q_bound, v_bound: divergence bounds on |theta| [rad] and |v| [rad/s].
        check_reference: ``"error"`` (the default, the one policy of every surface: the
            CLI, sweeps, :class:`~tddob.scenario.Scenario`), ``"warn"`` or ``"ignore"``: what
            a reference outside the joint limits does (see :meth:`Reference.check`).
        loop: ``"auto"`` (the compiled kernel when the controller has a one-arm
            LinearLaw and the kernel can run it, else fused when it has a law, else
            reference), ``"reference"`` (the protocol loop), ``"fused"`` (the Python loop
            of a law; refused for a controller without one) or ``"kernel"`` (refused with
            the reason where it cannot run). Recorded in ``metadata["loop"]``; why
            ``"auto"`` did not take the kernel in ``metadata["loop_reason"]``.

    Returns:
        A :class:`~tddob.result.Result` (``success=False`` with a message on divergence).

    Raises:
        ConfigError / ShapeError: invalid arguments; SimulationError: the controller
        does not follow the protocol.
    """
    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:  # the caller's filters hold
            result = _simulate(plant, controller, reference, T=T, duration=duration, q0=q0,
                               v0=v0, substeps=substeps, integrator=integrator,
                               log_every=log_every, seed=seed, progress=progress,
                               q_bound=q_bound, v_bound=v_bound,
                               check_reference=check_reference, loop=loop)
    finally:
        for w in caught:  # shown as before, after the run (or its refusal)
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if caught:  # the warnings that belong to this run are part of its Result
        result.metadata["warnings"] = [
            f"{w.category.__name__}: {' '.join(str(w.message).split())}" for w in caught]
    return result


def _simulate(plant: Plant, controller: Any, reference: Reference, *, T: float | None,
              duration: float, q0: Any, v0: Any, substeps: int | str, integrator: str,
              log_every: int, seed: int | None, progress: bool, q_bound: float,
              v_bound: float, check_reference: str, loop: str) -> Result:
    if not isinstance(plant, Plant):
        raise ConfigError(f"plant: expected a tddob Plant, got {type(plant).__name__}")
    robot = plant.robot
    nv = robot.nv
    if not isinstance(reference, Reference):
        raise ConfigError(f"reference: expected a tddob Reference, got {type(reference).__name__}")
    check_protocol(controller, nv, robot.name)
    acc_mode = acceleration_mode([controller])
    loop = val.choice("loop", loop, LOOPS)
    auto = isinstance(substeps, str)
    cfg = configure(T, [controller], duration=duration, nv=nv,
                    substeps=1 if auto else substeps, integrator=integrator,
                    log_every=log_every, q_bound=q_bound, v_bound=v_bound, progress=progress)
    seed = seed_of(seed)
    check_reference = val.choice("check_reference", check_reference, CHECK_REFERENCE)
    check_controller_T(controller, cfg.T)
    law = law_of(controller)
    if loop == "fused" and law is None:
        raise ConfigError(f"loop: 'fused' needs a controller with a one-arm LinearLaw "
                          f"(controller.law), got {type(controller).__name__}; use "
                          "'reference' or 'auto'")
    why = unsupported(plant, law) if loop in ("auto", "kernel") else ""
    if loop == "kernel" and why:
        raise ConfigError(f"loop: 'kernel' cannot run this simulation: {why}; use 'auto'")
    strategy = ("reference" if law is None or loop == "reference" else
                "kernel" if loop in ("auto", "kernel") and not why else "fused")
    reference.check(robot, t_end=cfg.n * cfg.T, on_violation=check_reference)
    ref0 = new_sample(nv)
    reference.sample(0.0, ref0)
    theta0 = ref0.q.copy() if q0 is None else val.finite_array("q0", q0, (nv,))
    v_init = ref0.v.copy() if v0 is None else val.finite_array("v0", v0, (nv,))
    cfg, step = auto_step(substeps, cfg, plant, [controller], reference, [theta0])
    G = ideal_gain(controller, nv) if acc_mode == "ideal" else None
    arm = Arm(plant, cfg, seed)
    # the run's Generator: only the sensors draw from it (none made for exact sensors:
    # default_rng costs 7 us, about 60 us just after a run)
    rng = None if plant.sensors is None else np.random.default_rng(seed)
    with one_blas_thread():
        wall = clock()
        if strategy == "kernel":
            logbook, out = run_kernel(arm, plant, controller, law, reference, cfg, theta0,
                                      v_init, G, rng, robot.name)
        elif strategy == "fused":
            assert law is not None
            logbook, out = run_fused(arm, plant, controller, law, reference, cfg, theta0,
                                     v_init, G, rng, robot.name)
        else:
            logbook, out = run_reference(arm, plant, controller, reference, cfg, theta0,
                                         v_init, acc_mode, G, rng, robot.name)
        wall = clock() - wall
        run = {**cfg.metadata(), "step": step, "seed": seed, "q0": theta0.tolist(),
               "v0": v_init.tolist()}
        instants = cfg.n + 1 if out["diverged_at"] is None else out["steps_done"]
        if why and loop == "auto":
            run["loop_reason"] = f"kernel skipped: {why}"
        return finish(logbook.arrays(logbook.rows), logbook.rows, robot, plant, controller,
                      reference, acc_mode, out["diverged_at"], out["message"], wall,
                      out["steps_done"], out["saturated"], run, path=strategy,
                      interface=arm.report(instants, plant))
