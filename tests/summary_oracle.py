"""The readable oracle of tddob.sweep.summary's vectorised cell table and agreement: the
row-by-row implementation it replaced (JSON keys per row, one sub-frame per cell)."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

from tddob.judgment.verdict import KINDS
from tddob.sweep.summary import DECISIVE_GROWTH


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

    has = df[df["status"].isin(["ok", "unsettled", "diverged"])]
    if "verdict" in has.columns:
        has = has[has["verdict"] != "undetermined"]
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
    if "verdict_stable" in has.columns:
        sim = has["verdict_stable"].map(lambda v: bool(v) if isinstance(v, (bool, np.bool_))
                                        else False).to_numpy(dtype=bool)
    else:
        sim = (has["status"] == "ok").to_numpy()
    agree = pred == sim
    if "verdict" in has.columns:  # agreement per verdict kind
        kinds = has["verdict"].astype(str).to_numpy()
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
        n_un = int((st == "unsettled").sum())
        n_sim = n_ok + n_div + n_un
        row.update({"n": len(sub), "ok": n_ok, "unsettled": n_un, "diverged": n_div,
                    "error": n_err, "success_rate": n_ok / n_sim if n_sim else math.nan})
        a = _agreement(sub)
        if "pred_stable" in sub.columns:
            ps = [bool(v) for v in sub["pred_stable"] if isinstance(v, (bool, np.bool_))]
            row["pred_stable_rate"] = float(np.mean(ps)) if ps else math.nan
        else:
            row["pred_stable_rate"] = math.nan
        row["agreement"] = a["rate"] if a["rate"] is not None else math.nan
        if "verdict" in sub.columns:  # every verdict kind, counted
            for kind in KINDS:
                row[kind] = int((sub["verdict"] == kind).sum())
        ok = sub[st == "ok"]
        for c in metric_cols:
            row[f"mean {c}"] = float(ok[c].astype(float).mean()) if len(ok) else math.nan
        rows.append(row)
    return rows
