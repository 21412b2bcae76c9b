"""``tddob sweep``: run a parameter sweep into a resumable store, or summarise a store.

Examples::

    tddob sweep examples/sweep.toml --store out/sweep             # serial
    tddob sweep examples/sweep.toml --store out/sweep --workers 2  # process pool
    tddob sweep examples/sweep.toml --store out/sweep --scheduler tcp://host:8786
    tddob sweep examples/sweep.toml --store out/sweep --dask-local 2
    tddob sweep --summary out/sweep --out out/sweep-summary

Running the same command again skips the cases already in the store. The TOML format
is documented in docs/sweeps.md.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from tddob.errors import ConfigError


def register(sub: Any) -> None:
    p = sub.add_parser(
        "sweep", help="run a parameter sweep into a resumable Parquet store, or summarise one",
        description=(__doc__ or "").splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=_epilog())
    p.add_argument("config", nargs="?", help="the sweep's TOML file (docs/sweeps.md)")
    p.add_argument("--store", help="the store folder (created; resumed when it exists)")
    g = p.add_argument_group("execution (one of)")
    g.add_argument("--workers", type=int, default=None,
                   help="N > 1: a local process pool of N workers (default: serial)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a Dask scheduler address (tcp://host:8786): run on that cluster")
    g.add_argument("--dask-local", type=int, default=None, metavar="N",
                   help="start a Dask LocalCluster of N single-threaded worker processes "
                        "(its scratch space a temporary folder inside the store, removed at exit)")
    p.add_argument("--batch-size", type=int, default=None,
                   help="cases per task and per part file (overrides [sweep] batch_size)")
    p.add_argument("--dry-run", action="store_true",
                   help="list the cases (id and the varying parameters) without running")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    g = p.add_argument_group("summary")
    g.add_argument("--summary", metavar="STORE", default=None,
                   help="summarise this store (table, stability-region plots, agreement)")
    g.add_argument("--out", default=None,
                   help="folder for the summary files (default: STORE/summary)")
    g.add_argument("--x", default=None, help="plot x axis (default T)")
    g.add_argument("--y", default=None, help="plot y axis (default K)")
    g.add_argument("--sweep", default=None, help="summarise only this sweep (by name)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=run)


def _epilog() -> str:
    doc = __doc__ or ""
    return doc[doc.index("Examples"):] if "Examples" in doc else ""


def run(args: argparse.Namespace) -> int:
    if args.summary is not None:
        if args.config is not None:
            raise ConfigError("--summary: give a store only (no sweep file)")
        return _summary(args)
    if args.config is None:
        raise ConfigError("config: expected a sweep TOML file (or --summary STORE)")
    from dataclasses import replace

    from tddob import _validate as val
    from tddob.cli import emit_json
    from tddob.sweep import executor_for, load_sweep, run_sweep
    from tddob.sweep.cases import MAX_CASES
    from tddob.sweep.runner import MAX_WORKERS, scheduler_address

    # every option checked before the sweep file is read or anything starts
    if args.batch_size is not None:
        val.bounded_int("--batch-size", args.batch_size, MAX_CASES)
    for flag, value in (("--workers", args.workers), ("--dask-local", args.dask_local)):
        if value is not None:
            val.bounded_int(flag, value, MAX_WORKERS)
    if args.scheduler is not None:
        scheduler_address(args.scheduler)
    sweep = load_sweep(args.config)
    if args.batch_size is not None:
        sweep = replace(sweep, batch_size=args.batch_size, cases=sweep.cases)
    if args.dry_run:
        return _dry_run(sweep, args)
    if args.store is None:
        raise ConfigError("--store: required to run a sweep (the folder rows are written to)")
    with executor_for(workers=args.workers, scheduler=args.scheduler,
                      dask_local=args.dask_local, scratch=args.store) as ex:
        report = run_sweep(sweep, args.store, executor=ex,
                           progress=not args.no_progress and not args.json)
    if args.json:
        emit_json(report.to_dict())
    else:
        print(f"{report.name}: {report.n_cases} cases, {report.n_skipped} already in the store, "
              f"{report.n_run} run ({report.n_ok} ok, {report.n_unsettled} unsettled, "
              f"{report.n_diverged} diverged, {report.n_error} error) in "
              f"{report.wall_s:.1f} s -> {report.store}")
        if report.verdicts:
            print("  verdicts: " + ", ".join(f"{k} {n}" for k, n in
                                             sorted(report.verdicts.items())))
        for f in report.failures:
            print(f"  task failed (its cases run again next time): {f}", file=sys.stderr)
    return 0 if report.complete else 1


def _dry_run(sweep: Any, args: argparse.Namespace) -> int:
    from tddob.cli import emit_json

    rows = sweep.table()
    if args.json:
        emit_json({"sweep": sweep.to_dict(), "cases": rows})
    else:
        from tddob.metrics import to_markdown

        print(f"{sweep.name}: {len(sweep)} cases ({sweep.duplicates} duplicates dropped)")
        print(to_markdown(rows), end="")
    return 0


def _summary(args: argparse.Namespace) -> int:
    from pathlib import Path

    from tddob.cli import emit_json
    from tddob.sweep import summarise

    out = Path(args.out) if args.out else Path(args.summary) / "summary"
    s = summarise(args.summary, x=args.x, y=args.y, out=out, sweep=args.sweep)
    if args.json:
        emit_json(s.to_dict())
    else:
        print(f"{s.store}: {s.n_rows} rows {s.status}; plot axes x={s.x}, y={s.y}, "
              f"facets={s.facets or 'none'}")
        print(s.to_markdown(), end="")
        for key, path in {**s.files, **{f"plot{i}": p for i, p in enumerate(s.plots)}}.items():
            print(f"  {key}: {path}")
    return 0
