"""Parameter sweeps of closed loops: grids, a resumable Parquet store, any executor.

A sweep is a list of cases (:mod:`tddob.sweep.cases`: a grid, an explicit list, or
both, each case normalised and identified by a hash of its parameters), run in
batches grouped by robot (:mod:`tddob.sweep.runner`) on any
``concurrent.futures.Executor`` (serial, a process pool, Dask distributed), one row per
case written to a folder of Parquet parts (:mod:`tddob.sweep.store`), and summarised
against the linear analysis (:mod:`tddob.sweep.summary`). The TOML format is in
docs/sweeps.md; ``tddob sweep`` is the command line.

Nothing heavy is imported here: pyarrow, pandas, tqdm and distributed load when used.
"""

from __future__ import annotations

from tddob.sweep.cases import (
    ALIASES,
    CASE_KEYS,
    REFERENCE_KINDS,
    Sweep,
    canonical_json,
    case_id,
    expand,
    flatten_case,
    load_sweep,
    normalise_case,
)
from tddob.sweep.execute import build_case, predict, run_batch
from tddob.sweep.runner import (
    SerialExecutor,
    SweepReport,
    dask_executor,
    executor_for,
    make_batches,
    process_executor,
    run_sweep,
)
from tddob.sweep.store import SweepStore, read_store
from tddob.sweep.summary import SweepSummary, summarise

__all__ = [
    "ALIASES", "CASE_KEYS", "REFERENCE_KINDS", "Sweep", "canonical_json", "case_id", "expand",
    "flatten_case", "load_sweep", "normalise_case", "build_case", "predict", "run_batch",
    "SerialExecutor", "SweepReport", "dask_executor", "executor_for", "make_batches",
    "process_executor", "run_sweep", "SweepStore", "read_store", "SweepSummary", "summarise",
]
