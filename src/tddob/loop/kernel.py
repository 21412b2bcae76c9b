"""The kernel strategy: one arm's loop in compiled code (:mod:`tddob._kernel`).

The contract of :mod:`tddob.loop.contract` for a controller with a one-arm
:class:`~tddob.controllers.linear.LinearLaw`, run by ``kernel.cpp`` (one C++ function per
step of the contract) on the Robot's own Pinocchio model, passed serialised (every change
the toolkit made to it comes along). Python evaluates per kernel call of up to ``ROWS``
instants (:class:`KernelArm`) what is not the loop's own: the reference, the disturbance
at every evaluation time of the chunk (each instant, each sub-step, each RK4 stage, each of
a late period's two segments) and the sensor noise, drawn from the run's Generator in the
stream :class:`~tddob.plant.SensorState` draws (the same numbers for the same seed); the
kernel releases the GIL while it runs a chunk. A batch (:func:`run_batch`) runs its arms'
chunks in one call on C++ threads. The plant's interface
(:class:`~tddob.plant.Interface`) comes from the run's :class:`~tddob.loop.contract.Arm`:
its schedule (lateness, missed instants, drawn before the run by
:func:`~tddob.loop.contract.interface_schedule`) is passed once, and the kernel writes the
rate limit's instants into ``Arm.limited``, so ``metadata["interface"]`` is the Python
loops' report. A model with mimic joints is stepped by CRBA and a solve (as
:func:`~tddob.model.robot.forward_dynamics_function`).

Where the kernel cannot run (not built, built against another libpinocchio, or a plant
effect it does not model) :func:`unsupported` says why: ``loop="kernel"`` refuses with that
line and ``loop="auto"`` takes the Python fused loop, saying so in
``metadata["loop_reason"]`` (and once in the log when the kernel is not built).
"""

from __future__ import annotations

import logging
import threading
import time
import weakref
from collections.abc import Callable
from typing import Any

import numpy as np

from tddob.loop.config import LoopConfig
from tddob.loop.contract import (
    LOG_FIELDS,
    Arm,
    Log,
    divergence,
    late_segments,
    progress_bar,
    warn_ideal_saturation,
)
from tddob.loop.fused import law_of
from tddob.plant import SensorState
from tddob.references import content_key

__all__ = ["run_kernel", "unsupported", "dynamics", "ROWS", "run_batch", "batch_unsupported",
           "batch_blocks", "BLOCK_ARMS",
           "KernelArm", "chunk_rows"]

log = logging.getLogger("tddob.loop")

#: instants per kernel call at most: a multiple of the sensors' draw chunk
#: (SensorState.CHUNK), so each chunk's noise is one Generator call giving the same numbers
ROWS = 4096
#: a batch's input buffers (reference, noise, disturbance of every arm) stay under this
BUFFER_BYTES = 32 << 20
_ACCELERATION = {None: 0, "sensor": 1, "ideal": 2}
#: the Plant attributes the kernel models (a plant with others runs on the Python loops)
_KNOWN_PLANT = frozenset({"robot", "friction", "_friction_kernel", "tau_limit",
                          "tau_limit_source", "disturbances", "_disturbance_kernel",
                          "sensors", "interface", "tau_rate_limit"})
_SAID: list[str] = []
_LOCAL = threading.local()


def _ext() -> tuple[Any, str]:
    from tddob._kernel import load

    return load()


def unsupported(plant: Any, law: Any) -> str:
    """'' when the kernel can run this plant and law, else the one-line reason."""
    if law is None:
        return "the controller has no one-arm LinearLaw (controller.law)"
    ext, why = _ext()
    if ext is None:
        if not _SAID:  # said once per process, in the log (stderr stays the user's:
            _SAID.append(why)  # run.py says it once at install; `tddob --version` tells)
            log.info("tddob: %s; running the Python loops", why)
        return why
    extra = sorted(k for k in vars(plant) if k not in _KNOWN_PLANT)
    if extra:
        return f"the kernel does not model the plant's {', '.join(extra)}"
    return ""


def dynamics(robot: Any, *, cached: bool = False) -> Any:
    """The kernel's Dynamics of ``robot``'s own Pinocchio model (serialised, not re-parsed).

    ``cached``: reuse the one built for this Robot object and this model object by this
    thread (serialising and loading the Panda's model costs about 3.5 ms, about 1 us per
    instant of a 3 s run). Its scratch Data is the thread's own. A model edited in place
    after a run would not be seen: the toolkit never does (every variant is a new Robot),
    and ``simulate`` takes a fresh copy whenever the Robot holds another model object.
    """
    ext, why = _ext()
    if ext is None:
        raise RuntimeError(why)
    if not cached:
        return ext.Dynamics(robot.model.saveToString())
    cache = getattr(_LOCAL, "dyn", None)
    if cache is None:
        cache = _LOCAL.dyn = weakref.WeakKeyDictionary()
    hit = cache.get(robot)
    if hit is None or hit[0] is not robot.model:
        hit = cache[robot] = (robot.model, ext.Dynamics(robot.model.saveToString()))
    return hit[1]


def _config(ext: Any, arm: Arm, law: Any, cfg: LoopConfig, G: Any, sensors: Any) -> Any:
    c = ext.Config()
    c.T, c.h, c.q_bound, c.v_bound = cfg.T, cfg.h, cfg.q_bound, cfg.v_bound
    c.n, c.substeps, c.log_every, c.rk4 = cfg.n, cfg.substeps, cfg.log_every, (
        cfg.integrator == "rk4")
    n = law.nv
    empty = np.zeros(0)
    for k in "ABECDF":
        setattr(c, k, np.ascontiguousarray(getattr(law, k), dtype=float))
    c.G = np.zeros((0, 0)) if G is None else np.asarray(G, dtype=float)
    c.law_limit = empty if law.tau_limit is None else np.asarray(law.tau_limit, dtype=float)
    c.acceleration = _ACCELERATION[law.acceleration]
    c.has_dhat, c.post_output = law.has_estimate, law.post_output
    fk = arm.fric
    c.friction = fk is not None
    if fk is not None:
        c.Fc, c.Fv = fk.Fc, fk.Fv
        c.smooth = 0.0 if fk.smooth is None else float(fk.smooth)
        c.stribeck = fk.Fs is not None
        if fk.Fs is not None:
            c.Fs, c.vs = fk.Fs, fk.vs
    c.disturbance = arm.dist is not None
    c.tau_limit = empty if arm.lim is None else np.asarray(arm.lim, dtype=float)
    c.sensors = sensors is not None
    if sensors is not None:
        c.difference = sensors.diff
        c.noisy_pos, c.noisy_vel, c.noisy_acc = (sensors.noisy_pos, sensors.noisy_vel,
                                                 sensors.noisy_acc)
        c.resolution = empty if sensors.res is None else sensors.res
    _interface(c, arm)
    assert c.D.shape[1] == 6 * n
    c.prepare()
    return c


def _interface(c: Any, arm: Arm) -> None:
    """The drive's rules of the run (the Arm's: rate limit x T, gravity, the schedule)."""
    empty = np.zeros(0)
    c.rate_step = empty if arm.rate_step is None else np.asarray(arm.rate_step, dtype=float)
    c.drive_gravity = bool(arm.grav)
    c.late = empty if arm.late is None else arm.late
    c.missed = (np.zeros(0, dtype=np.uint8) if arm.missed is None
                else arm.missed.astype(np.uint8))


def _segment_times(t0: np.ndarray, h: Any, cfg: LoopConfig) -> np.ndarray:
    """(r, substeps x (1 or 3)): per sub-step j, t_j (Euler) or t_j, t_j + h/2, t_j + h
    (RK4) with t_j = t0 + j h, as :meth:`Arm._integrate` computes them; h a step or (r, 1)."""
    tj = t0[:, None] + np.arange(cfg.substeps) * h
    if cfg.integrator != "rk4":
        return tj
    return np.stack((tj, tj + 0.5 * h, tj + h), axis=-1).reshape(t0.size, -1)


def _eval_times(ts: np.ndarray, cfg: LoopConfig, late: np.ndarray | None = None
                ) -> np.ndarray:
    """Every time the disturbance is evaluated at in the instants ts, in the kernel's
    order: per instant, the period's sub-steps (:func:`_segment_times`); with jitter
    (``late``: delta_k of these instants) its two segments, [t, t + delta) in steps of
    delta / substeps, then [t + delta, t + T) in steps of (T - delta) / substeps
    (:func:`~tddob.loop.contract.late_segments`)."""
    if late is None:
        return _segment_times(ts, cfg.h, cfg).ravel()
    h1, h2 = late_segments(cfg.T, cfg.substeps, late)
    return np.concatenate((_segment_times(ts, h1[:, None], cfg),
                           _segment_times(ts + late, h2[:, None], cfg)), axis=1).ravel()


def evaluations(cfg: LoopConfig, arm: Arm) -> int:
    """The disturbance's evaluation times per instant (:func:`_eval_times`)."""
    return cfg.substeps * (3 if cfg.integrator == "rk4" else 1) * (
        1 if arm.late is None else 2)


def chunk_rows(cfg: LoopConfig, width: int, arms: int = 1) -> int:
    """Instants per kernel call: ``ROWS``, fewer for a batch whose input buffers (``arms``
    x rows x ``width`` floats) would pass ``BUFFER_BYTES``, never more than the run needs;
    a multiple of the sensors' draw chunk (SensorState.CHUNK)."""
    per = SensorState.CHUNK
    fit = BUFFER_BYTES // max(1, 8 * width * arms) // per * per
    need = -(-(cfg.n + 1) // per) * per
    return max(per, min(ROWS, fit, need))


class KernelArm:
    """One arm's run on the kernel: the numpy arrays it reads and writes (state, inputs,
    log), its ``ext.Arm`` view of them, and :meth:`fill`, which evaluates a chunk's inputs:
    the reference, the disturbance at every evaluation time and the sensor noise, drawn
    from the run's Generator in the stream :class:`~tddob.plant.SensorState` draws (one
    call of several of its 256-row chunks gives the same numbers as those calls)."""

    def __init__(self, ext: Any, dyn: Any, arm: Arm, plant: Any, controller: Any, law: Any,
                 reference: Any, cfg: LoopConfig, theta0: np.ndarray, v_init: np.ndarray,
                 G: Any, rng: np.random.Generator | None, rows: int | None = None,
                 ref: np.ndarray | None = None, block: np.ndarray | None = None) -> None:
        n = arm.nv
        controller.reset(theta0.copy(), v_init.copy())
        sensors = plant.start_sensors(cfg.T, rng, law.acceleration == "sensor")
        self.cfg, self.arm, self.reference, self.rng = cfg, arm, reference, rng
        self.config = _config(ext, arm, law, cfg, G, sensors)
        self.theta, self.v = theta0.astype(float).copy(), v_init.astype(float).copy()
        self.x = np.ascontiguousarray(law.initial_state(theta0, v_init), dtype=float)
        self.tau_prev, self.q_prev, self.g_prev = np.zeros(n), np.zeros(n), np.zeros(n)
        # the rate limit's instants, written by the kernel into the Arm's (its report's) array
        self.limited = (np.zeros((0, 0), dtype=np.uint8) if arm.limited is None
                        else arm.limited.view(np.uint8))
        self.counters = np.zeros(5, dtype=np.int64)
        # the log field-major (each Result array contiguous): the kernel writes field f of
        # row r at row f rows + r of (10 rows, nv)
        self.log = Log(cfg.n_rows, n, d_hat=law.has_estimate, layout="fields", block=block)
        self.log.seen[()] = law.has_estimate
        block = self.log.block.reshape(-1, n)
        dhat = self.log.d_hat if self.log.d_hat is not None else np.zeros((1, n))  # unused
        self.std = np.zeros(0) if sensors is None else sensors._std
        per = evaluations(cfg, arm)
        if rows is None:
            rows = chunk_rows(cfg, 3 * n + self.std.size + (per * n if arm.dist is not None else 0))
        self.rows = rows
        # ref: the buffer of another arm following the same Reference object (a batch's)
        self.ref = np.zeros((rows, 3 * n)) if ref is None else ref
        self.noise = np.zeros((rows, self.std.size))
        self.dist = np.zeros((rows * per if arm.dist is not None else 0, n))
        self._outcome: tuple[Log, dict[str, Any]] | None = None
        self.kernel: Any = ext.Arm(dyn, self.config, self.theta, self.v, self.x, self.tau_prev,
                              self.q_prev, self.counters, self.ref, self.dist, self.noise,
                              block, self.log.t, dhat, self.g_prev, self.limited)

    def release(self) -> None:
        """Drop the kernel's view and the input buffers (the run is over; the state, the
        log and the outcome stay)."""
        self.kernel = None
        self.ref = self.noise = self.dist = np.zeros((0, 0))

    @property
    def running(self) -> bool:
        return bool(self.counters[3] == 0)

    @property
    def k(self) -> int:
        """The next instant."""
        return int(self.counters[0])

    def fill(self, fills_ref: bool = True) -> int:
        """This chunk's inputs from the next instant on; returns its instants.
        ``fills_ref``: False when another arm fills the reference buffer they share."""
        cfg = self.cfg
        k0 = self.k
        r = min(self.rows, cfg.n + 1 - k0)
        ts = np.arange(k0, k0 + r) * cfg.T
        if fills_ref:
            np.concatenate(self.reference.evaluate(ts), axis=1, out=self.ref[:r])
        if self.arm.dist is not None:
            dist = self.arm.dist
            late = None if self.arm.late is None else self.arm.late[k0:k0 + r]
            for i, t in enumerate(_eval_times(ts, cfg, late).tolist()):
                dist(t, self.dist[i])
        if self.std.size:  # as SensorState._next_instant: whole 256-row chunks per draw
            per = SensorState.CHUNK
            drawn = self.noise[:-(-r // per) * per]
            assert self.rng is not None  # (sensors that draw were given their Generator)
            self.rng.standard_normal(out=drawn)
            drawn *= self.std
        return r

    def outcome(self) -> tuple[Log, dict[str, Any]]:
        """The log and the outcome (as :func:`~tddob.loop.reference.run_reference`) of the
        finished run (made once: an ideal loop's saturation is warned once)."""
        if self._outcome is None:
            self._outcome = self._make_outcome()
        return self._outcome

    def _make_outcome(self) -> tuple[Log, dict[str, Any]]:
        cfg, counters = self.cfg, self.counters
        self.log.rows = int(counters[1])
        out: dict[str, Any] = {"diverged_at": None, "message": "completed",
                               "saturated": int(counters[2]), "steps_done": cfg.n}
        if counters[2]:
            warn_ideal_saturation(int(counters[4]) * cfg.T)
        if counters[3] == 1:
            k = int(counters[0])
            t = k * cfg.T
            bad = divergence(self.theta, self.v, cfg.q_bound, cfg.v_bound)
            out.update(diverged_at=t, steps_done=k,
                       message=f"diverged at t = {t:.6g} s (step {k}): {bad}")
        return self.log, out


def run_kernel(arm: Arm, plant: Any, controller: Any, law: Any, reference: Any,
               cfg: LoopConfig, theta0: np.ndarray, v_init: np.ndarray, G: Any,
               rng: np.random.Generator | None, robot_name: str,
               dyn: Any = None) -> tuple[Log, dict[str, Any]]:
    """Run the loop in the kernel; returns the log and the outcome (as
    :func:`~tddob.loop.reference.run_reference`). The controller is only reset."""
    ext, why = _ext()
    if ext is None:
        raise RuntimeError(why)
    dyn = dynamics(plant.robot, cached=True) if dyn is None else dyn
    run = KernelArm(ext, dyn, arm, plant, controller, law, reference, cfg, theta0, v_init,
                    G, rng)
    bar = progress_bar(cfg, f"simulate {robot_name}")
    while run.running:
        k0 = run.k
        ext.run_chunk(run.kernel, run.fill())
        if bar is not None:  # (the bar counts the n periods of the n + 1 instants)
            bar.update(min(run.k, cfg.n) - min(k0, cfg.n))
    if bar is not None:
        bar.close()
    return run.outcome()


def batch_unsupported(s: Any) -> str:
    """'' when the kernel can run every arm of a batch (B controllers with one-arm
    LinearLaws, every plant supported), else why not."""
    if not s.per_arm_specs or len(s.clist) != s.nB:
        return "a batched controller (the kernel runs one controller per arm)"
    for c, plant in zip(s.clist, s.plist, strict=True):
        why = unsupported(plant, law_of(c))
        if why:
            return why
    return ""


def _ref_key(reference: Any) -> Any:
    """Arms whose references give the same samples share one buffer: the toolkit's own
    references by their content, any other by identity."""
    key = content_key(reference)
    return ("object", id(reference)) if key is None else key


def run_batch(s: Any, done: Callable[[int, Log, dict[str, Any], Arm], None] | None = None
              ) -> tuple[list[tuple[Log, dict[str, Any], Arm]], float]:
    """B arms on the kernel, each with its own seed (so ``simulate(..., seed=that)``
    repeats an arm alone), law, plant, model copy and state, on ``s.threads`` threads.
    ``s`` is :func:`~tddob.loop.batched.simulate_batch`'s validated setup; returns each
    arm's (log, outcome, Arm) and the kernel's wall time.

    ``done(b, log, outcome, arm)``, when given with two or more threads (and each arm's
    inputs for the whole run within ``BUFFER_BYTES`` per two waves of arms), is called in
    this thread for each arm as soon as it is finished, while the kernel's threads run the
    others (:func:`_run_pooled`): what the caller does per arm (its Result and verdict, in
    Python) overlaps the compiled runs instead of following them. Otherwise the arms run
    in step, chunk by chunk (:func:`_run_in_step`), and the caller takes the results after."""
    ext, why = _ext()
    if ext is None:
        raise RuntimeError(why)
    cfg = s.cfg
    wall = time.perf_counter()
    arms = [Arm(plant, cfg, s.seeds[b]) for b, plant in enumerate(s.plist)]
    width = 6 * s.nv + max(evaluations(cfg, a) * s.nv if a.dist is not None else 0
                           for a in arms)
    per = SensorState.CHUNK
    whole = -(-(cfg.n + 1) // per) * per  # one kernel call for the whole run
    size = _wave_size(s.nB, s.threads)
    pooled = (done is not None and s.threads > 1 and s.nB > size
              and 2 * size * whole * width * 8 <= BUFFER_BYTES)
    bar = progress_bar(cfg, f"simulate_batch {s.robot.name} x{s.nB}")
    progress = _Progress(bar, s.nB)
    make = _arm_maker(ext, s, arms)
    if pooled:
        assert done is not None
        runs = _run_pooled(ext, s, make, whole, size, progress, done)
    else:
        runs = _run_in_step(ext, s, make, chunk_rows(cfg, width, s.nB), progress)
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - wall
    return [(*run.outcome(), arm) for run, arm in zip(runs, arms, strict=True)], wall


def _arm_maker(ext: Any, s: Any, arms: list[Arm]) -> Callable[..., KernelArm]:
    """make(b, rows, ref): arm b's KernelArm (its own copy of its model's Dynamics: its own
    scratch Data), with ``ref`` the buffer it shares with arms of equal references."""
    base: dict[int, Any] = {}  # one Dynamics per model object

    def make(b: int, rows: int, ref: np.ndarray | None,
             block: np.ndarray | None = None) -> KernelArm:
        plant, ctrl = s.plist[b], s.clist[b]
        key = id(plant.robot.model)
        if key not in base:
            base[key] = dynamics(plant.robot, cached=True)
        G = None if s.G is None else (s.G[b] if s.G.ndim == 3 else s.G)
        return KernelArm(ext, base[key].copy(), arms[b], plant, ctrl, law_of(ctrl),
                         s.rlist[b], s.cfg, s.theta0[b], s.v_init[b], G,
                         None if plant.sensors is None else np.random.default_rng(s.seeds[b]),
                         rows, ref=ref, block=block)

    return make


def _run_in_step(ext: Any, s: Any, make: Callable[..., KernelArm], rows: int,
                 progress: _Progress) -> list[KernelArm]:
    """Every arm chunk by chunk, in step (each running arm at the same instant): Python
    fills every running arm's inputs, then one ``run_arms`` call runs them. The logs of
    each ``BLOCK_ARMS`` consecutive arms are the parts of one (arms, fields, rows, nv)
    block (:func:`batch_blocks` finds them), so that their Results can read a field of
    those arms as one array (and a Result kept alone keeps at most that many arms' logs)."""
    keys = [_ref_key(ref) for ref in s.rlist]
    refs: dict[Any, np.ndarray] = {}  # arms following equal references share one buffer
    runs: list[KernelArm] = []
    blocks = [np.empty((min(BLOCK_ARMS, s.nB - b0), len(LOG_FIELDS), s.cfg.n_rows, s.nv))
              for b0 in range(0, s.nB, BLOCK_ARMS)]
    for b in range(s.nB):
        runs.append(make(b, rows, refs.get(keys[b]), blocks[b // BLOCK_ARMS][b % BLOCK_ARMS]))
        refs.setdefault(keys[b], runs[-1].ref)
    while True:
        live = [b for b, run in enumerate(runs) if run.running]
        if not live:
            return runs
        k0 = runs[live[0]].k
        # a shared buffer is filled by its first running arm (the first may have stopped)
        fillers = {keys[b]: b for b in reversed(live)}
        r = 0
        for b in live:
            r = runs[b].fill(fills_ref=fillers[keys[b]] == b)
        ext.run_arms([runs[b].kernel for b in live], r, s.threads)
        progress.add(sum(runs[b].k - k0 for b in live))


#: arms of a batch run in step whose logs share one block (outcome.batch_given reads them
#: together: 8 arms' fields stay in cache, where numpy's passes over 64 arms' 11 MB of
#: one field cost more than the calls they save)
BLOCK_ARMS = 8


def batch_blocks(logs: list[Log]) -> list[tuple[int, np.ndarray]]:
    """The (arms, fields, rows, nv) blocks whose parts are these logs' blocks, each with
    the index of its first arm (a batch run in step, :func:`_run_in_step`, whose
    consecutive arms share them); [] where a log is not such a part (the pooled arms'
    own blocks)."""
    out: list[tuple[int, np.ndarray]] = []
    b = 0
    while b < len(logs):
        base = logs[b].block.base if logs[b].layout == "fields" else None
        if base is None or base.ndim != 4 or b + base.shape[0] > len(logs):
            return []
        for i in range(base.shape[0]):
            part = logs[b + i].block
            if part.base is not base or \
                    part.ctypes.data != base.ctypes.data + i * base.strides[0]:
                return []
        out.append((b, base))
        b += base.shape[0]
    return out


def _run_pooled(ext: Any, s: Any, make: Callable[..., KernelArm], rows: int, size: int,
                progress: _Progress, done: Callable[..., None]) -> list[KernelArm]:
    """Every arm's whole run at once on the kernel's worker threads (``ext.Pool``), wave
    by wave (``size`` arms): this thread fills a wave's inputs and queues it while the
    workers run the waves before it, and hands each finished arm to ``done`` (its inputs
    are then released: at most two waves' inputs are alive, one running, one queued)."""
    keys = [_ref_key(ref) for ref in s.rlist]
    runs: list[Any] = [None] * s.nB
    pool = ext.Pool(s.threads, rows)
    queued = finished = 0
    try:
        while finished < s.nB:
            if queued < s.nB and queued - finished <= size:  # the workers' next wave
                wave = range(queued, min(s.nB, queued + size))
                refs: dict[Any, np.ndarray] = {}
                for b in wave:
                    runs[b] = make(b, rows, refs.get(keys[b]))
                    runs[b].fill(fills_ref=keys[b] not in refs)
                    refs.setdefault(keys[b], runs[b].ref)
                pool.add([runs[b].kernel for b in wave], list(wave))
                queued = wave.stop
                continue
            for b in pool.wait():
                finished += 1
                run = runs[b]
                progress.add(run.k)
                run.release()
                done(b, *run.outcome(), run.arm)
    finally:
        pool.close()
    return runs


def _wave_size(B: int, threads: int) -> int:
    """Arms per wave of a pooled batch: about an eighth of the batch, at least 2 x threads
    (the last wave's results are the ones that wait for nothing to overlap)."""
    return max(2 * threads, -(-B // 8))


class _Progress:
    """The batch's bar over arm-instants, shown as the n periods of the whole batch."""

    def __init__(self, bar: Any, arms: int) -> None:
        self.bar, self.arms, self.total = bar, arms, 0

    def add(self, arm_instants: int) -> None:
        if self.bar is None:
            return
        n = self.bar.total
        before = min(n, self.total // self.arms)
        self.total += arm_instants
        self.bar.update(min(n, self.total // self.arms) - before)
