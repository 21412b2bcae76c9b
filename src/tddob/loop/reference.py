"""The reference strategy: the readable protocol loop (the oracle of the fast ones).

Any controller that follows :class:`tddob.controllers.base.Controller` runs here: each
sampling instant calls ``step`` then ``commit``, with the rules of
:mod:`tddob.loop.contract` spelled out in order, one arm, (nv,) arrays.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tddob.controllers.base import Measurement, ReferenceSample
from tddob.loop.config import LoopConfig, check_torque
from tddob.loop.contract import Arm, Log, divergence, progress_bar, warn_ideal_saturation
from tddob.references import new_sample

__all__ = ["run_reference"]


def run_reference(arm: Arm, plant: Any, controller: Any, reference: Any, cfg: LoopConfig,
                  theta0: np.ndarray, v_init: np.ndarray, acc_mode: Any, G: Any,
                  rng: np.random.Generator | None, robot_name: str
                  ) -> tuple[Log, dict[str, Any]]:
    """Run the loop; returns the log and the run's outcome (rows, diverged_at, message,
    steps_done, saturated)."""
    nv = arm.nv
    x = np.concatenate((theta0, v_init))  # the state, packed for the one-dot bound test
    theta, v = x[:nv], x[nv:]
    ref = new_sample(nv)
    sensors = plant.start_sensors(cfg.T, rng, acc_mode == "sensor")
    meas = Measurement(0.0, np.zeros(nv), np.zeros(nv),
                       np.zeros(nv) if acc_mode == "sensor" else None)
    f, d, tau_app, tau_prev = (np.zeros(nv) for _ in range(4))
    has_dh = hasattr(controller, "disturbance_estimate")
    logbook = Log(cfg.n_rows, nv, d_hat=has_dh)
    controller.reset(theta0.copy(), v_init.copy())
    if sensors is not None:
        sensors.reset(theta, v, meas.q, meas.v)
    # |x|^2 < min(bounds)^2 implies every bound holds (and is False for NaN)
    bound = min(cfg.q_bound, cfg.v_bound)
    fast2 = bound * bound
    out: dict[str, Any] = {"diverged_at": None, "message": "completed", "saturated": 0,
                           "steps_done": cfg.n}
    bar = progress_bar(cfg, f"simulate {robot_name}")
    bar_every = max(1, cfg.n // 200)
    for k in range(cfg.n + 1):
        t = k * cfg.T
        with np.errstate(over="ignore", invalid="ignore"):
            fine = x @ x < fast2
        if not fine:
            bad = divergence(theta, v, cfg.q_bound, cfg.v_bound)
            if bad:
                out.update(diverged_at=t, steps_done=k,
                           message=f"diverged at t = {t:.6g} s (step {k}): {bad}")
                break
        # ---------------------------------------------------------- 2. measurements
        reference.sample(t, ref)
        meas.t = t
        if sensors is None:
            np.copyto(meas.q, theta)
            np.copyto(meas.v, v)
        elif k > 0:
            sensors.read(theta, v, meas.q, meas.v)
        arm.forces(v, t, f, d)
        g = arm.gravity(theta)  # the drive's own g(q_k) (zeros without)
        if meas.a is not None:  # the accelerometer: a_k^- under tau(t - T)
            a_minus = arm.aba(theta, v, tau_prev + arm.g_prev if arm.grav else tau_prev,
                              f, d)
            if sensors is None:
                np.copyto(meas.a, a_minus)
            else:
                sensors.read_acceleration(a_minus, meas.a)
        # --------------------------------------------------------- 3-4. control
        tau_cmd = controller.step(meas, ref)
        if k == 0:
            check_torque(tau_cmd, (nv,), controller)
        if G is not None:
            tau_cmd = arm.ideal_torque(theta, v, G, tau_cmd, f, d)
        if arm.lim is None:
            np.copyto(tau_app, tau_cmd)
        else:
            np.clip(tau_cmd, -arm.lim, arm.lim, out=tau_app)
            if G is not None and np.any(tau_app != tau_cmd):
                if out["saturated"] == 0:
                    warn_ideal_saturation(t)
                out["saturated"] += 1
        if arm.drive_on:  # the drive: a missed cycle holds, the rate limit clips
            arm.drive(k, tau_app, tau_prev)
        controller.commit(tau_app)
        tau_arm = tau_app + g if arm.grav else tau_app  # what the arm feels
        a = arm.aba(theta, v, tau_arm, f, d)
        if k % cfg.log_every == 0:
            _log_row(logbook, t, theta, v, a, tau_cmd, tau_app, ref, f, d, controller, has_dh)
        if k == cfg.n:
            break
        if bar is not None and (k + 1) % bar_every == 0:
            bar.update(bar_every)
        # -------------------------------------------- 5. plant over [t_k, t_k+1)
        before = tau_prev + g if arm.grav else tau_prev.copy()  # held until a late command
        np.copyto(tau_prev, tau_app)
        arm.advance(theta, v, a, tau_arm, t, k, before)
    if bar is not None:
        bar.update(max(0, cfg.n - bar.n))
        bar.close()
    return logbook, out


def _log_row(logbook: Log, t: float, theta: np.ndarray, v: np.ndarray, a: np.ndarray,
             tau_cmd: np.ndarray, tau_app: np.ndarray, ref: ReferenceSample, f: np.ndarray,
             d: np.ndarray, controller: Any, has_dh: bool) -> None:
    r = logbook.rows
    L = logbook.fields
    logbook.t[r] = t
    for name, val in (("theta", theta), ("v", v), ("a", a), ("tau_cmd", tau_cmd),
                      ("tau_applied", tau_app), ("q_ref", ref.q), ("v_ref", ref.v),
                      ("a_ref", ref.a), ("friction", f), ("disturbance", d)):
        L[name][r] = val
    if has_dh and logbook.d_hat is not None:
        dh = controller.disturbance_estimate
        if dh is not None:
            logbook.d_hat[r] = dh
            logbook.seen[()] = True
    logbook.rows = r + 1
