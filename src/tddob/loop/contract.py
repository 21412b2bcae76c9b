"""The loop's rules, written once: what every strategy (reference, fused, batched) obeys.

Timing, per sampling instant t_k = k T (k = 0 .. N, N = floor(duration / T)):

1. the state (theta_k, v_k) is checked (divergence stops the run, see below);
2. the reference is sampled at t_k; the sensors read theta_k, v_k (joint coordinates:
   a continuous joint's angle is *unwrapped*, it counts turns as an incremental
   encoder does); an accelerometer (``acceleration == "sensor"``) reads the plant's
   acceleration at t_k caused by the torque held over the previous period
   (a_k^- = ABA(q_k, v_k, tau_{k-1} - f(v_k) + d(t_k)), tau_{-1} = 0), plus its noise;
3. the controller gives tau_cmd; for ``acceleration == "ideal"`` it gives tau0 and the
   algebraic loop tau = tau0 - G a is closed with the plant's own M(q_k), h(q_k, v_k),
   f(v_k), d(t_k) (:func:`solve_ideal_loop`). When the torque limits clip that solution the
   loop is only approximately closed: counted in ``metadata["ideal_loop_saturated_steps"]``,
   warned once and named in ``Result.message``;
4. ``tau_applied = clip(tau_cmd, -tau_limit, tau_limit)``; the controller records it;
5. tau_applied is held (zero-order hold) over [t_k, t_k+1) while the plant advances by
   ``substeps`` steps of h = T / substeps with Pinocchio's ABA: semi-implicit Euler
   (v <- v + h a; theta <- theta + h v) or classic RK4, in joint coordinates (fixed-base
   joints are abelian: for a continuous joint q = (cos theta, sin theta) is recomputed from
   theta); friction f(v) and the disturbance d(t) are re-evaluated at every sub-step.

Logged at row k (every ``log_every``-th instant, and N itself when N is a multiple of
log_every): the true state, the torques of steps 3/4, the reference, f(v_k), d(t_k) and
a_k^+ = ABA(q_k, v_k, tau_applied_k - f(v_k) + d(t_k)), so each logged row satisfies
M(q_k) a_k + h(q_k, v_k) + f_k = tau_applied_k + d_k exactly.

Divergence: at every sampling instant the state must be finite with |theta| <= q_bound
and |v| <= v_bound. Otherwise the run stops: ``success=False``, the message gives the
time, ``diverged_at`` = t_k, and the arrays hold only the rows before it.

Memory: the log is preallocated once, one (rows, nv) array per field
(rows = N / log_every + 1); the Result holds those arrays (no copy), so a run needs the
log plus O(nv) (reference) or O(chunk x nv) (fused) scratch. ``log_every`` trades
resolution for memory linearly.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
import pinocchio as pin

from tddob.loop.config import LoopConfig
from tddob.loop.outcome import assess, joint_units, velocity_violations
from tddob.model.load import robot_source
from tddob.result import Result, package_versions

__all__ = ["Arm", "Log", "LOG_FIELDS", "solve_ideal_loop", "divergence", "finish",
           "spec_dict", "progress_bar", "warn_ideal_saturation", "velocity_violations"]

log = logging.getLogger("tddob.loop")

#: the logged (rows, nv) fields, in Result order (d_hat is added when the controller has one)
LOG_FIELDS = ("theta", "v", "a", "tau_cmd", "tau_applied", "q_ref", "v_ref", "a_ref",
              "friction", "disturbance")


def solve_ideal_loop(M: np.ndarray, G: np.ndarray, tau0: np.ndarray, h: np.ndarray,
                     f: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Close the algebraic loop of an ``"ideal"`` acceleration controller.

    The controller gives tau = tau0 - G a; the plant obeys M a + h + f = tau + d. So
    (M + G) a = tau0 - h - f + d and tau = tau0 - G a.

    Args:
        M: (nv, nv) the plant's mass matrix at t_k. G: (nv, nv) the controller's gain.
        tau0, h, f, d: (nv,) [N m].

    Returns:
        (a, tau): (nv,) [rad/s^2], (nv,) [N m].
    """
    a = np.linalg.solve(M + G, tau0 - h - f + d)
    return a, tau0 - G @ a


def warn_ideal_saturation(t: float) -> None:
    log.warning("ideal acceleration loop: torque saturated at t = %.6g s; the algebraic "
                "loop's solution is approximate while saturated", t)


class Arm:
    """One arm's plant at run time: Pinocchio model and data, friction, disturbance,
    limits, scratch; the plant's half of the contract (forces, ABA, integration)."""

    def __init__(self, plant: Any, cfg: LoopConfig) -> None:
        robot = plant.robot
        self.model = robot.model
        self.data = self.model.createData()  # our own: robot.data may be in use elsewhere
        self.nq, self.nv = robot.nq, robot.nv
        self.vector_space = self.nq == self.nv
        self.q_neutral = pin.neutral(self.model)
        self.fric = plant._friction_kernel
        self.dist = plant._disturbance_kernel
        self.lim = plant.tau_limit
        self.cfg = cfg
        nv = self.nv
        self._f, self._d, self._u = np.zeros(nv), np.zeros(nv), np.zeros(nv)
        self._q = np.zeros(self.nq)

    def config(self, theta: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Pinocchio's q (nq,) for joint coordinates theta (theta itself when nq == nv)."""
        if self.vector_space:
            return theta
        q = self._q if out is None else out
        np.copyto(q, pin.integrate(self.model, self.q_neutral, theta))
        return q

    def forces(self, v: np.ndarray, t: float, f: np.ndarray, d: np.ndarray) -> None:
        """f(v) and d(t) into f and d (zeros when the plant has none)."""
        if self.fric is not None:
            self.fric(v, f)
        if self.dist is not None:
            self.dist(t, d)

    def aba(self, theta: np.ndarray, v: np.ndarray, tau: np.ndarray, f: np.ndarray,
            d: np.ndarray) -> np.ndarray:
        """ABA(q, v, tau - f + d) with f, d given."""
        u = self._u
        np.subtract(tau, f, out=u)
        u += d
        return pin.aba(self.model, self.data, self.config(theta), v, u)

    def accel(self, theta: np.ndarray, v: np.ndarray, tau: np.ndarray, t: float) -> np.ndarray:
        """ABA(q, v, tau - f(v) + d(t)) (forces evaluated into scratch)."""
        self.forces(v, t, self._f, self._d)
        return self.aba(theta, v, tau, self._f, self._d)

    def ideal_torque(self, theta: np.ndarray, v: np.ndarray, G: np.ndarray, tau0: np.ndarray,
                     f: np.ndarray, d: np.ndarray) -> np.ndarray:
        """tau = tau0 - G a with (M + G) a = tau0 - h - f + d (the plant's own M, h)."""
        q = self.config(theta)
        M = pin.crba(self.model, self.data, q)
        M = np.triu(M) + np.triu(M, 1).T
        hq = pin.nonLinearEffects(self.model, self.data, q, v)
        return solve_ideal_loop(M, G, np.asarray(tau0, dtype=float), hq, f, d)[1]

    def advance(self, theta: np.ndarray, v: np.ndarray, a1: np.ndarray, tau: np.ndarray,
                t: float) -> None:
        """Hold tau over [t, t + T): ``substeps`` Euler or RK4 steps, in place on
        (theta, v); a1 is the acceleration at t (already computed: the logged one)."""
        cfg = self.cfg
        h = cfg.h
        a = a1
        for j in range(cfg.substeps):
            tj = t + j * h
            if j > 0:
                a = self.accel(theta, v, tau, tj)
            if cfg.integrator == "euler":
                v += h * a
                theta += h * v
            else:
                self._rk4(theta, v, a, tau, tj, h)

    def _rk4(self, theta: np.ndarray, v: np.ndarray, a1: np.ndarray, tau: np.ndarray,
             t: float, h: float) -> None:
        """One classic RK4 step of (theta' = v, v' = a(theta, v, t)), torque held."""
        half = 0.5 * h
        v1 = v.copy()
        a1 = a1.copy()
        v2 = v1 + half * a1
        a2 = self.accel(theta + half * v1, v2, tau, t + half).copy()
        v3 = v1 + half * a2
        a3 = self.accel(theta + half * v2, v3, tau, t + half).copy()
        v4 = v1 + h * a3
        a4 = self.accel(theta + h * v3, v4, tau, t + h)
        c = h / 6.0
        theta += c * (v1 + 2.0 * v2 + 2.0 * v3 + v4)
        v += c * (a1 + 2.0 * a2 + 2.0 * a3 + a4)


def divergence(theta: np.ndarray, v: np.ndarray, q_bound: float, v_bound: float) -> str:
    """'' if the state is fine, else what is wrong (the slow, exact check)."""
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(theta))):
        return "non-finite state"
    if np.max(np.abs(theta)) > q_bound:
        j = int(np.argmax(np.abs(theta)))
        return f"|theta[{j}]| = {abs(theta[j]):.3g} > q_bound = {q_bound:g}"
    if np.max(np.abs(v)) > v_bound:
        j = int(np.argmax(np.abs(v)))
        return f"|v[{j}]| = {abs(v[j]):.3g} > v_bound = {v_bound:g}"
    return ""


class Log:
    """The preallocated log: t (rows,) and one (rows, *lead, nv) view per field into one
    block (rows, fields, *lead, nv) laid out in ``order`` (a batch copies its whole
    per-instant state into a row at once)."""

    def __init__(self, n_rows: int, nv: int, lead: tuple[int, ...] = (),
                 d_hat: bool = False, order: tuple[str, ...] = LOG_FIELDS) -> None:
        self.t = np.empty(n_rows)
        self.block = np.empty((n_rows, len(order), *lead, nv))
        self.fields = {name: self.block[:, i] for i, name in enumerate(order)}
        self.d_hat = np.full((n_rows, *lead, nv), np.nan) if d_hat else None
        self.seen = np.zeros(lead, dtype=bool)  # which arms gave a d_hat at all
        self.rows = 0

    def arrays(self, rows: int, index: Any = ()) -> dict[str, np.ndarray]:
        """The first ``rows`` rows (of arm ``index`` in a batch): views for one arm,
        copies for an arm of a batch."""
        one = index == ()
        sel = (slice(0, rows),) if one else (slice(0, rows), index)
        out = {"t": self.t[:rows] if one else self.t[:rows].copy()}
        for name, arr in self.fields.items():
            out[name] = arr[sel] if one else arr[sel].copy()
        if self.d_hat is not None and self.seen[index]:
            out["d_hat"] = self.d_hat[sel] if one else self.d_hat[sel].copy()
        return out


def progress_bar(cfg: LoopConfig, desc: str) -> Any:
    if not cfg.progress:
        return None
    from tddob.io import tqdm_class

    return tqdm_class()(total=cfg.n, unit="step", desc=desc, mininterval=0.5)


def spec_dict(controller: Any) -> dict[str, Any]:
    """The controller's spec as JSON-ready metadata (its name and class otherwise)."""
    spec = getattr(controller, "spec", None)
    if spec is not None and hasattr(spec, "to_dict"):
        try:
            d = dict(spec.to_dict())
        except Exception as e:  # a broken to_dict must not lose a finished run
            d = {"error": f"spec.to_dict() failed: {e}"}
        d.setdefault("name", getattr(spec, "name", getattr(controller, "name", None)))
        return d
    return {"name": getattr(controller, "name", type(controller).__name__),
            "class": type(controller).__name__}


def _finite_prefix(arrays: dict[str, np.ndarray], rows: int) -> int:
    """The number of leading rows in which every array is finite."""
    ok = np.ones(rows, dtype=bool)
    for arr in arrays.values():
        part = arr[:rows]
        ok &= np.isfinite(part).all(axis=1) if part.ndim == 2 else np.isfinite(part)
    bad = np.flatnonzero(~ok)
    return int(bad[0]) if bad.size else rows


def finish(arrays: dict[str, np.ndarray], rows: int, robot: Any, plant: Any,
           controller: Any, reference: Any, acc_mode: Any, diverged_at: float | None,
           message: str, wall: float, steps_done: int, saturated_ideal: int,
           run: dict[str, Any], *, path: str,
           versions: dict[str, str] | None = None, controller_object: Any = None) -> Result:
    """The Result of one arm from its logged arrays (theta, no q yet): drop non-finite rows
    after a divergence, add q (Pinocchio's configuration of theta), name ideal-loop
    saturation in a completed run's message, assemble the metadata. ``controller`` is the
    controller or its spec dict (then ``controller_object``, if given, is the one arm's
    controller, for the verdict's prediction of a registered law)."""
    if diverged_at is None and saturated_ideal:
        message = (f"completed; ideal acceleration loop saturated at {saturated_ideal} "
                   "sampling instants (solution approximate there)")
    if diverged_at is not None:
        rows = _finite_prefix(arrays, rows)
        arrays = {key: arr[:rows] for key, arr in arrays.items()}
    theta = arrays["theta"]
    if robot.nq == robot.nv:
        arrays["q"] = theta.copy()
    else:
        model, q_neutral = robot.model, pin.neutral(robot.model)
        arrays["q"] = np.array([pin.integrate(model, q_neutral, th) for th in theta]
                               ).reshape(rows, robot.nq)
    metadata = {
        "robot": robot.name, "robot_source": robot_source(robot), "variant": robot.variant,
        "joint_names": robot.joint_names,
        "joint_units": joint_units(robot),
        "nq": robot.nq, "nv": robot.nv,
        "controller": controller if isinstance(controller, dict) else spec_dict(controller),
        "acceleration": acc_mode,
        "reference": reference.to_dict(),
        "plant": plant.describe(),
        **run,
        "ideal_loop_saturated_steps": saturated_ideal,
        "wall_time_s": wall, "steps_done": steps_done,
        "loop": path,
        "versions": package_versions() if versions is None else versions,
    }
    message = assess(arrays, robot, plant, reference, metadata, diverged_at, message,
                     controller=controller_object if isinstance(controller, dict)
                     else controller)
    return Result(**arrays, metadata=metadata, success=diverged_at is None, message=message,
                  diverged_at=diverged_at)


def clock() -> float:
    return time.perf_counter()


_BLAS: list[Any] = []


def one_blas_thread() -> Any:
    """A context in which BLAS runs on one thread (threadpoolctl; the previous limits come
    back on exit).

    The loops multiply small matrices every instant; OpenBLAS hands some of those products
    to a second thread, which then busy-waits between calls: a one-arm run then burns
    about twice its wall time in CPU (measured: 0.040 s CPU for a 0.020 s Panda run),
    which two runs side by side (sweep workers, the reproduction's worker) pay for.
    One thread gives the same wall time. The controller is built once, after scipy is
    loaded (finish's analysis uses scipy's own OpenBLAS, whose woken threads would spin
    on into the next run); entering the context costs about 10 us.
    """
    if not _BLAS:
        import scipy.linalg  # noqa: F401  (its own OpenBLAS, used by finish's analysis)
        from threadpoolctl import ThreadpoolController

        _BLAS.append(ThreadpoolController())
    return _BLAS[0].limit(limits=1, user_api="blas")
