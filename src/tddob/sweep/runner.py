"""Running a sweep: batches of cases handed to any ``concurrent.futures.Executor``.

The cases not yet in the store are grouped by robot (and payload: one plant arm per
batch, what a batched rollout needs), cut into batches of ``sweep.batch_size`` in sweep
order, and submitted as :func:`tddob.sweep.execute.run_batch` tasks. Finished batches
come back to this process, which writes each as one part of the store (so workers
never touch the store, and a remote Dask cluster needs no shared file system).

Executors: :class:`SerialExecutor` (the default: in this process, one batch at a
time), a ``ProcessPoolExecutor`` (:func:`process_executor`), or Dask distributed
(:func:`dask_executor`: ``distributed.Client(...).get_executor()``). Any other
``concurrent.futures.Executor`` works too. A task that fails as a whole (a worker
process that died, a lost connection) writes nothing: its cases are counted in
``not_run`` and run again by the next invocation.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging
import os
import re
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tddob.errors import ConfigError, DependencyMissingError
from tddob.sweep.cases import Sweep, canonical_json
from tddob.sweep.execute import _message, run_batch
from tddob.sweep.store import SweepStore

__all__ = ["SerialExecutor", "SweepReport", "run_sweep", "make_batches", "process_executor",
           "dask_executor", "executor_for", "scheduler_address", "MAX_WORKERS"]


class SerialExecutor(cf.Executor):
    """Runs each submitted call at once, in the calling thread (the default executor)."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> cf.Future[Any]:
        f: cf.Future[Any] = cf.Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except BaseException as e:  # noqa: B036 - the future carries it, as a pool's would
            if isinstance(e, KeyboardInterrupt):
                raise
            f.set_exception(e)
        return f


@dataclass(frozen=True)
class SweepReport:
    """What one :func:`run_sweep` call did.

    Attributes:
        name: the sweep.  store: the store folder.
        n_cases: cases in the sweep.  n_skipped: already in the store (not run again).
        n_run: rows written now.  n_ok / n_diverged / n_error: their statuses (ok: the
            verdict settles); n_unsettled: ran to the end with another verdict.
        verdicts: rows written now per verdict kind.
        n_not_run: cases of tasks that failed as a whole (run again next time).
        parts: part files written.  wall_s: seconds.
        failures: one message per failed task.
    """

    name: str
    store: str
    n_cases: int
    n_skipped: int
    n_run: int
    n_ok: int
    n_diverged: int
    n_error: int
    n_not_run: int
    parts: int
    wall_s: float
    failures: list[str] = field(default_factory=list)
    n_unsettled: int = 0
    verdicts: dict[str, int] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        """Every case of the sweep has a row."""
        return self.n_skipped + self.n_run == self.n_cases

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in (
            "name", "store", "n_cases", "n_skipped", "n_run", "n_ok", "n_unsettled",
            "n_diverged", "n_error", "n_not_run", "parts", "wall_s", "failures", "verdicts")
        } | {"complete": self.complete}


def make_batches(sweep: Sweep, todo: set[str] | None = None) -> list[list[int]]:
    """Case indices per batch: grouped by (robot, payload), in sweep order, <= batch_size."""
    groups: dict[str, list[int]] = {}
    for i, (case, cid) in enumerate(zip(sweep.cases, sweep.ids, strict=True)):
        if todo is not None and cid not in todo:
            continue
        key = canonical_json([case["robot"], case["payload"]])
        groups.setdefault(key, []).append(i)
    batches = []
    for idx in groups.values():
        for s in range(0, len(idx), sweep.batch_size):
            batches.append(idx[s:s + sweep.batch_size])
    batches.sort(key=lambda b: b[0])
    return batches


def _workers(executor: cf.Executor) -> int | None:
    n = getattr(executor, "_max_workers", None)
    if isinstance(n, int):
        return n
    client = getattr(executor, "_client", None)
    if client is not None:
        with contextlib.suppress(Exception):
            return int(sum(client.nthreads().values())) or None
    return None


def run_sweep(sweep: Sweep, store: str | Path | SweepStore, *,
              executor: cf.Executor | None = None, progress: bool = True,
              max_in_flight: int | None = None) -> SweepReport:
    """Run the cases of ``sweep`` that ``store`` does not hold yet.

    Args:
        sweep: from :func:`tddob.sweep.load_sweep` or :class:`~tddob.sweep.Sweep`.
        store: the store folder (created if needed) or a :class:`SweepStore`.
        executor: any ``concurrent.futures.Executor``; None runs serially here.
        progress: a tqdm bar (cases, with ETA) on stderr.
        max_in_flight: batches submitted but not finished at once (default: 1 serially,
            else 4 per worker, or 64 when the worker count is unknown).

    Returns:
        A :class:`SweepReport`. Case failures are rows, not exceptions.

    Raises:
        ConfigError: the store is locked by another sweep, or unreadable.
    """
    if not isinstance(sweep, Sweep):
        raise ConfigError(f"sweep: expected a Sweep, got {type(sweep).__name__}")
    st = store if isinstance(store, SweepStore) else SweepStore(store)
    serial = executor is None
    ex: cf.Executor = SerialExecutor() if executor is None else executor
    if max_in_flight is None:
        n = _workers(ex)
        max_in_flight = 1 if serial else (4 * n if n else 64)
    elif isinstance(max_in_flight, bool) or not isinstance(max_in_flight, int) \
            or max_in_flight < 1:
        raise ConfigError(f"max_in_flight: expected an integer >= 1, got {max_in_flight!r}")
    t_start = time.perf_counter()
    counts = {"ok": 0, "unsettled": 0, "diverged": 0, "error": 0}
    verdicts: dict[str, int] = {}
    failures: list[str] = []
    not_run = parts = 0
    with st.writer():
        done = st.done_ids()
        info = sweep.to_dict()
        info["case_ids"] = list(sweep.ids)
        st.record_sweep(info)
        todo = {cid for cid in sweep.ids if cid not in done}
        skipped = len(sweep) - len(todo)
        queue = make_batches(sweep, todo)
        from tddob.io import tqdm_class

        tqdm = tqdm_class()

        bar = tqdm(total=len(sweep), initial=skipped, unit="case", desc=sweep.name,
                   disable=not progress, file=sys.stderr, mininterval=0.5, smoothing=0.1)
        pending: dict[cf.Future[Any], list[int]] = {}
        try:
            queue.reverse()  # pop() from the end = sweep order
            while queue or pending:
                while queue and len(pending) < max_in_flight:
                    batch = queue.pop()
                    fut = ex.submit(run_batch, [sweep.cases[i] for i in batch],
                                    [sweep.ids[i] for i in batch], batch, sweep=sweep.name,
                                    analysis=sweep.analysis, batched=sweep.batched)
                    pending[fut] = batch
                finished, _ = cf.wait(list(pending), return_when=cf.FIRST_COMPLETED)
                for fut in sorted(finished, key=lambda f: pending[f][0]):
                    batch = pending.pop(fut)
                    exc = fut.exception()
                    if exc is not None:
                        not_run += len(batch)
                        failures.append(f"cases {[sweep.ids[i] for i in batch]}: "
                                        f"{_message(exc)}")
                    else:
                        rows = fut.result()
                        st.write_part(rows)
                        parts += 1
                        for r in rows:
                            counts[r["status"]] = counts.get(r["status"], 0) + 1
                            if isinstance(r.get("verdict"), str):
                                verdicts[r["verdict"]] = verdicts.get(r["verdict"], 0) + 1
                    bar.update(len(batch))
                    bar.set_postfix(diverged=counts["diverged"], error=counts["error"],
                                    refresh=False)
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise
        finally:
            bar.close()
    n_run = sum(counts.values())
    return SweepReport(name=sweep.name, store=str(st.path), n_cases=len(sweep),
                       n_skipped=skipped, n_run=n_run, n_ok=counts["ok"],
                       n_diverged=counts["diverged"], n_error=counts["error"],
                       n_not_run=not_run, parts=parts,
                       wall_s=time.perf_counter() - t_start, failures=failures,
                       n_unsettled=counts["unsettled"], verdicts=verdicts)


# ----------------------------------------------------------------------- executors
def _die_with_parent(parent: int) -> None:
    """Worker initializer: end this process when ``parent`` dies, even by SIGKILL.

    Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` (the kernel kills the worker when the
    process that spawned it exits). Elsewhere, and as a backstop, a daemon thread polls
    ``os.getppid()`` once a second. Once the workers are gone the resource tracker,
    whose pipe they held, sees EOF and exits too.
    """
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent:  # it died before the prctl: nobody will collect us
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="tddob-parent-watch", daemon=True).start()


def process_executor(workers: int) -> cf.ProcessPoolExecutor:
    """A process pool of ``workers`` processes (spawned: no fork of a threaded parent).

    The workers die with this process (see :func:`_die_with_parent`): a ``kill -9`` of
    a sweep leaves no orphan computing on.
    """
    import multiprocessing

    from tddob import _validate as val

    workers = val.bounded_int("workers", workers, MAX_WORKERS)
    return cf.ProcessPoolExecutor(max_workers=workers,
                                  mp_context=multiprocessing.get_context("spawn"),
                                  initializer=_die_with_parent, initargs=(os.getpid(),))


@contextlib.contextmanager
def dask_executor(address: str | None = None, *, n_workers: int | None = None,
                  **cluster_kwargs: Any) -> Iterator[cf.Executor]:
    """A Dask distributed executor (``client.get_executor(pure=False)``), closed on exit.

    Args:
        address: a scheduler address (``tcp://host:8786``); None starts a
            ``distributed.LocalCluster`` of ``n_workers`` single-threaded worker
            processes for the duration of the block, with no dashboard: distributed
            starts its HTTP server even for ``dashboard_address=None`` (on
            127.0.0.1:8787, dask/distributed#7207), so here it gets no routes at all, an
            ephemeral loopback port, and ``dashboard=False``.
        cluster_kwargs: more LocalCluster arguments.

    Raises:
        DependencyMissingError: distributed is not installed (the ``dask`` extra).
    """
    try:
        import distributed
    except ImportError as e:
        raise DependencyMissingError("Dask execution needs distributed "
                                     "(pip install 'tddob[dask]')") from e
    with contextlib.ExitStack() as stack:
        if address is None:
            import dask

            if n_workers is not None:
                from tddob import _validate as val

                n_workers = val.bounded_int("n_workers", n_workers, MAX_WORKERS)
            kw: dict[str, Any] = {"n_workers": n_workers or 2, "threads_per_worker": 1,
                                  "processes": True, "dashboard_address": "127.0.0.1:0",
                                  "scheduler_kwargs": {"dashboard": False},
                                  "silence_logs": logging.WARNING}
            kw.update(cluster_kwargs)
            if "dashboard_address" not in cluster_kwargs:  # nothing served unless asked
                stack.enter_context(dask.config.set({"distributed.scheduler.http.routes": [],
                                                     "distributed.worker.http.routes": []}))
            cluster = stack.enter_context(distributed.LocalCluster(**kw))
            client = stack.enter_context(distributed.Client(cluster))
        else:
            client = stack.enter_context(distributed.Client(address))
        yield client.get_executor(pure=False)


#: the most local worker processes (--workers, --dask-local) one sweep starts
MAX_WORKERS = 256
_ADDRESS = re.compile(r"^(?:(?P<scheme>tcp|tls|ws|wss|ucx)://)?"
                      r"(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]{0,252}))"
                      r":(?P<port>[0-9]{1,5})$")


def scheduler_address(address: Any) -> str:
    """A Dask scheduler address ``[tcp|tls|ws|wss|ucx://]HOST:PORT`` (port 1-65535), or a
    one-line ConfigError; checked before distributed is asked to connect."""
    m = _ADDRESS.match(address) if isinstance(address, str) else None
    if m is None or not 1 <= int(m.group("port")) <= 65535:
        from tddob._input import short

        raise ConfigError(f"--scheduler: expected a Dask scheduler address such as "
                          f"tcp://host:8786 (scheme tcp, tls, ws, wss or ucx; port 1-65535), "
                          f"got {short(address)}")
    return address if m.group("scheme") else f"tcp://{address}"


@contextlib.contextmanager
def executor_for(*, workers: int | None = None, scheduler: str | None = None,
                 dask_local: int | None = None, scratch: str | Path | None = None
                 ) -> Iterator[cf.Executor | None]:
    """The executor the CLI options ask for (None: serial), shut down on exit.

    Every option is checked before anything starts: ``workers`` and ``dask_local`` are
    integers in [1, MAX_WORKERS], ``scheduler`` an address (:func:`scheduler_address`).

    Args:
        scratch: the folder in which a local Dask cluster's scratch space is made (a
            hidden temporary folder inside it, removed on exit); None: the system's
            temporary folder, removed on exit too.
    """
    from tddob import _validate as val

    if workers is not None:
        workers = val.bounded_int("--workers", workers, MAX_WORKERS)
    if dask_local is not None:
        dask_local = val.bounded_int("--dask-local", dask_local, MAX_WORKERS)
    if scheduler is not None:
        scheduler = scheduler_address(scheduler)
    chosen = [x for x in (workers is not None and workers > 1, scheduler, dask_local) if x]
    if len(chosen) > 1:
        raise ConfigError("executor: give one of --workers N (> 1), --scheduler, --dask-local")
    if scheduler is not None:
        with dask_executor(scheduler) as ex:
            yield ex
        return
    if dask_local is not None:
        import shutil
        import tempfile

        if scratch is not None:
            Path(scratch).mkdir(parents=True, exist_ok=True)
        tmp = tempfile.mkdtemp(prefix=".dask-scratch-", dir=scratch)
        try:
            with dask_executor(None, n_workers=dask_local, local_directory=tmp) as ex:
                yield ex
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return
    if workers is not None and workers > 1:
        with process_executor(workers) as pool:
            yield pool
        return
    yield None
