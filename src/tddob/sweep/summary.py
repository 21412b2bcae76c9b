"""Summaries of a sweep store: a table per grid cell, stability-region plots, agreement.

Simulation outcome of a row: ``stable`` when it ran to the end without hitting the
divergence bounds (status ``ok``), ``unstable`` when it hit them (``diverged``); rows
with status ``error`` have no outcome. Prediction: ``pred_stable`` from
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
        table: one dict per (facets, x, y) cell: n, ok, diverged, error, success_rate,
            pred_stable_rate, agreement, growing (completed runs whose error envelope
            grows, see tddob.judgment.verdict), mean rms_error per joint over the ok rows.
        agreement: rate, n, the confusion counts, and the same over the decisive rows.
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
        else:
            lines.append("agreement: no row has both a prediction and a simulation outcome")
        return "\n".join(lines) + "\n"


def _pct(x: Any) -> str:
    return "n/a" if x is None else f"{x:.1%}"


def _param_columns(df: Any) -> list[str]:
    roots = set(CASE_KEYS)
    return [c for c in df.columns if c.split(".")[0] in roots]


def _varying(df: Any, cols: Sequence[str]) -> list[str]:
    out = []
    for c in cols:
        vals = {json.dumps(v, default=str) if not _isnan(v) else "NaN" for v in df[c].tolist()}
        if len(vals) > 1:
            out.append(c)
    return out


def _keys(df: Any, col: str) -> list[str]:
    return [json.dumps(None if _isnan(v) else v, default=str) for v in df[col].tolist()]


def _independent(df: Any, cols: Sequence[str]) -> list[str]:
    """Drop columns in one-to-one correspondence with an earlier one (params.D with
    controller when only one controller has a D): they would repeat the same facet."""
    kept: list[str] = []
    keys = {c: _keys(df, c) for c in cols}

    def function(a: list[str], b: list[str]) -> bool:
        m: dict[str, str] = {}
        return all(m.setdefault(u, w) == w for u, w in zip(a, b, strict=True))

    for c in cols:
        if not any(function(keys[k], keys[c]) and function(keys[c], keys[k]) for k in kept):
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


def _agreement(df: Any) -> dict[str, Any]:
    import numpy as np

    has = df[df["status"].isin(["ok", "diverged"])]
    if "pred_stable" in has.columns:
        has = has[has["pred_stable"].map(lambda v: isinstance(v, (bool, np.bool_)))]
    else:
        has = has.iloc[0:0]
    n = len(has)
    out: dict[str, Any] = {"n": n, "rate": None, "decisive_n": 0, "decisive_rate": None,
                           "slow_unstable": 0, "decisive_growth": DECISIVE_GROWTH,
                           "confusion": {}}
    if n == 0:
        return out
    pred = has["pred_stable"].astype(bool).to_numpy()
    sim = (has["status"] == "ok").to_numpy()
    agree = pred == sim
    out["rate"] = float(np.mean(agree))
    out["confusion"] = {
        "pred_stable_sim_stable": int(np.sum(pred & sim)),
        "pred_stable_sim_diverged": int(np.sum(pred & ~sim)),
        "pred_unstable_sim_stable": int(np.sum(~pred & sim)),
        "pred_unstable_sim_diverged": int(np.sum(~pred & ~sim)),
    }
    g = has["pred_growth"].astype(float).to_numpy()
    dur = has["duration"].astype(float).to_numpy()
    decisive = pred | (g * dur >= DECISIVE_GROWTH)
    out["decisive_n"] = int(np.sum(decisive))
    out["decisive_rate"] = float(np.mean(agree[decisive])) if decisive.any() else None
    out["slow_unstable"] = int(np.sum(~decisive))
    return out


def _cell_rows(df: Any, keys: list[str]) -> list[dict[str, Any]]:
    import numpy as np

    metric_cols = sorted(c for c in df.columns if c.startswith("rms_error["))
    groups: dict[tuple[str, ...], list[int]] = {}
    values: dict[tuple[str, ...], tuple[Any, ...]] = {}
    records = df[keys].to_dict("records") if keys else [{} for _ in range(len(df))]
    for i, rec in enumerate(records):
        k = tuple(json.dumps(rec[c], default=str) for c in keys)
        groups.setdefault(k, []).append(i)
        values[k] = tuple(rec[c] for c in keys)
    rows = []
    for k in sorted(groups, key=lambda kk: tuple(_sort_key(v) for v in values[kk])):
        sub = df.iloc[groups[k]]
        st = sub["status"]
        row: dict[str, Any] = {c: v for c, v in zip(keys, values[k], strict=True)}
        n_ok, n_div, n_err = int((st == "ok").sum()), int((st == "diverged").sum()), \
            int((st == "error").sum())
        row.update({"n": len(sub), "ok": n_ok, "diverged": n_div, "error": n_err,
                    "success_rate": n_ok / (n_ok + n_div) if n_ok + n_div else math.nan})
        a = _agreement(sub)
        if "pred_stable" in sub.columns:
            ps = [bool(v) for v in sub["pred_stable"] if isinstance(v, (bool, np.bool_))]
            row["pred_stable_rate"] = float(np.mean(ps)) if ps else math.nan
        else:
            row["pred_stable_rate"] = math.nan
        row["agreement"] = a["rate"] if a["rate"] is not None else math.nan
        if "verdict" in sub.columns:  # completed runs whose error envelope grows
            row["growing"] = int((sub["verdict"] == "growing").sum())
        ok = sub[st == "ok"]
        for c in metric_cols:
            row[f"mean {c}"] = float(ok[c].astype(float).mean()) if len(ok) else math.nan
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

    def vals(d: Any, col: str) -> list[Any]:
        seen = {json.dumps(v, default=str): v for v in d[col].tolist()}
        return sorted(seen.values(), key=_sort_key)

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
        xs = vals(sub, x)
        ys = vals(sub, y) if y is not None else [None]
        grid = np.full((len(ys), len(xs)), np.nan)
        for i, yv in enumerate(ys):
            for j, xv in enumerate(xs):
                m = _match(sub, x, xv)
                if y is not None:
                    m = m & _match(sub, y, yv)
                cell = sub[m]
                if not len(cell):
                    continue
                st = cell["status"]
                sim = st.isin(["ok", "diverged"])
                if sim.any():
                    grid[i, j] = float((st == "ok").sum()) / float(sim.sum())
                if (st == "error").any():
                    ax.text(j, i - 0.3, f"{int((st == 'error').sum())} error", ha="center",
                            va="center", fontsize=7)
                has = cell["pred_stable"].map(lambda v: isinstance(v, (bool, np.bool_))) \
                    if "pred_stable" in cell.columns else None
                if has is not None and has.any():
                    pc = cell[has.to_numpy(dtype=bool)]
                    stable = float(np.mean(pc["pred_stable"].astype(bool))) >= 0.5
                    fast = bool(np.all(pc["pred_growth"].astype(float)
                                       * pc["duration"].astype(float) >= DECISIVE_GROWTH))
                    decisive = stable or fast
                    ax.plot(j, i, marker="o" if stable else "x" if fast else "+", ms=9, mew=2,
                            mfc="none", mec="k" if decisive else "0.35", ls="none")
                    if sim.any() and stable != (grid[i, j] >= 0.5):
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
        fig.colorbar(im, ax=axs, label="fraction of runs that did not diverge", shrink=0.8)
    head = ("simulation (colour) vs analysis (o stable, x unstable, + unstable too slowly to "
            "show; magenta: disagree)")
    if agreement and agreement.get("rate") is not None:
        head += (f"\nagreement {agreement['rate']:.0%} of {agreement['n']}; decisive "
                 f"{_pct(agreement['decisive_rate'])} of {agreement['decisive_n']}")
    fig.suptitle(head, fontsize=10)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    return Path(path)


def _match(df: Any, col: str, value: Any) -> Any:
    if _isnan(value):
        return df[col].map(_isnan).to_numpy(dtype=bool)
    key = json.dumps(value, default=str)
    return df[col].map(lambda v: json.dumps(v, default=str) == key).to_numpy(dtype=bool)


