"""Summaries of a sweep store: a table per grid cell, stability-region plots, agreement.

Simulation outcome of a row: its verdict (:mod:`tddob.judgment.verdict`). A row is ``ok``
only when its verdict settles (error and torque); the table counts every verdict kind.
The run's evidence of a stable loop is ``verdict_stable`` (settling, oscillating, or a
chatter that never reaches the torque limit); ``undetermined`` rows, and rows with
status ``error``, have no outcome. Without a verdict column (old stores): ``ok`` is
stable, ``diverged`` unstable. Prediction: ``pred_stable`` from
:func:`tddob.sweep.execute.predict` (the exact discrete linearised loop about the
start and the goal). The *agreement rate* is the fraction of rows with both in which
they agree.

A finite simulation cannot show a slow instability: a loop predicted to grow at g
[1/s] over a run of ``duration`` seconds grows by exp(g duration), and hitting the
bounds from a small excitation takes a factor of about 1e4. So the summary also gives
the agreement over the *decisive* rows: those predicted stable, and those predicted
unstable with g duration >= ln(1e4) (a heuristic threshold; the slow ones are counted
separately as ``slow_unstable``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tddob.errors import ConfigError
from tddob.judgment.verdict import KINDS
from tddob.sweep.cases import ALIASES, CASE_KEYS
from tddob.sweep.store import SweepStore, read_store

__all__ = ["SweepSummary", "summarise", "DECISIVE_GROWTH"]

#: ln of the amplification a predicted instability needs within the run to count as decisive
DECISIVE_GROWTH = math.log(1e4)
_AGGREGATED = ("seed",)  # averaged over in a cell, never a facet


@dataclass(frozen=True)
class SweepSummary:
    """The summary of a store (see the module docstring).

    Attributes:
        store: the folder.  n_rows: rows summarised.  status: rows per status.
        x, y: the plot axes (column names; y may be None).  facets: other varying
            parameters (one panel per combination).
        table: one dict per (facets, x, y) cell: n, ok (the verdict settles), unsettled,
            diverged, error, success_rate (ok over the simulated rows), pred_stable_rate,
            agreement, the count of every verdict kind (tddob.judgment.verdict.KINDS), mean
            rms_error per joint over the ok rows.
        agreement: rate, n, the confusion counts, the same over the decisive rows, and
            ``by_verdict``: per verdict kind its rows, those predicted stable, agreement.
        plots: files written.
    """

    store: str
    n_rows: int
    status: dict[str, int]
    x: str | None
    y: str | None
    facets: list[str]
    table: list[dict[str, Any]]
    agreement: dict[str, Any]
    plots: list[str] = field(default_factory=list)
    files: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"store": self.store, "n_rows": self.n_rows, "status": self.status, "x": self.x,
                "y": self.y, "facets": self.facets, "agreement": self.agreement,
                "table": self.table, "plots": self.plots, "files": self.files}

    def to_markdown(self) -> str:
        """The cell table as GitHub markdown, then the agreement in one line."""
        from tddob.metrics import to_markdown

        a = self.agreement
        lines = [to_markdown(self.table).rstrip("\n"), ""]
        if a["n"]:
            lines.append(f"agreement analysis vs simulation: {a['rate']:.1%} of {a['n']} rows; "
                         f"decisive rows: {_pct(a['decisive_rate'])} of {a['decisive_n']} "
                         f"({a['slow_unstable']} predicted unstable too slowly to show)")
            for kind, b in (a.get("by_verdict") or {}).items():
                lines.append(f"  {kind}: {b['n']} rows, {b['pred_stable']} predicted stable, "
                             f"agreement {b['agree']:.0%}")
        else:
            lines.append("agreement: no row has both a prediction and a simulation outcome")
        return "\n".join(lines) + "\n"


def _pct(x: Any) -> str:
    return "n/a" if x is None else f"{x:.1%}"


def _param_columns(df: Any) -> list[str]:
    roots = set(CASE_KEYS)
    return [c for c in df.columns if c.split(".")[0] in roots]


def _codes(df: Any, col: str) -> tuple[Any, list[Any]]:
    """(an int code per row, the value of each code in :func:`_sort_key` order): rows
    with the same JSON value share a code (1 and 1.0 do not; NaN and None do). Vectorised:
    only the distinct values are looked at one by one."""
    import numpy as np
    import pandas as pd

    raw, uniques = pd.factorize(df[col], use_na_sentinel=True)
    values = [_native(v) for v in uniques]
    keys = [json.dumps(v, default=str) for v in values]
    canon: dict[str, Any] = {}
    for k, v in zip(keys, values, strict=True):
        canon.setdefault(k, v)
    if (raw < 0).any():
        canon.setdefault("null", None)
    order = sorted(canon, key=lambda k: _sort_key(canon[k]))
    rank = {k: r for r, k in enumerate(order)}
    remap = np.array([rank[k] for k in keys] + [rank.get("null", 0)], dtype=np.int64)
    return remap[raw], [canon[k] for k in order]  # raw = -1 (NaN) picks the last entry


def _native(v: Any) -> Any:
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):
        v = v.item()
    return None if _isnan(v) else v


def _varying(df: Any, cols: Sequence[str]) -> list[str]:
    return [c for c in cols if len(_codes(df, c)[1]) > 1]


def _independent(df: Any, cols: Sequence[str]) -> list[str]:
    """Drop columns in one-to-one correspondence with an earlier one (params.D with
    controller when only one controller has a D): they would repeat the same facet."""
    import numpy as np

    kept: list[str] = []
    codes = {c: _codes(df, c)[0] for c in cols}

    def function(a: Any, b: Any) -> bool:  # each value of a goes with one value of b
        pairs = a * (int(b.max(initial=0)) + 1) + b
        return len(np.unique(pairs)) == len(np.unique(a))

    for c in cols:
        if not any(function(codes[k], codes[c]) and function(codes[c], codes[k]) for k in kept):
            kept.append(c)
    return kept


def _isnan(v: Any) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def _sort_key(v: Any) -> tuple[int, Any]:
    if _isnan(v):
        return (2, "")
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return (0, float(v))
    return (1, str(v))


@dataclass(frozen=True)
class _Outcomes:
    """Per-row arrays of a store's rows (the one place that reads status and prediction)."""

    ok: Any  # ran to the end and its verdict settles
    diverged: Any
    error: Any
    has_pred: Any  # pred_stable is a bool
    pred: Any  # pred_stable (False where there is none)
    growth: Any
    duration: Any
    unsettled: Any  # ran to the end with another verdict
    held: Any  # the run's evidence of a stable loop (verdict_stable; ok for old stores)
    verdict: Any  # the verdict kinds (None for old stores)

    @property
    def simulated(self) -> Any:
        return self.ok | self.diverged | self.unsettled

    @property
    def decided(self) -> Any:
        """Simulated with an outcome (an undetermined verdict has none)."""
        if self.verdict is None:
            return self.simulated
        return self.simulated & (self.verdict != "undetermined")


def _outcomes(df: Any) -> _Outcomes:
    import numpy as np

    st = df["status"].to_numpy(dtype=object)
    n = len(df)
    if "pred_stable" in df.columns:
        ps = df["pred_stable"].to_numpy(dtype=object)
        has = np.fromiter((isinstance(v, (bool, np.bool_)) for v in ps), dtype=bool, count=n)
        pred = np.zeros(n, dtype=bool)
        pred[has] = ps[has].astype(bool)
    else:
        has, pred = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)

    def floats(col: str) -> Any:
        if col not in df.columns:
            return np.full(n, np.nan)
        return np.asarray(df[col].astype(float).to_numpy(), dtype=float)

    ok = st == "ok"
    verdict = df["verdict"].to_numpy(dtype=object) if "verdict" in df.columns else None
    if "verdict_stable" in df.columns:
        vs = df["verdict_stable"].to_numpy(dtype=object)
        held = np.fromiter((bool(v) if isinstance(v, (bool, np.bool_)) else False
                            for v in vs), dtype=bool, count=n)
    else:
        held = ok
    return _Outcomes(ok, st == "diverged", st == "error", has, pred,
                     floats("pred_growth"), floats("duration"), st == "unsettled", held,
                     verdict)


def _agreement(df: Any, o: _Outcomes | None = None) -> dict[str, Any]:
    import numpy as np

    o = _outcomes(df) if o is None else o
    has = o.decided & o.has_pred
    n = int(has.sum())
    out: dict[str, Any] = {"n": n, "rate": None, "decisive_n": 0, "decisive_rate": None,
                           "slow_unstable": 0, "decisive_growth": DECISIVE_GROWTH,
                           "confusion": {}}
    if n == 0:
        return out
    pred, sim = o.pred[has], o.held[has]
    agree = pred == sim
    if o.verdict is not None:  # agreement per verdict kind
        kinds = o.verdict[has].astype(str)
        out["by_verdict"] = {k: {"n": int(np.sum(kinds == k)),
                                 "pred_stable": int(np.sum(pred[kinds == k])),
                                 "agree": float(np.mean(agree[kinds == k]))}
                             for k in sorted(set(kinds))}
    out["rate"] = float(np.mean(agree))
    out["confusion"] = {
        "pred_stable_sim_stable": int(np.sum(pred & sim)),
        "pred_stable_sim_diverged": int(np.sum(pred & ~sim)),
        "pred_unstable_sim_stable": int(np.sum(~pred & sim)),
        "pred_unstable_sim_diverged": int(np.sum(~pred & ~sim)),
    }
    with np.errstate(invalid="ignore"):
        decisive = pred | (o.growth[has] * o.duration[has] >= DECISIVE_GROWTH)
    out["decisive_n"] = int(np.sum(decisive))
    out["decisive_rate"] = float(np.mean(agree[decisive])) if decisive.any() else None
    out["slow_unstable"] = int(np.sum(~decisive))
    return out


def _groups(df: Any, keys: Sequence[str]) -> tuple[Any, list[tuple[Any, ...]]]:
    """(a group id per row, each group's key values), groups in the keys' sort order."""
    import numpy as np

    if not keys:
        return np.zeros(len(df), dtype=np.int64), [()]
    coded = [_codes(df, c) for c in keys]
    stacked = np.stack([c for c, _ in coded], axis=1)
    uniq, gid = np.unique(stacked, axis=0, return_inverse=True)  # lexicographic = sort order
    values = [tuple(coded[j][1][int(u[j])] for j in range(len(keys))) for u in uniq]
    return gid.reshape(-1), values


def _cell_rows(df: Any, keys: list[str]) -> list[dict[str, Any]]:
    """One row per cell (vectorised: per-group sums by ``np.bincount``)."""
    import numpy as np

    metric_cols = sorted(c for c in df.columns if c.startswith("rms_error["))
    gid, values = _groups(df, keys)
    G = len(values)
    o = _outcomes(df)

    def count(mask: Any) -> Any:
        return np.bincount(gid, weights=mask.astype(float), minlength=G)

    def ratio(num: Any, den: Any) -> list[float]:
        return [float(a / b) if b else math.nan for a, b in zip(num, den, strict=True)]

    n, n_ok, n_div, n_err = count(np.ones(len(df), bool)), count(o.ok), count(o.diverged), \
        count(o.error)
    n_un = count(o.unsettled)
    has = o.decided & o.has_pred
    pred_rate = ratio(count(o.has_pred & o.pred), count(o.has_pred))
    agreement = ratio(count(has & (o.pred == o.held)), count(has))
    kinds = {k: count(o.verdict == k) for k in KINDS} if o.verdict is not None else None
    means = {}
    for c in metric_cols:
        v = np.asarray(df[c].astype(float).to_numpy(), dtype=float)
        use = o.ok & ~np.isnan(v)
        means[c] = ratio(np.bincount(gid, weights=np.where(use, v, 0.0), minlength=G),
                         count(use))
    rows = []
    for g in range(G):
        row: dict[str, Any] = dict(zip(keys, values[g], strict=True))
        ok, div, un = int(n_ok[g]), int(n_div[g]), int(n_un[g])
        row.update({"n": int(n[g]), "ok": ok, "unsettled": un, "diverged": div,
                    "error": int(n_err[g]),
                    "success_rate": ok / (ok + div + un) if ok + div + un else math.nan,
                    "pred_stable_rate": pred_rate[g], "agreement": agreement[g]})
        if kinds is not None:  # every verdict kind, counted
            for k, c in kinds.items():
                row[k] = int(c[g])
        for c in metric_cols:
            row[f"mean {c}"] = means[c][g]
        rows.append(row)
    return rows


def _choose_axes(axes: Sequence[str], varying: Sequence[str], x: str | None,
                 y: str | None) -> tuple[str | None, str | None]:
    x = ALIASES.get(x, x) if x else None
    y = ALIASES.get(y, y) if y else None
    if x is not None and x not in varying:
        raise ConfigError(f"x: {x!r} does not vary in the store; varying: "
                          f"{', '.join(varying) or 'nothing'}")
    if y is not None and y not in varying:
        raise ConfigError(f"y: {y!r} does not vary in the store; varying: "
                          f"{', '.join(varying) or 'nothing'}")
    if x is None:
        cand = [a for a in axes if a in varying and a != y] or [v for v in varying if v != y]
        prefer = [c for c in ("T",) if c in cand]
        x = (prefer or cand)[0] if prefer or cand else None
    if y is None:
        cand = [a for a in axes if a in varying and a != x] or [v for v in varying if v != x]
        prefer = [c for c in ("params.K",) if c in cand]
        y = (prefer or cand)[0] if prefer or cand else None
    return x, y


def summarise(store: str | Path, *, x: str | None = None, y: str | None = None,
              out: str | Path | None = None, sweep: str | None = None,
              plots: bool = True) -> SweepSummary:
    """Summarise a store: cell table, agreement, and (with ``out``) files and plots.

    Args:
        store: the store folder.
        x, y: plot axes (column names or ``K`` / ``D``); default: the sweep's grid axes,
            T on x and K on y when they are axes.
        out: a folder for summary.md, summary.csv, summary.json and the PNG plots;
            None writes nothing.
        sweep: only the cases of this sweep (by name, from the manifest); default all.
        plots: draw the stability-region plots (needs ``out``).

    Raises:
        ConfigError: not a store, an unknown sweep, or an axis that does not vary.
    """
    st = SweepStore(store)
    df = read_store(store)
    manifest = st.manifest()
    sweeps = manifest.get("sweeps", [])
    if sweep is not None:
        match = [s for s in sweeps if s.get("name") == sweep]
        if not match:
            raise ConfigError(f"sweep: no sweep {sweep!r} in the store; sweeps: "
                              f"{', '.join(s.get('name', '?') for s in sweeps) or 'none'}")
        df = df[df["case_id"].isin(set(match[-1].get("case_ids", [])))]
    axes = list(sweeps[-1].get("axes", [])) if sweeps else []
    if len(df) == 0:
        return SweepSummary(str(st.path), 0, {}, None, None, [], [], _agreement(_empty(df)))
    params = _param_columns(df)
    varying = _varying(df, params)
    xa, ya = _choose_axes(axes, varying, x, y)
    first = [c for c in (xa, ya) if c is not None]
    order = first + [a for a in axes if a in varying and a not in first] + \
        [c for c in varying if c not in first and c not in axes]
    facets = [c for c in _independent(df, order) if c not in first and c not in _AGGREGATED]
    keys = facets + [c for c in (xa, ya) if c is not None]
    table = _cell_rows(df, keys)
    status = {k: int(v) for k, v in df["status"].value_counts().items()}
    summ = SweepSummary(str(st.path), len(df), status, xa, ya, facets, table, _agreement(df))
    if out is None:
        return summ
    from tddob import metrics
    from tddob.io import json_ready, write_json, write_text

    outp = Path(out)
    files = {"markdown": str(write_text(outp / "summary.md", summ.to_markdown())),
             "csv": str(metrics.write_csv(outp / "summary.csv", table))}
    written = []
    if plots and xa is not None:
        written.append(str(plot_regions(df, xa, ya, facets, outp / "stability_regions.png",
                                        agreement=summ.agreement)))
    files["json"] = str(outp / "summary.json")
    summ = SweepSummary(summ.store, summ.n_rows, summ.status, xa, ya, facets, table,
                        summ.agreement, written, files)
    write_json(outp / "summary.json", json_ready(summ.to_dict()))
    return summ


def _empty(df: Any) -> Any:
    import pandas as pd

    return pd.DataFrame({"status": pd.Series([], dtype=object)})


def _label(col: str) -> str:
    unit = {"T": " [s]", "duration": " [s]", "params.D": " [N m s/rad]", "payload.mass": " [kg]"}
    return col + unit.get(col, "")


def plot_regions(df: Any, x: str, y: str | None, facets: Sequence[str], path: str | Path, *,
                 agreement: dict[str, Any] | None = None) -> Path:
    """Success over (x, y), one panel per facet combination, prediction overlaid.

    Cell colour: the fraction of the cell's simulated rows that ran to the end (1 green,
    0 red; grey: only errors). Marker: the analysis prediction ("o" stable, "x"
    unstable fast enough to show within the run, grey "+" unstable too slowly; none where
    there is none); a magenta frame where they disagree (dotted for the slow ones). Axes are
    categorical (the grid values, equally spaced). Written atomically.
    """
    import matplotlib
    import numpy as np
    from matplotlib.patches import Rectangle

    from tddob.io import atomic_path
    from tddob.result import subplots

    panels: dict[str, Any] = {}
    if facets:
        for rec_key, sub in df.groupby(list(facets), dropna=False, sort=True):
            key = rec_key if isinstance(rec_key, tuple) else (rec_key,)
            panels[", ".join(f"{f}={v}" for f, v in zip(facets, key, strict=True))] = sub
    else:
        panels[""] = df
    if len(panels) > 12:
        panels = dict(list(panels.items())[:12])
    n = len(panels)
    ncol = min(n, 3)
    nrow = math.ceil(n / ncol)
    fig, axs = subplots(nrow, ncol, figsize=(4.6 * ncol, 3.9 * nrow), squeeze=False,
                            constrained_layout=True)
    cmap = matplotlib.colormaps["RdYlGn"].with_extremes(bad="0.8")
    im = None
    for ax, (title, sub) in zip(axs.flat, panels.items(), strict=False):
        cx, xs = _codes(sub, x)
        cy, ys = _codes(sub, y) if y is not None else (np.zeros(len(sub), np.int64), [None])
        o = _outcomes(sub)
        grid = np.full((len(ys), len(xs)), np.nan)
        cell_of = cy * len(xs) + cx
        order = np.argsort(cell_of, kind="stable")
        bounds = np.searchsorted(cell_of[order], np.arange(len(xs) * len(ys) + 1))
        for c in range(len(xs) * len(ys)):
            idx = order[bounds[c]:bounds[c + 1]]
            if not idx.size:
                continue
            i, j = divmod(c, len(xs))
            n_sim, n_err = int(o.simulated[idx].sum()), int(o.error[idx].sum())
            if n_sim:
                grid[i, j] = float(o.ok[idx].sum()) / n_sim
            if n_err:
                ax.text(j, i - 0.3, f"{n_err} error", ha="center", va="center", fontsize=7)
            pc = idx[o.has_pred[idx]]
            if pc.size:
                stable = float(np.mean(o.pred[pc])) >= 0.5
                with np.errstate(invalid="ignore"):
                    fast = bool(np.all(o.growth[pc] * o.duration[pc] >= DECISIVE_GROWTH))
                decisive = stable or fast
                ax.plot(j, i, marker="o" if stable else "x" if fast else "+", ms=9, mew=2,
                        mfc="none", mec="k" if decisive else "0.35", ls="none")
                held = float(np.mean(o.held[idx][o.simulated[idx]])) if n_sim else math.nan
                if n_sim and stable != (held >= 0.5):
                    ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False,
                                           ec="m", lw=2.5 if decisive else 1.2,
                                           ls="-" if decisive else ":"))
        im = ax.imshow(np.ma.masked_invalid(grid), origin="lower", cmap=cmap, vmin=0, vmax=1,
                       aspect="auto", interpolation="nearest")
        ax.set_xticks(range(len(xs)), [f"{v:g}" if isinstance(v, float) else str(v)
                                       for v in xs], rotation=45, fontsize=8)
        ax.set_yticks(range(len(ys)), [f"{v:g}" if isinstance(v, float) else str(v)
                                       for v in ys], fontsize=8)
        ax.set_xlabel(_label(x))
        ax.set_ylabel(_label(y) if y is not None else "")
        ax.set_title(title or "all cases", fontsize=9)
    for ax in list(axs.flat)[n:]:
        ax.set_visible(False)
    if im is not None:
        fig.colorbar(im, ax=axs, label="fraction of runs whose verdict settles", shrink=0.8)
    head = ("colour: runs whose verdict settles; analysis: o stable, x unstable, + unstable "
            "too slowly to show\nmagenta: the run's evidence and the analysis disagree")
    if agreement and agreement.get("rate") is not None:
        head += (f"\nagreement {agreement['rate']:.0%} of {agreement['n']}; decisive "
                 f"{_pct(agreement['decisive_rate'])} of {agreement['decisive_n']}")
    fig.suptitle(head, fontsize=10)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    return Path(path)
