"""Batched closed loops: B arms of one robot, stepped together.

:func:`simulate_batch` runs B sampled-data loops with the timing, logging and
divergence rules of :func:`tddob.simulate` (see :mod:`tddob.loop.contract`), on (B, nv)
arrays: the controllers on the stacked measurements, the plant through Pinocchio's
``ModelPool`` + ``abaInParallel``. Arm b of the batch equals ``simulate`` of arm b alone
(the same plant, controller, reference, q0, v0 and seed) up to rounding (the tests check
1e-12).

What may differ per arm: the controller (one *batched* controller stepped on (B, nv)
arrays, e.g. ``build(..., Mhat=(B, nv, nv))``, or a list of B controllers, each stepped on
its row), the plant (friction, torque limits, disturbances, sensors, and the Robot
variant: a payload or scaled inertia), the reference, q0, v0 and the sensor seed.

Models. ``abaInParallel`` gives every *thread* one model of the pool (``models[thread_id]``
in Pinocchio's ``parallel/aba.hpp``), not every column, so a pool holds one model. Arms
whose plants share a ``pin.Model`` (the same Robot, or Robots built on the same model)
form one group with one ``ModelPool``; a batch with several payloads is several groups,
each stepped by its own ``abaInParallel`` call (a group of contiguous arms works on
views; scattered arms are gathered and scattered back). Pinocchio's ABA inside
``abaInParallel`` is the WORLD-convention one; ``simulate`` uses the default (LOCAL)
``pin.aba``: both are the same dynamics, equal to ~1e-13.

Memory layout: q, v, tau, a are C-contiguous (B, nv) arrays, whose transpose is the
column-major (nv, B) matrix ``abaInParallel`` reads and writes in place (no copy; the
tests check ``np.shares_memory`` and that the output lands in the caller's array).

Divergence is per arm: an arm whose state leaves the bounds stops logging there (its
Result has ``success=False``, its message and ``diverged_at``); it is then frozen at its
initial state and ignored, and the others go on. The run ends when every arm has
finished or diverged.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from tddob import _validate as val
from tddob.controllers.base import Measurement, ReferenceSample
from tddob.controllers.linear import LinearController, stack_laws
from tddob.errors import ConfigError, ShapeError, SimulationError
from tddob.loop.config import (
    CHECK_REFERENCE,
    acceleration_mode,
    auto_step,
    check_controller_T,
    check_protocol,
    configure,
)
from tddob.loop.config import check_torque as _check_torque
from tddob.loop.config import ideal_gain as _ideal_gain
from tddob.loop.contract import (
    LOG_FIELDS,
    Log,
    divergence,
    drive_gravity,
    drive_torque,
    finish,
    interface_report,
    interface_schedule,
    late_segments,
    one_blas_thread,
    progress_bar,
    solve_ideal_loop,
    spec_dict,
)
from tddob.loop.fused import law_of
from tddob.loop.kernel import _ref_key, batch_blocks, batch_unsupported, run_batch
from tddob.loop.outcome import batch_given
from tddob.model.robot import forward_dynamics_function
from tddob.plant import Plant, sign_or_tanh
from tddob.references import Reference, new_sample
from tddob.result import Result, package_versions

__all__ = ["simulate_batch", "BatchResult", "model_groups"]


@dataclass(eq=False)
class BatchResult:
    """The B Results of one batched run (arm b is ``results[b]``).

    Attributes:
        results: one :class:`~tddob.result.Result` per arm (own success/message/diverged_at).
        wall_time_s: wall time of the whole batched loop [s].
        threads: threads given to ``abaInParallel``.
        groups: the arm indices of each model group (one ``ModelPool`` each).
    """

    results: list[Result]
    wall_time_s: float = 0.0
    threads: int = 1
    groups: list[list[int]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.results)

    def __getitem__(self, b: int) -> Result:
        return self.results[b]

    def __iter__(self) -> Iterator[Result]:
        return iter(self.results)

    @property
    def success(self) -> np.ndarray:
        """(B,) bool: which arms completed."""
        return np.array([r.success for r in self.results], dtype=bool)

    def to_dataframe(self) -> Any:
        """All arms in one long pandas DataFrame: a column ``arm`` (0 .. B-1) and ``t [s]``,
        then each arm's :meth:`Result.to_dataframe` columns (``theta[joint1] [rad]``, ...)."""
        import pandas as pd

        parts = []
        for b, r in enumerate(self.results):
            df = r.to_dataframe().reset_index()
            df.insert(0, "arm", b)
            parts.append(df)
        out = pd.concat(parts, ignore_index=True)
        out.attrs["units"] = {"t [s]": "s", **(self.results[0].column_units()
                                                if self.results else {})}
        return out

    def plot(self, path: Any = None, *, joints: Any = None, arms: Any = None) -> Any:
        """The tracking error of every arm (one panel per joint, one line per arm, a
        diverged arm's line ends at its divergence). Returns the matplotlib Figure; writes
        it to ``path`` when given."""
        from tddob.result import _figure_class, _save_figure

        if not self.results:
            raise ConfigError("plot: the batch has no arms")
        first = self.results[0]
        idx = first._joint_indices(joints)
        sel = range(len(self.results)) if arms is None else list(arms)
        fig = _figure_class()(figsize=(9, 2.2 * len(idx) + 0.8), layout="constrained")
        axes = fig.subplots(len(idx), 1, squeeze=False, sharex=True)
        for b in sel:
            r = self.results[b]
            for row, j in enumerate(idx):
                axes[row][0].plot(r.t, r.error[:, j], lw=0.8,
                                  label=f"arm {b}" + ("" if r.success else " (diverged)"))
        for row, j in enumerate(idx):
            axes[row][0].set_ylabel(f"{first.joint_names[j]}\nerror [{first.joint_units[j]}]")
        axes[-1][0].set_xlabel("t [s]")
        if len(sel) <= 12:
            axes[0][0].legend(loc="best", fontsize="small", ncol=2)
        fig.suptitle(f"{first.metadata.get('robot', '?')}: {len(sel)} arms, tracking error")
        if path is not None:
            _save_figure(fig, path)
        return fig

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (per arm: success, message, diverged_at, rows)."""
        return {"B": len(self.results), "wall_time_s": self.wall_time_s,
                "threads": self.threads, "groups": self.groups,
                "arms": [{"success": r.success, "verdict": r.verdict.kind, "message": r.message,
                          "diverged_at": r.diverged_at, "rows": len(r)}
                         for r in self.results]}


def model_groups(plants: Sequence[Plant]) -> list[list[int]]:
    """Arm indices grouped by the ``pin.Model`` their plants share (first-seen order)."""
    groups: dict[int, list[int]] = {}
    for b, p in enumerate(plants):
        groups.setdefault(id(p.robot.model), []).append(b)
    return list(groups.values())


def _per_arm(name: str, value: Any, B: int | None, kind: type | tuple[type, ...]) -> Any:
    """A shared value or a sequence of B of them -> (shared, list or None)."""
    if isinstance(value, kind):
        return value, None
    if isinstance(value, (list, tuple)):
        items = list(value)
        if not items:
            raise ConfigError(f"{name}: expected one or a non-empty sequence, got []")
        if B is not None and len(items) != B:
            raise ShapeError(f"{name}: expected {B} (one per arm), got {len(items)}")
        return None, items
    return value, None


class _Group:
    """One model group: its ModelPool and the arm indices (a slice when contiguous)."""

    __slots__ = ("model", "pool", "idx", "sl", "data", "fd")

    def __init__(self, model: Any, idx: list[int], threads: int) -> None:
        self.model = model
        self.pool = pin.ModelPool(model, max(threads, 1))
        self.idx = np.array(idx)
        contiguous = idx == list(range(idx[0], idx[0] + len(idx)))
        self.sl = slice(idx[0], idx[0] + len(idx)) if contiguous else None
        self.data = model.createData()
        fd = forward_dynamics_function(model)
        self.fd = None if fd is pin.aba else fd  # mimic joints: no ABA in Pinocchio


def _aba_all(groups: list[_Group], threads: int, Q: np.ndarray, V: np.ndarray, U: np.ndarray,
             A: np.ndarray) -> None:
    """A = ABA(Q, V, U) for every arm, one ``abaInParallel`` per model group."""
    for g in groups:
        if g.fd is not None:  # arm by arm: CRBA and a solve
            for b in g.idx:
                A[b] = g.fd(g.model, g.data, Q[b], V[b], U[b])
        elif g.sl is not None:
            s = g.sl
            pin.abaInParallel(threads, g.pool, Q[s].T, V[s].T, U[s].T, A[s].T)
        else:
            i = g.idx
            Ag = np.empty((i.size, A.shape[1]))
            pin.abaInParallel(threads, g.pool, Q[i].T, V[i].T, U[i].T, Ag.T)
            A[i] = Ag


def simulate_batch(plants: Plant | Sequence[Plant], controllers: Any,
                   references: Reference | Sequence[Reference], *, T: float | None = None,
                   duration: float,
                   q0: Any = None, v0: Any = None, B: int | None = None,
                   substeps: int | str = "auto",
                   integrator: str = "euler", log_every: int = 1, seeds: Any = None,
                   threads: int = 1, progress: bool = False, q_bound: float = 1e3,
                   v_bound: float = 1e4, check_reference: str = "error",
                   loop: str = "auto") -> BatchResult:
    """Run B closed loops of one robot together (see the module docstring).

    Args:
        plants: one Plant for every arm, or a sequence of B (same nq, nv and joints; the
            Robot variant, friction, limits, disturbances and sensors may differ).
        controllers: one controller stepped on (B, nv) arrays (a batched controller), or
            a sequence of B controllers, each stepped on its own (nv,) row (B LinearLaw
            controllers of one shape are stepped together, as one stacked per-arm law).
        references: one Reference for every arm, or a sequence of B.
        T: sampling time [s]; None takes the controllers' ``spec.T``.
        duration: simulated time [s] (N = floor(duration / T)).
        q0, v0: (nv,) shared or (B, nv) per arm [rad], [rad/s]; default each arm's
            reference at t = 0.
        B: the batch size, when nothing else gives it (everything shared, q0 (nv,)).
        substeps, integrator, log_every, progress, q_bound, v_bound, check_reference: as
            for :func:`tddob.simulate`, shared by the arms (``"auto"``: the most any arm's
            loop needs).
        seeds: None (fresh entropy per arm), an int (B per-arm seeds drawn from
            ``np.random.SeedSequence(seeds)``), or a sequence of B ints; each arm's seed is
            in its metadata, so ``simulate(..., seed=that)`` repeats the arm alone.
        threads: threads for ``abaInParallel`` or the kernel's arms (>= 1; on a shared
            machine 1 is often fastest).
        loop: ``"auto"`` (the compiled kernel, one run per arm on ``threads`` threads,
            when every arm has a controller with a one-arm LinearLaw and a plant the
            kernel models; else the Python batch), ``"python"`` (the batch on (B, nv)
            arrays) or ``"kernel"`` (refused with the reason where it cannot run).
            ``metadata["loop"]`` says which ran (``"kernel"`` or ``"batched"``).

    Returns:
        A :class:`BatchResult` (arm b's Result is ``result[b]``).

    Raises:
        ConfigError / ShapeError: invalid arguments; SimulationError: a controller that
        does not follow the protocol.
    """
    loop = val.choice("loop", loop, ("auto", "python", "kernel"))
    s = _arms(plants, controllers, references, B, q0, v0)
    auto = isinstance(substeps, str)
    s.cfg = configure(T, s.clist, duration=duration, nv=s.nv, batch=s.nB,
                      substeps=1 if auto else substeps, integrator=integrator,
                      log_every=log_every, q_bound=q_bound, v_bound=v_bound, progress=progress)
    _settle(s, q0, v0, seeds, threads, check_reference)
    s.step = _batch_step(s, substeps)
    why = batch_unsupported(s)
    if loop == "kernel" and why:
        raise ConfigError(f"loop: 'kernel' cannot run this batch: {why}; use 'auto'")
    if loop != "python" and not why:
        return _kernel_batch(s)
    run = _Batch(s)
    cfg = s.cfg
    bar = progress_bar(cfg, f"simulate_batch {s.robot.name} x{s.nB}")
    bar_every = max(1, cfg.n // 200)
    wall = time.perf_counter()
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(cfg.n + 1):
            t = k * cfg.T
            if run.check(k, t):
                break
            run.measure(k, t)
            run.control(k)
            if k % cfg.log_every == 0:
                run.log(t)
            if k == cfg.n:
                break
            if bar is not None and (k + 1) % bar_every == 0:
                bar.update(bar_every)
            run.advance(t, k)
    if bar is not None:
        bar.update(max(0, cfg.n - bar.n))
        bar.close()
    wall = time.perf_counter() - wall
    with one_blas_thread():
        results = run.results(wall)
    return BatchResult(results, wall_time_s=wall, threads=s.threads,
                       groups=[g.idx.tolist() for g in run.groups])


class _Setup:
    """The validated arguments of one batched run (filled by :func:`_arms`, :func:`_settle`)."""

    plist: list[Plant]
    rlist: list[Reference]
    shared_ref: Reference | None
    clist: list[Any]
    ctrl_list: list[Any] | None
    controllers: Any
    per_arm_specs: bool
    robot: Any
    nB: int
    nv: int
    acc_mode: Any
    cfg: Any
    threads: int
    seeds: list[int]
    theta0: np.ndarray
    v_init: np.ndarray
    G: np.ndarray | None
    step: dict[str, Any]


def _batch_step(s: _Setup, substeps: Any) -> dict[str, Any]:
    """Resolve ``substeps`` for the batch (``"auto"``: the most any arm's loop needs, each
    distinct arm analysed once) into ``s.cfg``; the ``metadata["step"]`` dict."""
    base = s.cfg
    if not isinstance(substeps, str):
        return auto_step(substeps, base, s.plist[0], s.clist[:1], s.rlist[0], [s.theta0[0]])[1]
    best: tuple[Any, dict[str, Any]] | None = None
    seen: set[str] = set()
    for b in range(s.nB):
        c = s.clist[b] if len(s.clist) == s.nB else s.clist[0]
        key = repr((s.plist[b].describe(), spec_dict(c), s.theta0[b].tolist(), id(s.rlist[b])))
        if key in seen:
            continue
        seen.add(key)
        cfg, step = auto_step(substeps, base, s.plist[b], [c], s.rlist[b], [s.theta0[b]])
        if best is None or cfg.substeps > best[0].substeps:
            best = (cfg, step)
    assert best is not None
    s.cfg = best[0]
    return {**best[1], "batch": "the most any arm of the batch needs"} if s.nB > 1 else best[1]


def _arms(plants: Any, controllers: Any, references: Any, B: int | None, q0: Any,
          v0: Any) -> _Setup:
    """The arms: batch size, plants (same joints), references, controllers (protocol)."""
    plant1, plant_list = _per_arm("plants", plants, B, Plant)
    ctrl_list = list(controllers) if isinstance(controllers, (list, tuple)) else None
    ref1, ref_list = _per_arm("references", references, B, Reference)
    sizes = {len(x) for x in (plant_list, ctrl_list, ref_list) if x is not None}
    for arr in (q0, v0):
        if arr is not None and np.ndim(arr) == 2:
            sizes.add(int(np.shape(arr)[0]))
    if B is not None:
        sizes.add(val.positive_int("B", B))
    if len(sizes) > 1:
        raise ShapeError(f"batch size: the per-arm arguments disagree, got sizes {sorted(sizes)}")
    if not sizes:
        raise ConfigError("B: give the batch size (nothing per arm tells it)")
    s = _Setup()
    s.nB = nB = sizes.pop()
    if nB < 1:
        raise ConfigError(f"B: expected >= 1 arm, got {nB}")
    s.plist = plant_list or [plant1] * nB
    for i, p in enumerate(s.plist):
        if not isinstance(p, Plant):
            raise ConfigError(f"plants[{i}]: expected a tddob Plant, got {type(p).__name__}")
    s.robot = robot = s.plist[0].robot
    nq, s.nv = robot.nq, robot.nv
    for i, p in enumerate(s.plist):
        if (p.robot.nq, p.robot.nv) != (nq, s.nv) or p.robot.joint_names != robot.joint_names:
            raise ShapeError(f"plants[{i}]: expected the joints of {robot.name} (nq={nq}, "
                             f"nv={s.nv}), got {p.robot.name} (nq={p.robot.nq}, "
                             f"nv={p.robot.nv})")
    s.rlist = ref_list or [ref1] * nB
    s.shared_ref = ref1 if ref_list is None else None
    for i, r in enumerate(s.rlist):
        if not isinstance(r, Reference):
            raise ConfigError(f"references[{i}]: expected a tddob Reference, "
                              f"got {type(r).__name__}")
    s.clist = ctrl_list if ctrl_list is not None else [controllers]
    for c in s.clist:
        check_protocol(c, s.nv, robot.name)
    s.acc_mode = acceleration_mode(s.clist)
    s.ctrl_list, s.controllers = ctrl_list, controllers
    return s


def _settle(s: _Setup, q0: Any, v0: Any, seeds: Any, threads: Any,
            check_reference: Any) -> None:
    """Threads, seeds, T against each controller, the references' limits, the initial
    state, the ideal gain, and a list of laws of one shape stacked into one."""
    nB, nv, cfg = s.nB, s.nv, s.cfg
    s.threads = val.positive_int("threads", threads)
    s.seeds = _seeds(seeds, nB)
    check_reference = val.choice("check_reference", check_reference, CHECK_REFERENCE)
    for i, c in enumerate(s.clist):
        check_controller_T(c, cfg.T, "controller" if s.ctrl_list is None
                           else f"controllers[{i}]")
    for r in {id(r): r for r in s.rlist}.values():
        r.check(s.robot, t_end=cfg.n * cfg.T, on_violation=check_reference)
    refs0 = [new_sample(nv) for _ in range(nB)]
    for r, smp in zip(s.rlist, refs0, strict=True):
        r.sample(0.0, smp)
    s.theta0 = _initial("q0", q0, nB, nv, [smp.q for smp in refs0])
    s.v_init = _initial("v0", v0, nB, nv, [smp.v for smp in refs0])
    s.G = None
    if s.acc_mode == "ideal":  # (nv, nv) shared or (B, nv, nv)
        s.G = (_ideal_gain(s.controllers, nv, batched=True) if s.ctrl_list is None
               else np.stack([_ideal_gain(c, nv, batched=True) for c in s.ctrl_list]))
        if s.G.ndim == 3 and s.G.shape[0] != nB:
            raise SimulationError(f"controller.ideal_gain: expected ({nB}, {nv}, {nv}) for "
                                  f"the batch, got {s.G.shape}")
    s.per_arm_specs = s.ctrl_list is not None
    stacked = _stacked(s.ctrl_list)
    if stacked is not None:  # B laws of one shape: one per-arm law, one matmul per instant
        s.controllers, s.ctrl_list = stacked, None


class _Batch:
    """The buffers and the steps of the contract on (B, nv) arrays. One (10, B, nv) block
    W holds the per-instant arrays theta, v, a, tau_cmd, tau_applied, f, d, q_ref, v_ref,
    a_ref, each C-contiguous (its transpose is what abaInParallel takes)."""

    def __init__(self, s: _Setup) -> None:
        self.s, cfg, nB, nv = s, s.cfg, s.nB, s.nv
        plist = s.plist
        self.vector_space = s.robot.nq == nv
        self.groups = [_Group(plist[idx[0]].robot.model, idx, s.threads)
                       for idx in model_groups(plist)]
        self.models = [p.robot.model for p in plist]
        self.arm_data = {int(b): g.data for g in self.groups for b in g.idx}
        self.q_neutral = [pin.neutral(m) for m in self.models]
        self.W = np.zeros((10, nB, nv))
        self.TH, self.V, self.A, self.TC, self.TA, self.F, self.Dd, QR, VR, AR = self.W
        self.TH[...] = s.theta0
        self.V[...] = s.v_init
        self.Q = self.TH if self.vector_space else self.configs(self.TH)
        self.Q_init = self.Q.copy()  # where a diverged arm is parked
        self.absbuf = np.empty((2, nB, nv))
        self.U, self.TP = np.zeros((nB, nv)), np.zeros((nB, nv))  # TP: tau_{k-1}
        self.ref = ReferenceSample(QR, VR, AR)
        self.ref_rows = [ReferenceSample(QR[b], VR[b], AR[b]) for b in range(nB)]
        self.ref_one = new_sample(nv)
        self.exact = not any(p.sensors is not None for p in plist)
        if self.exact:  # the controller reads the state through read-only views
            self.MQ, self.MV = self.TH.view(), self.V.view()
            self.MQ.flags.writeable = self.MV.flags.writeable = False
        else:
            self.MQ, self.MV = np.zeros((nB, nv)), np.zeros((nB, nv))
        self.MA = np.zeros((nB, nv)) if s.acc_mode == "sensor" else None
        self.meas = Measurement(0.0, self.MQ, self.MV, self.MA)
        self.meas_rows = [Measurement(0.0, self.MQ[b], self.MV[b],
                                      None if self.MA is None else self.MA[b])
                          for b in range(nB)]
        self.sensors = {b: st for b, p in enumerate(plist) if (st := p.start_sensors(
            cfg.T, np.random.default_rng(s.seeds[b]), s.acc_mode == "sensor")) is not None}
        self.fric = _BatchFriction(plist, nv)
        self.dist_arms = [(b, p._disturbance_kernel) for b, p in enumerate(plist)
                          if p._disturbance_kernel is not None]
        lims = [p.tau_limit for p in plist]
        self.LIM = None if all(x is None for x in lims) else np.stack(
            [np.full(nv, np.inf) if x is None else x for x in lims])
        self.tmp = np.empty((nB, nv))
        # the interface (plant.Interface), arm by arm: its rules are the contract's
        self.iface = any(p.interface.active for p in plist)
        rates = [p.tau_rate_limit for p in plist]
        self.RATE = None if all(x is None for x in rates) else cfg.T * np.stack(
            [np.full(nv, np.inf) if x is None else x for x in rates])
        sched = [interface_schedule(p, cfg.n, cfg.T, s.seeds[b]) for b, p in enumerate(plist)]
        self.late = (None if all(lt is None for lt, _ in sched) else np.stack(
            [np.zeros(cfg.n + 1) if lt is None else lt for lt, _ in sched]))
        self.missed = (None if all(m is None for _, m in sched) else np.stack(
            [np.zeros(cfg.n + 1, dtype=bool) if m is None else m for _, m in sched]))
        self.drive_on = self.RATE is not None or self.missed is not None
        self.limited = np.zeros((cfg.n + 1, nB, nv), dtype=bool) if self.drive_on else None
        self.grav_arms = [b for b, p in enumerate(plist) if p.interface.drive_gravity]
        self.GR, self.GP = np.zeros((nB, nv)), np.zeros((nB, nv))  # g(q_k), g(q_{k-1})
        self.logbook = Log(cfg.n_rows, nv, (nB,), d_hat=True, order=_W_FIELDS,
                           layout="rows")
        self.rows = np.zeros(nB, dtype=np.int64)  # logged rows per arm
        self.active = np.ones(nB, dtype=bool)
        self.diverged_at: list[float | None] = [None] * nB
        self.messages = ["completed"] * nB
        self.steps_done = np.full(nB, cfg.n, dtype=np.int64)
        self.saturated = np.zeros(nB, dtype=np.int64)
        self.has_dh = all(hasattr(c, "disturbance_estimate") for c in s.clist)
        if s.ctrl_list is None:
            s.controllers.reset(s.theta0.copy(), s.v_init.copy())
        else:
            for b, c in enumerate(s.ctrl_list):
                c.reset(s.theta0[b].copy(), s.v_init[b].copy())

    def configs(self, THs: np.ndarray) -> np.ndarray:
        """Pinocchio's q (B, nq) of joint coordinates (B, nv)."""
        if self.vector_space:
            return THs
        return np.stack([pin.integrate(m, q0, th)
                         for m, q0, th in zip(self.models, self.q_neutral, THs, strict=True)])

    def check(self, k: int, t: float) -> bool:
        """1. divergence per arm (a diverged arm stops logging and is parked at its
        initial state); True when no arm is left."""
        cfg, ab = self.s.cfg, self.absbuf
        np.abs(self.W[:2], out=ab)
        if not (ab.max() <= min(cfg.q_bound, cfg.v_bound)):  # False for NaN
            bad = ~(np.isfinite(ab).all(axis=(0, 2)) & (ab[0].max(axis=1) <= cfg.q_bound)
                    & (ab[1].max(axis=1) <= cfg.v_bound)) & self.active
            for b in np.flatnonzero(bad).tolist():
                why = divergence(self.TH[b], self.V[b], cfg.q_bound, cfg.v_bound)
                if why:
                    self.active[b] = False
                    self.rows[b] = self.logbook.rows
                    self.diverged_at[b] = t
                    self.steps_done[b] = k
                    self.messages[b] = f"diverged at t = {t:.6g} s (step {k}): {why}"
            if not self.active.any():
                return True
        if not self.active.all():  # frozen arms: a harmless finite state
            dead = ~self.active
            self.Q[dead] = self.Q_init[dead]
            self.V[dead] = 0.0
            self.TH[dead] = self.s.theta0[dead]
        return False

    def measure(self, k: int, t: float) -> None:
        """2. the references, the sensors, friction, disturbances, the accelerometer."""
        s = self.s
        if s.shared_ref is not None:
            s.shared_ref.sample(t, self.ref_one)
            for dst, src in zip(self.W[7:], (self.ref_one.q, self.ref_one.v, self.ref_one.a),
                                strict=True):
                dst[...] = src
        else:
            for r, rr in zip(s.rlist, self.ref_rows, strict=True):
                r.sample(t, rr)
        self.meas.t = t
        for m in self.meas_rows:
            m.t = t
        if not self.exact:
            np.copyto(self.MQ, self.TH)
            np.copyto(self.MV, self.V)
        for b, sensor in self.sensors.items():  # the first reading is the reset's
            (sensor.read if k > 0 else sensor.reset)(self.TH[b], self.V[b], self.MQ[b],
                                                     self.MV[b])
        self.fric(self.V, self.F)
        for b, dk in self.dist_arms:
            dk(t, self.Dd[b])
        if self.grav_arms:  # the drive's own g(q_k); before the run g_{-1} = g(q_0)
            np.copyto(self.GP, self.GR)
            for b in self.grav_arms:
                self.GR[b] = drive_gravity(self.models[b], self.arm_data[b], self.Q[b])
            if k == 0:
                np.copyto(self.GP, self.GR)
        if self.MA is not None:
            np.subtract(self.TP, self.F, out=self.U)
            self.U += self.Dd
            if self.grav_arms:
                self.U += self.GP
            _aba_all(self.groups, s.threads, self.Q, self.V, self.U, self.MA)
            for b, sensor in self.sensors.items():
                sensor.read_acceleration(self.MA[b].copy(), self.MA[b])

    def control(self, k: int) -> None:
        """3-4. the controllers, the ideal loop, saturation, commit; a_k^+."""
        s, TC, TA = self.s, self.TC, self.TA
        if s.ctrl_list is None:
            out = s.controllers.step(self.meas, self.ref)
            if k == 0:
                _check_torque(out, (s.nB, s.nv), s.controllers)
            np.copyto(TC, out)
        else:
            for b, c in enumerate(s.ctrl_list):
                out = c.step(self.meas_rows[b], self.ref_rows[b])
                if k == 0:
                    _check_torque(out, (s.nv,), c)
                TC[b] = out
        if s.G is not None:
            TC[...] = _solve_ideal(self.models, self.arm_data, self.Q, self.V, s.G, TC,
                                   self.F, self.Dd)
        if self.LIM is None:
            np.copyto(TA, TC)
        else:
            np.clip(TC, -self.LIM, self.LIM, out=TA)
            if s.G is not None:
                self.saturated += (TA != TC).any(axis=1) & self.active
        if self.drive_on:  # the drive: a missed cycle holds, the rate limit clips
            assert self.limited is not None
            drive_torque(TA, self.TP, self.RATE,
                         None if self.missed is None else self.missed[:, k], self.limited[k])
        if s.ctrl_list is None:
            s.controllers.commit(TA)
        else:
            for b, c in enumerate(s.ctrl_list):
                c.commit(TA[b])
        np.subtract(TA, self.F, out=self.U)
        self.U += self.Dd
        if self.grav_arms:
            self.U += self.GR
        _aba_all(self.groups, s.threads, self.Q, self.V, self.U, self.A)

    def log(self, t: float) -> None:
        lb, r = self.logbook, self.logbook.rows
        lb.t[r] = t
        lb.block[r] = self.W  # one copy: the log's block has W's layout
        if self.has_dh and lb.d_hat is not None:
            ctrls = [self.s.controllers] if self.s.ctrl_list is None else self.s.ctrl_list
            for b, c in enumerate(ctrls):
                dh = c.disturbance_estimate
                if dh is not None:
                    lb.d_hat[r, slice(None) if self.s.ctrl_list is None else b] = dh
                    lb.seen[slice(None) if self.s.ctrl_list is None else b] = True
        lb.rows = r + 1

    def advance(self, t: float, k: int = 0) -> None:
        """5. the plant over [t_k, t_k+1): sub-steps of Euler or RK4, torque held (with
        jitter two segments per arm, :func:`~tddob.loop.contract.late_segments`)."""
        cfg = self.s.cfg
        tau = self.TA + self.GR if self.grav_arms else self.TA
        before = self.TP + self.GR if self.grav_arms else self.TP.copy()
        if self.MA is not None or self.iface:
            np.copyto(self.TP, self.TA)
        if self.late is None:
            self._integrate(self.A, tau, t, cfg.h)
            return
        late = self.late[:, k]
        h1, h2 = late_segments(cfg.T, cfg.substeps, late)
        ts = np.full(self.s.nB, t)
        a = _accel_all(self.groups, self.s.threads, self.Q, self.V, before, self.fric,
                       self.dist_arms, ts, self.F, self.Dd, self.U, self.A)
        self._integrate(a, before, ts, h1[:, None])
        a = _accel_all(self.groups, self.s.threads, self.Q, self.V, tau, self.fric,
                       self.dist_arms, ts + late, self.F, self.Dd, self.U, self.A)
        self._integrate(a, tau, ts + late, h2[:, None])

    def _integrate(self, a1: np.ndarray, tau: np.ndarray, t: Any, h: Any) -> None:
        """``substeps`` steps of h (a scalar, or (B, 1) per arm from times t (B,))."""
        cfg, s = self.s.cfg, self.s
        for j in range(cfg.substeps):
            tj = t + j * (h if np.ndim(h) == 0 else h[:, 0])
            if j > 0:
                _accel_all(self.groups, s.threads, self.Q, self.V, tau, self.fric,
                           self.dist_arms, tj, self.F, self.Dd, self.U, self.A)
            if cfg.integrator == "euler":
                np.multiply(self.A, h, out=self.tmp)
                self.V += self.tmp
                np.multiply(self.V, h, out=self.tmp)
                self.TH += self.tmp
            else:
                _rk4_all(self.groups, s.threads, self.configs, self.TH, self.V, self.A,
                         tau, self.fric, self.dist_arms, tj, h, self.F, self.Dd, self.U)
            if not self.vector_space:
                self.Q[...] = self.configs(self.TH)

    def results(self, wall: float) -> list[Result]:
        s, cfg, lb = self.s, self.s.cfg, self.logbook
        self.rows[self.active] = lb.rows
        versions = package_versions()
        specs = [spec_dict(c) for c in s.clist]
        common = cfg.metadata()  # shared by the arms (each Result copies its metadata)
        out = []
        for b in range(s.nB):
            rb = int(self.rows[b])
            run = {**common, "step": s.step, "seed": s.seeds[b],
                   "q0": s.theta0[b].tolist(),
                   "v0": s.v_init[b].tolist(),
                   "batch": {"index": b, "size": s.nB, "threads": s.threads}}
            spec = specs[b] if s.per_arm_specs else _arm_spec(specs[0], b, s.nB)
            instants = cfg.n + 1 if self.diverged_at[b] is None else int(self.steps_done[b])
            iface = interface_report(
                s.plist[b], None if self.limited is None else self.limited[:, b],
                None if self.missed is None else self.missed[b],
                None if self.late is None else self.late[b], instants, cfg.T,
                s.plist[b].robot.joint_names)
            out.append(finish(lb.arrays(rb, b), rb, s.plist[b].robot, s.plist[b], spec,
                              s.rlist[b], s.acc_mode, self.diverged_at[b], self.messages[b],
                              wall, int(self.steps_done[b]), int(self.saturated[b]), run,
                              path="batched", versions=versions,
                              controller_object=s.clist[b] if s.per_arm_specs else None,
                              interface=iface))
        return out


def _kernel_batch(s: _Setup) -> BatchResult:
    """The batch on the compiled kernel (:func:`tddob.loop.kernel.run_batch`): on two or
    more threads each arm's Result is made as soon as the arm is finished, while the
    kernel's threads run the others (the kernel's wall time, known at the end, is then
    written into every Result). BLAS on one thread throughout: an OpenBLAS thread woken by
    an analysis spins on a core that the kernel's threads need."""
    cfg = s.cfg
    versions = package_versions()
    common = cfg.metadata()  # what every arm's metadata shares (each arm gets its own copy)
    results: list[Any] = [None] * s.nB

    def done(b: int, logbook: Any, out: dict[str, Any], arm: Any, wall: float = 0.0,
             given: dict[str, Any] | None = None) -> None:
        run = {**common, "step": s.step, "seed": s.seeds[b],
               "q0": s.theta0[b].tolist(), "v0": s.v_init[b].tolist(),
               "batch": {"index": b, "size": s.nB, "threads": s.threads}}
        instants = cfg.n + 1 if out["diverged_at"] is None else out["steps_done"]
        results[b] = finish(
            logbook.arrays(logbook.rows), logbook.rows, s.plist[b].robot, s.plist[b],
            spec_dict(s.clist[b]), s.rlist[b], s.acc_mode, out["diverged_at"],
            out["message"], wall, out["steps_done"], out["saturated"], run,
            path="kernel", versions=versions, controller_object=s.clist[b],
            interface=arm.report(instants, s.plist[b]), given=given)

    with one_blas_thread():
        runs, wall = run_batch(s, done)
        given = _batch_given(s, runs, results)
        for b, (logbook, out, arm) in enumerate(runs):
            if results[b] is None:
                done(b, logbook, out, arm, wall, given.get(b))
            else:
                results[b].metadata["wall_time_s"] = wall
    return BatchResult(results, wall_time_s=wall, threads=s.threads,
                       groups=model_groups(s.plist))


def _batch_given(s: _Setup, runs: list[Any], results: list[Any]) -> dict[int, dict[str, Any]]:
    """What the Results of a kernel batch's completed arms (whole logs, the same instants)
    read of their rows, computed for the arms of each of the batch's log blocks at once
    (:func:`tddob.loop.outcome.batch_given`; per arm, keyed by its index): the pooled
    batch's arms (their Results made as they finish), a diverged arm and the other arms
    take their own path."""
    from tddob.judgment.verdict import fit_window

    blocks = batch_blocks([log for log, _, _ in runs])
    if not blocks:
        return {}
    done = [b for b, (log, out, _) in enumerate(runs) if results[b] is None
            and out["diverged_at"] is None and log.rows == s.cfg.n_rows]
    if not done:
        return {}
    t = runs[done[0]][0].t
    done = [b for b in done if np.array_equal(runs[b][0].t, t)]
    # arms whose references are equal logged the rows of one buffer (kernel._ref_key):
    # their fit window is found once
    known: dict[Any, int] = {}
    given: dict[int, dict[str, Any]] = {}
    for first, block in blocks:
        fields = {name: block[:, i] for i, name in enumerate(LOG_FIELDS) if name in _GIVEN}
        arms = [b - first for b in done if first <= b < first + block.shape[0]]
        if not arms:
            continue
        keys = [_ref_key(s.rlist[first + b]) for b in arms]
        for b, key in zip(arms, keys, strict=True):
            if key not in known:
                known[key] = fit_window(t, fields["v_ref"][b], fields["a_ref"][b])[0]
        got = batch_given({"t": t, **fields}, arms, np.array([known[key] for key in keys]))
        given.update({first + b: g for b, g in got.items()})
    return given


#: the fields batch_given reads
_GIVEN = ("theta", "v", "tau_cmd", "tau_applied", "q_ref", "v_ref", "a_ref")

#: the LOG_FIELDS in the order of _Batch.W
_W_FIELDS = ("theta", "v", "a", "tau_cmd", "tau_applied", "friction", "disturbance", "q_ref",
             "v_ref", "a_ref")


# --------------------------------------------------------------------- helpers
def _stacked(ctrl_list: list[Any] | None) -> LinearController | None:
    """The controllers of a list as one LinearController over their stacked laws, or None
    (a controller without a LinearLaw, or laws of different shapes)."""
    if ctrl_list is None or len(ctrl_list) < 2:
        return None
    laws = [law_of(c) for c in ctrl_list]
    if any(law is None for law in laws):
        return None
    law = stack_laws([law for law in laws if law is not None])
    return None if law is None else LinearController(None, law)


def _arm_spec(spec: dict[str, Any], b: int, nB: int) -> dict[str, Any]:
    """A batched controller's spec for arm b: per-arm fields (length-B lists) sliced."""
    out = dict(spec)
    Mh = out.get("Mhat")
    if isinstance(Mh, list) and len(Mh) == nB and Mh and isinstance(Mh[0], list) \
            and Mh[0] and isinstance(Mh[0][0], list):
        out["Mhat"] = Mh[b]
    out["batched"] = True
    return out


def _seeds(seeds: Any, nB: int) -> list[int]:
    if seeds is None:
        return [int(s) for s in np.random.SeedSequence().generate_state(nB)]
    if isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool):
        if seeds < 0:
            raise ConfigError(f"seeds: expected an integer >= 0, got {seeds}")
        return [int(s) for s in np.random.SeedSequence(int(seeds)).generate_state(nB)]
    try:
        out = [int(s) for s in seeds]
    except TypeError:
        raise ConfigError(f"seeds: expected None, an int or {nB} ints, got {seeds!r}") from None
    if len(out) != nB or any(s < 0 for s in out):
        raise ConfigError(f"seeds: expected {nB} integers >= 0, got {list(seeds)!r}")
    return out


def _initial(name: str, value: Any, nB: int, nv: int, default: list[np.ndarray]) -> np.ndarray:
    if value is None:
        return np.array(default, dtype=float).reshape(nB, nv)
    arr = val.finite_array(name, value)
    if arr.shape == (nv,):
        return np.tile(arr, (nB, 1))
    if arr.shape != (nB, nv):
        raise ShapeError(f"{name}: expected shape ({nv},) or ({nB}, {nv}), got {arr.shape}")
    return arr.astype(float, copy=True)


def _solve_ideal(models: list[Any], arm_data: dict[int, Any], Q: np.ndarray, V: np.ndarray,
                 G: np.ndarray, tau0: np.ndarray, F: np.ndarray, Dd: np.ndarray) -> np.ndarray:
    """tau = tau0 - G a with (M + G) a = tau0 - h - f + d, per arm (see solve_ideal_loop)."""
    out = np.empty_like(tau0)
    for b in range(Q.shape[0]):
        m, d = models[b], arm_data[b]
        M = pin.crba(m, d, Q[b])
        M = np.triu(M) + np.triu(M, 1).T
        hq = pin.nonLinearEffects(m, d, Q[b], V[b])
        _, out[b] = solve_ideal_loop(M, G[b] if G.ndim == 3 else G, tau0[b], hq, F[b], Dd[b])
    return out


class _BatchFriction:
    """f(v) for the batch: one vectorised evaluation when every arm's friction has the
    same form (hard sign or one smooth velocity, no Stribeck), else arm by arm."""

    def __init__(self, plants: Sequence[Plant], nv: int) -> None:
        kernels = [p._friction_kernel for p in plants]
        self.none = all(k is None for k in kernels)
        forms = {(None if k is None else (k.smooth, k.plain)) for k in kernels} - {None}
        self.vector = len(forms) <= 1 and all(k is None or k.plain for k in kernels)
        self.kernels = kernels
        if self.vector and not self.none:
            self.Fc = np.stack([np.zeros(nv) if k is None else k.Fc for k in kernels])
            self.Fv = np.stack([np.zeros(nv) if k is None else k.Fv for k in kernels])
            self.smooth = next(k.smooth for k in kernels if k is not None)
            self.tmp = np.empty((len(kernels), nv))

    def __call__(self, V: np.ndarray, out: np.ndarray) -> None:
        if self.none:
            return
        if self.vector:
            sign_or_tanh(V, self.smooth, out)  # the ops of plant._FrictionKernel
            out *= self.Fc
            np.multiply(V, self.Fv, out=self.tmp)
            out += self.tmp
            return
        for b, k in enumerate(self.kernels):
            if k is not None:
                k(V[b], out[b])


def _accel_all(groups: list[_Group], threads: int, Q: np.ndarray, V: np.ndarray,
               TA: np.ndarray, fric: _BatchFriction, dist_arms: list[Any], t: Any,
               F: np.ndarray, Dd: np.ndarray, U: np.ndarray, A: np.ndarray) -> np.ndarray:
    """A = ABA(Q, V, TA - f(V) + d(t)) (F, Dd, U are scratch, overwritten)."""
    fric(V, F)
    np.subtract(TA, F, out=U)
    if dist_arms:
        for b, dk in dist_arms:
            dk(t if np.ndim(t) == 0 else float(t[b]), Dd[b])
        U += Dd
    _aba_all(groups, threads, Q, V, U, A)
    return A


def _rk4_all(groups: list[_Group], threads: int, configs: Any, TH: np.ndarray,
             V: np.ndarray, A1: np.ndarray, TA: np.ndarray, fric: _BatchFriction,
             dist_arms: list[Any], t: Any, h: Any, F: np.ndarray, Dd: np.ndarray,
             U: np.ndarray) -> None:
    """One classic RK4 step for every arm, in place, in joint coordinates (the formulas
    of :meth:`tddob.loop.contract.Arm.advance`); t, h scalars or per arm ((B,), (B, 1))."""
    def acc(th: np.ndarray, v: np.ndarray, tt: Any) -> np.ndarray:
        return _accel_all(groups, threads, configs(th), v, TA, fric, dist_arms, tt, F, Dd, U,
                          np.empty_like(V))

    half = 0.5 * h
    ht = h if np.ndim(h) == 0 else h[:, 0]  # the step in time, per arm
    v1, a1 = V.copy(), A1.copy()
    v2 = v1 + half * a1
    a2 = acc(TH + half * v1, v2, t + 0.5 * ht)
    v3 = v1 + half * a2
    a3 = acc(TH + half * v2, v3, t + 0.5 * ht)
    v4 = v1 + h * a3
    a4 = acc(TH + h * v3, v4, t + ht)
    c = h / 6.0
    TH += c * (v1 + 2.0 * v2 + 2.0 * v3 + v4)
    V += c * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
