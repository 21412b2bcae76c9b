"""A sweep summary of one large part: ``python benchmarks/summary_large.py [--rows N]``.

Issue 24's target: a 200,000-row part summarised in seconds. The store is made here (one
part of N synthetic rows over T x K x seed, statuses and predictions drawn with a seed),
then ``summarise(store, plots=False)`` is timed, and the cell table of a 1/10 sample is
timed twice in this one run: the vectorised code (:mod:`tddob.sweep.summary`) against
the row-by-row code it replaced (``tests/summary_oracle.py``), their ratio printed. The
store goes to a temporary folder, removed at the end.
"""

from __future__ import annotations

import argparse
import itertools
import random
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))


def make_store(path: Path, n: int, seed: int = 0) -> None:
    from tddob.sweep.store import SweepStore

    rng = random.Random(seed)
    Ts = [1e-3 * (1 + i) for i in range(50)]
    Ks = [0.5 * i for i in range(40)]
    seeds = range(max(1, n // (len(Ts) * len(Ks))))
    rows = []
    for i, (T, K, sd) in enumerate(itertools.product(Ts, Ks, seeds)):
        st = rng.choice(["ok", "ok", "diverged", "error"])
        rows.append({"case_id": f"{i:016x}", "sweep": "big", "robot": "two_link",
                     "controller": "stddob", "T": T, "params.K": K, "seed": sd,
                     "duration": 1.0, "status": st, "pred_stable": rng.random() < 0.6,
                     "pred_growth": rng.random() * 10, "verdict": "settling",
                     "rms_error[joint1]": rng.random() if st == "ok" else float("nan")})
    store = SweepStore(path)
    with store.writer():
        store.record_sweep({"name": "big", "axes": ["T", "params.K", "seed"], "case_ids": []})
        store.write_part(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=200_000)
    args = ap.parse_args()
    import summary_oracle as oracle
    from tddob.sweep import read_store, summarise
    from tddob.sweep import summary as S

    with tempfile.TemporaryDirectory() as tmp:
        store = Path(tmp) / "store"
        make_store(store, args.rows)
        t0 = time.perf_counter()
        s = summarise(store, plots=False)
        t_sum = time.perf_counter() - t0
        print(f"summarise: {s.n_rows} rows, {len(s.table)} cells in {t_sum:.2f} s")
        df = read_store(store).iloc[: max(1, args.rows // 10)]
        keys = ["T", "params.K"]
        t0 = time.perf_counter()
        S._cell_rows(df, keys)
        fast = time.perf_counter() - t0
        t0 = time.perf_counter()
        oracle._cell_rows(df, keys)
        slow = time.perf_counter() - t0
        print(f"cell table of {len(df)} rows: vectorised {fast:.3f} s, row by row "
              f"{slow:.3f} s, ratio {slow / fast:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
