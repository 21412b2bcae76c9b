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
4. ``tau_applied = clip(tau_cmd, -tau_limit, tau_limit)``, then the drive's rules of the
   plant's :class:`~tddob.plant.Interface` (:func:`drive_torque`): on a missed cycle the
   previous tau_applied is held; else the torque-rate limit clips it into
   tau_applied_{k-1} ± rate T (tau_applied_{-1} = 0). The controller records it;
5. tau_applied (plus g(q_k) when the drive adds gravity, :meth:`Arm.gravity`) is held
   (zero-order hold) over [t_k, t_k+1) while the plant advances by
   ``substeps`` steps of h = T / substeps with Pinocchio's ABA: semi-implicit Euler
   (v <- v + h a; theta <- theta + h v) or classic RK4, in joint coordinates (fixed-base
   joints are abelian: for a continuous joint q = (cos theta, sin theta) is recomputed from
   theta); friction f(v) and the disturbance d(t) are re-evaluated at every sub-step.
   With jitter the command arrives late by delta_k (:func:`interface_schedule`): the
   period is two segments (:func:`late_segments`), [t_k, t_k + delta_k) under the previous
   torque and [t_k + delta_k, t_k+1) under the new one, each of ``substeps`` steps.

The interface's lateness and misses are drawn before the run from their own Generator
(seeded from the run's seed); what the drive did is counted (:func:`interface_report`,
``metadata["interface"]``, and the message when the rate limit acted).

Logged at row k (every ``log_every``-th instant, and N itself when N is a multiple of
log_every): the true state, the torques of steps 3/4, the reference, f(v_k), d(t_k) and
a_k^+ = ABA(q_k, v_k, tau_applied_k - f(v_k) + d(t_k)), so each logged row satisfies
M(q_k) a_k + h(q_k, v_k) + f_k = tau_applied_k + d_k exactly (+ g(q_k) on the right when
the drive adds gravity).

Divergence: at every sampling instant the state must be finite with |theta| <= q_bound
and |v| <= v_bound. Otherwise the run stops: ``success=False``, the message gives the
time, ``diverged_at`` = t_k, and the arrays hold only the rows before it. A run that
completes is ``success=False`` too when its loop misbehaves (its verdict grows, is pinned at
the torque limits or chatters, or the arm leaves the URDF's position or velocity range:
:func:`tddob.loop.outcome.misbehaves`); ``diverged_at`` stays None and the message says it.

Memory: the log is preallocated once, one contiguous (rows, nv) array per field
(rows = N / log_every + 1; :class:`Log`); the Result holds those arrays (no copy), so a
run needs the log plus O(nv) (reference) or O(chunk x nv) (fused) scratch.
``log_every`` trades resolution for memory linearly.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
import pinocchio as pin

from tddob.loop.config import LoopConfig
from tddob.loop.outcome import assess, misbehaves, robot_facts, velocity_violations
from tddob.model.robot import forward_dynamics_function
from tddob.result import Result, package_versions

__all__ = ["Arm", "Log", "LOG_FIELDS", "solve_ideal_loop", "divergence", "finish",
           "spec_dict", "progress_bar", "warn_ideal_saturation", "velocity_violations",
           "drive_torque", "interface_schedule", "late_segments", "interface_report",
           "drive_gravity"]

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


# ------------------------------------------------------------ the interface's rules
def interface_schedule(plant: Any, n: int, T: float, seed: int
                       ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The lateness delta_k [s] (n + 1,) (None without jitter) and the missed instants
    (n + 1,) bool (None without jitter or misses) of a run, drawn before it from their own
    Generator (``SeedSequence(seed, spawn_key=(1,))``: the sensors' stream is untouched):
    delta_k ~ U(0, jitter) first, then a miss with probability ``missed_cycles``; a command
    later than T is missed too (and then not late: the previous torque holds all period)."""
    iface = plant.interface
    if not iface.timed:
        return None, None
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))
    late = rng.random(n + 1) * iface.jitter if iface.jitter > 0 else None
    missed = (rng.random(n + 1) < iface.missed_cycles if iface.missed_cycles > 0
              else np.zeros(n + 1, dtype=bool))
    if late is not None:
        missed |= late >= T
        late[missed] = 0.0
    return late, missed


def drive_torque(tau: np.ndarray, prev: np.ndarray, rate_step: np.ndarray | None,
                 missed: Any, limited: np.ndarray) -> None:
    """The drive's rules on tau_applied (..., nv), in place, after the effort limit: where
    ``missed`` (a bool, or (...,) per arm) the previous applied torque ``prev`` is held;
    elsewhere the rate limit clips tau into prev ± ``rate_step`` (= rate limit x T, (..., nv)
    or None). ``limited`` (..., nv) bool is set where the rate limit changed the torque."""
    if rate_step is not None:
        new = np.clip(tau, prev - rate_step, prev + rate_step)
        np.not_equal(new, tau, out=limited)
        np.copyto(tau, new)
    else:
        limited.fill(False)
    if missed is not None:
        held = np.asarray(missed)[..., None]
        np.copyto(tau, prev, where=held)
        limited &= ~held


def late_segments(T: float, substeps: int, late: Any) -> tuple[Any, Any]:
    """The sub-step lengths (h1, h2) of a late period: ``substeps`` steps of h1 = delta / s
    under the previous torque, then ``substeps`` of h2 = (T - delta) / s under the new one."""
    return late / substeps, (T - late) / substeps


def drive_gravity(model: Any, data: Any, q: np.ndarray) -> np.ndarray:
    """g(q) that a drive with its own gravity compensation adds (Pinocchio, a copy)."""
    return np.array(pin.computeGeneralizedGravity(model, data, q))


def interface_report(plant: Any, limited: np.ndarray | None, missed: np.ndarray | None,
                     late: np.ndarray | None, instants: int, T: float,
                     names: list[str]) -> dict[str, Any] | None:
    """What the drive did over the first ``instants`` instants (those whose command was
    computed and kept): the rate limit's counts (instants, per joint), missed cycles and
    lateness; None for the ideal interface."""
    iface = plant.interface
    if not iface.active:
        return None
    out: dict[str, Any] = {**iface.to_dict(), "instants": instants}
    if limited is not None:
        lim = limited[:instants]
        out["rate_limited_instants"] = int(lim.any(axis=1).sum())
        out["rate_limited_per_joint"] = dict(zip(names, lim.sum(axis=0).tolist(),
                                                 strict=True))
    out["missed_instants"] = 0 if missed is None else int(missed[:instants].sum())
    if late is not None and instants:
        out["late_mean_s"] = float(late[:instants].mean())
        out["late_max_s"] = float(late[:instants].max())
    return out


def interface_message(report: dict[str, Any] | None) -> str:
    """The message's clause for what the drive did ('' when nothing)."""
    if not report:
        return ""
    parts = []
    n = report.get("rate_limited_instants", 0)
    if n:
        worst = max(report["rate_limited_per_joint"].items(), key=lambda kv: kv[1])
        parts.append(f"torque-rate limit acted at {n} of {report['instants']} instants "
                     f"(most on {worst[0]}: {worst[1]})")
    if report.get("missed_instants"):
        parts.append(f"{report['missed_instants']} missed cycles (torque held)")
    return "; ".join(parts)


class Arm:
    """One arm's plant at run time: Pinocchio model and data, friction, disturbance,
    limits, scratch; the plant's half of the contract (forces, ABA, integration)."""

    def __init__(self, plant: Any, cfg: LoopConfig, seed: int = 0) -> None:
        robot = plant.robot
        self.model = robot.model
        self._data: Any = None  # our own (robot.data may be in use elsewhere), made on use
        # pin.aba, or CRBA + a solve where the model has mimic joints (ABA has none)
        self.fd = forward_dynamics_function(self.model)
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
        # the interface (plant.Interface): its rules are drive_torque / late_segments
        self.iface = plant.interface.active
        self.rate_step = (None if plant.tau_rate_limit is None
                          else plant.tau_rate_limit * cfg.T)
        self.late, self.missed = interface_schedule(plant, cfg.n, cfg.T, seed)
        self.drive_on = self.rate_step is not None or self.missed is not None
        self.limited = np.zeros((cfg.n + 1, nv), dtype=bool) if self.drive_on else None
        self.grav = plant.interface.drive_gravity
        self.g = np.zeros(nv)       # g(q_k) the drive adds at this instant (0 without)
        self.g_prev = np.zeros(nv)  # ... and at the previous one (the accelerometer's)
        self._started = False

    @property
    def data(self) -> Any:
        """The Arm's own Pinocchio Data, made when first used (the Python loops' and the
        drive's; the kernel has its own: 15 - 50 us a run on the Panda saved there)."""
        if self._data is None:
            self._data = self.model.createData()
        return self._data

    def drive(self, k: int, tau_app: np.ndarray, tau_prev: np.ndarray) -> None:
        """The drive's rules on tau_applied of instant k, in place (:func:`drive_torque`)."""
        assert self.limited is not None
        drive_torque(tau_app, tau_prev, self.rate_step,
                     None if self.missed is None else self.missed[k], self.limited[k])

    def gravity(self, theta: np.ndarray) -> np.ndarray:
        """g(q_k) into ``self.g`` (the previous one kept in ``g_prev``); zeros without."""
        np.copyto(self.g_prev, self.g)
        if self.grav:
            self.g[...] = drive_gravity(self.model, self.data, self.config(theta))
            if not self._started:  # before the run the drive held the arm: g_{-1} = g(q_0)
                np.copyto(self.g_prev, self.g)
        self._started = True
        return self.g

    def report(self, instants: int, plant: Any) -> dict[str, Any] | None:
        if not self.iface:  # (interface_report's None, without the joint names)
            return None
        return interface_report(plant, self.limited, self.missed, self.late, instants,
                                self.cfg.T, plant.robot.joint_names)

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
        return self.fd(self.model, self.data, self.config(theta), v, u)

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
                t: float, k: int = 0, tau_before: np.ndarray | None = None) -> None:
        """Hold tau over [t, t + T): ``substeps`` Euler or RK4 steps, in place on
        (theta, v); a1 is the acceleration at t (already computed: the logged one). With
        jitter, instant k's period is two segments (:func:`late_segments`): tau_before
        (the torque held over the previous period's end) until t + delta_k, then tau."""
        cfg = self.cfg
        if self.late is None:
            self._integrate(theta, v, a1, tau, t, cfg.h)
            return
        assert tau_before is not None
        late = float(self.late[k])
        h1, h2 = late_segments(cfg.T, cfg.substeps, late)
        self._integrate(theta, v, self.accel(theta, v, tau_before, t), tau_before, t, h1)
        self._integrate(theta, v, self.accel(theta, v, tau, t + late), tau, t + late, h2)

    def _integrate(self, theta: np.ndarray, v: np.ndarray, a1: np.ndarray, tau: np.ndarray,
                   t: float, h: float) -> None:
        cfg = self.cfg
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
    block, in ``order``, laid out by ``layout``: ``"fields"`` (the default) is the block
    (fields, rows, *lead, nv), each field one contiguous array (what a Result reads column
    by column: an op over a strided (3001, 7) column is 3 - 4x slower); ``"rows"`` is
    (rows, fields, *lead, nv), an instant's every field side by side (the batched Python
    loop copies its whole per-instant state into a row at once). ``block``: a "fields"
    block to log into, allocated by the caller (a kernel batch's arm's part of one)."""

    def __init__(self, n_rows: int, nv: int, lead: tuple[int, ...] = (),
                 d_hat: bool = False, order: tuple[str, ...] = LOG_FIELDS,
                 layout: str = "fields", block: np.ndarray | None = None) -> None:
        self.t = np.empty(n_rows)
        if layout == "fields":
            shape = (len(order), n_rows, *lead, nv)
            if block is not None and block.shape != shape:
                raise ValueError(f"block: expected shape {shape}, got {block.shape}")
            # (block: one arm's part of a batch's (B, fields, rows, nv) block, whose
            # fields the batch reads for all its arms at once)
            self.block = np.empty(shape) if block is None else block
            self.fields = {name: self.block[i] for i, name in enumerate(order)}
        elif layout == "rows":
            self.block = np.empty((n_rows, len(order), *lead, nv))
            self.fields = {name: self.block[:, i] for i, name in enumerate(order)}
        else:
            raise ValueError(f"layout: expected 'fields' or 'rows', got {layout!r}")
        self.layout = layout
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
           versions: dict[str, str] | None = None, controller_object: Any = None,
           interface: dict[str, Any] | None = None,
           given: dict[str, Any] | None = None) -> Result:
    """The Result of one arm from its logged arrays (theta, no q yet): drop non-finite rows
    after a divergence, add q (Pinocchio's configuration of theta), name ideal-loop
    saturation in a completed run's message, assemble the metadata. ``controller`` is the
    controller or its spec dict (then ``controller_object``, if given, is the one arm's
    controller, for the verdict's prediction of a registered law). ``interface``: what the
    drive did (:func:`interface_report`), stored and named in a completed run's message.
    ``given``: what a batch computed for this arm with the others (its rows' evidence,
    :func:`tddob.loop.outcome.batch_given`; a completed run's only)."""
    if diverged_at is None and saturated_ideal:
        message = (f"completed; ideal acceleration loop saturated at {saturated_ideal} "
                   "sampling instants (solution approximate there)")
    clause = interface_message(interface)
    if diverged_at is None and clause:
        message = f"{message}; {clause}"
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
    facts = robot_facts(robot)
    metadata = {
        "robot": robot.name, "robot_source": facts["robot_source"], "variant": robot.variant,
        "joint_names": facts["joint_names"],
        "joint_units": facts["joint_units"],
        "nq": robot.nq, "nv": robot.nv,
        "controller": controller if isinstance(controller, dict) else spec_dict(controller),
        "acceleration": acc_mode,
        "reference": reference.to_dict(),
        "plant": plant.describe(),
        **run,
        "ideal_loop_saturated_steps": saturated_ideal,
        **({} if interface is None else {"interface": interface}),
        "wall_time_s": wall, "steps_done": steps_done,
        "loop": path,
        "versions": package_versions() if versions is None else versions,
    }
    message = assess(arrays, robot, plant, reference, metadata, diverged_at, message,
                     controller=controller_object if isinstance(controller, dict)
                     else controller, given=given if diverged_at is None else None)
    return Result(**arrays, metadata=metadata,
                  success=diverged_at is None and not misbehaves(metadata), message=message,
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
