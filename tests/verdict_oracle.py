"""The slow readable oracle of the verdict's evidence (tddob.judgment.verdict's
envelope_verdict and tddob.judgment.torque's torque_evidence as they were written before
their fits and piece reductions were vectorised): a loop over the pieces, np.polyfit for
every rate. tests/test_verdict_oracle.py checks the fast forms against it."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tddob.judgment.torque import CHATTER
from tddob.judgment.verdict import (
    ABS_FLOOR,
    GROWTH_FACTOR,
    MIN_CROSSINGS,
    MIN_SAMPLES,
    N_WINDOWS,
    REL_OSCILLATION,
    SATURATED,
    SATURATED_LAST,
    Verdict,
)


def torque_evidence(t: np.ndarray, tau: np.ndarray, tau_cmd: np.ndarray | None,
                    limit: Any, edges: np.ndarray, start: int) -> dict[str, Any]:
    """The torque's numbers over rows [start, N) cut at ``edges`` (relative to start)."""
    tau = np.asarray(tau, dtype=float)[start:]
    n, nv = tau.shape
    lim = None if limit is None else np.broadcast_to(np.asarray(limit, dtype=float), (nv,))
    if lim is not None and not np.all(np.isfinite(lim) & (lim > 0)):
        lim = np.where(np.isfinite(lim) & (lim > 0), lim, np.nan)
    out: dict[str, Any] = {"limit": None if lim is None else
                           [None if not math.isfinite(x) else float(x) for x in lim]}
    clipped = (np.zeros(n, dtype=bool) if tau_cmd is None else
               np.any(np.asarray(tau_cmd, dtype=float)[start:] != tau, axis=1))
    last = slice(int(edges[-2]), n)
    out["at_limit"] = float(clipped.mean()) if n else 0.0
    out["at_limit_last"] = float(clipped[last].mean()) if n else 0.0
    with np.errstate(over="ignore", invalid="ignore"):  # a run at the divergence bounds
        step = np.sqrt(np.mean(np.diff(tau, axis=0) ** 2, axis=0)) if n > 1 else np.zeros(nv)
    out["step_rms"] = step.tolist()
    piece = tau[last]
    span = piece.max(axis=0) - piece.min(axis=0) if piece.size else np.zeros(nv)
    if lim is not None and np.any(np.isfinite(lim)):
        with np.errstate(invalid="ignore"):
            ch = step / lim
            sw = span / (2 * lim)
        j = int(np.nanargmax(ch))
        out.update(chatter=float(np.nanmax(ch)), chatter_joint=j,
                   swing=float(np.nanmax(sw)))
    else:
        out.update(chatter=math.nan, chatter_joint=int(np.argmax(step)), swing=math.nan)
    pieces = list(zip(edges[:-1], edges[1:], strict=True))
    var = np.array([np.abs(tau[a:b] - tau[a:b].mean(axis=0)).max() if b > a else 0.0
                    for a, b in pieces])
    tt = np.asarray(t, dtype=float)[start:]
    centres = np.array([tt[a:b].mean() for a, b in pieces])
    scale = float(np.nanmax(lim)) if lim is not None and np.any(np.isfinite(lim)) else \
        max(float(np.abs(tau).max()), 1.0)
    out["variation"] = (float(var[0]), float(var[-1]))
    out["rate"] = (float(np.polyfit(centres, np.log(np.maximum(var, 1e-12 * scale)), 1)[0])
                   if len(pieces) > 1 and tt[-1] > tt[0] else math.nan)
    return out


def _envelope_rate(t: np.ndarray, x: np.ndarray, edges: np.ndarray,
                   floor: float) -> tuple[np.ndarray, float]:
    """(per-piece max |x|, least-squares slope of its log against the pieces' centres)."""
    pieces = list(zip(edges[:-1], edges[1:], strict=True))
    env = np.array([np.abs(x[a:b]).max() for a, b in pieces])
    centres = np.array([t[a:b].mean() for a, b in pieces])
    if len(pieces) < 2 or centres[-1] <= centres[0]:
        return env, math.nan
    return env, float(np.polyfit(centres, np.log(np.maximum(env, floor)), 1)[0])


def _rates(t: np.ndarray, e: np.ndarray, de: np.ndarray | None, edges: np.ndarray,
           floor: float) -> tuple[np.ndarray, dict[str, float], float, str, float, bool]:
    """(envelope of e, the rates, the worst rate, which evidence it is, its growth factor
    r x span, whether that evidence's envelope ends above where its fit starts)."""
    late = edges[N_WINDOWS // 2:]
    env, r_e = _envelope_rate(t, e, edges, floor * 1e-3)
    r_el = _envelope_rate(t, e, late, floor * 1e-3)[1]
    rates = {"error": r_e, "error_late": r_el}
    envs = {"error": env, "error_late": env[N_WINDOWS // 2:]}
    if de is not None:
        env_d, rates["error_rate"] = _envelope_rate(t, de, edges, ABS_FLOOR)
        rates["error_rate_late"] = _envelope_rate(t, de, late, ABS_FLOOR)[1]
        envs.update(error_rate=env_d, error_rate_late=env_d[N_WINDOWS // 2:])
    span = float(t[-1] - t[0])
    creep = (de is not None and math.isfinite(rates["error_rate"])
             and rates["error_rate"] * span < -math.log(GROWTH_FACTOR))
    # the whole window: |e| (unless it creeps to an offset) and |ė|, each on its own
    cands = {k: (r, r * span, bool(envs[k][-1] > envs[k][0])) for k, r in rates.items()
             if math.isfinite(r) and not k.endswith("late") and not (creep and k == "error")}
    # its last half: a growth that surfaces under a transient shows in |e| and |ė| at once
    # (the smaller of their two rates counts)
    lates = [k for k in ("error_late", "error_rate_late") if k in rates
             and math.isfinite(rates[k])]
    if lates:
        lo = min(lates, key=lambda k: rates[k])
        hi = max(lates, key=lambda k: rates[k])
        cands[hi] = (rates[lo], rates[lo] * span / 2,
                     all(bool(envs[k][-1] > envs[k][0]) for k in lates))
    if not cands:
        return env, rates, math.nan, "", 0.0, False
    worst = max(cands, key=lambda k: cands[k][1])
    r, trend, rises = cands[worst]
    return env, rates, r, worst, trend, rises


def envelope_verdict(t: Any, e: Any, de: Any = None, *, start: int = 0,
                     diverged: bool = False, floor: float = 0.0, clipped: Any = None,
                     tau: Any = None, tau_cmd: Any = None, tau_limit: Any = None,
                     torque_floor: float = 0.0) -> Verdict:
    """The verdict from the run's evidence alone (no analysis): the error e (N, nv) (and
    its rate ė (N, nv), if given) at the instants t (N,) over rows [start, N);
    ``clipped`` (N,) marks the rows at which a torque limit clipped the command (used when
    ``tau`` / ``tau_cmd`` are not given); ``tau`` (N, nv) the applied torque and
    ``tau_cmd`` the commanded one, ``tau_limit`` the effort limit per joint (or None).

    Args:
        floor: envelope [rad or m] below which the loop counts as settled (the noise
            floor); ``ABS_FLOOR`` at least.
        torque_floor: the torque variation [N m] the noise alone makes.
    """
    t = np.asarray(t, dtype=float)
    n = t.size - start
    if n < MIN_SAMPLES:
        return Verdict("diverged" if diverged else "undetermined")
    e_all = np.asarray(e, dtype=float).reshape(t.size, -1)
    e = e_all[start:]
    tw = t[start:]
    if not np.all(np.isfinite(e)):
        return Verdict("diverged" if diverged else "undetermined")
    edges = np.linspace(0, n, N_WINDOWS + 1).astype(int)
    floor = max(float(floor), ABS_FLOOR)
    dw = None
    if de is not None:
        dw = np.asarray(de, dtype=float).reshape(t.size, -1)[start:]
        if not np.all(np.isfinite(dw)):
            dw = None
    env, rates, rate, worst, trend, rises = _rates(tw, e, dw, edges, floor)
    span = float(tw[-1] - tw[0])
    window = (float(tw[0]), float(tw[-1]))
    envelope = (float(env[0]), float(env[-1]))
    last = e[edges[-2]:]
    swing = last - last.mean(axis=0)
    j = int(np.argmax(np.abs(swing).max(axis=0)))
    crossings = int(np.count_nonzero(np.diff(np.signbit(swing[:, j]))))
    piece = float(tw[-1] - tw[edges[-2]])
    freq = crossings / (2 * piece) if crossings >= 2 and piece > 0 else math.nan
    amplitude = float(0.5 * (last[:, j].max() - last[:, j].min()))
    tq: dict[str, Any] | None = None
    if tau is not None:
        tq = torque_evidence(t, tau, tau_cmd, tau_limit, edges, start)
        sat = float(tq["at_limit"])
        sat_last = float(tq["at_limit_last"])
        rates["torque"] = tq["rate"]
    else:
        c = None if clipped is None else np.asarray(clipped, bool)[start:]
        sat = 0.0 if c is None else float(np.mean(c))
        sat_last = 0.0 if c is None else float(np.mean(c[edges[-2]:]))
    rates_out: dict[str, Any] = {**rates, "worst": worst}
    common: dict[str, Any] = dict(rate=rate, window=window, envelope=envelope, freq=freq,
                                  saturated=sat, amplitude=amplitude, rates=rates_out,
                                  torque=tq)
    if diverged:
        return Verdict("diverged", **common)
    if sat >= SATURATED or sat_last >= SATURATED_LAST:
        return Verdict("saturated", cause="actuator", **common)
    limit = math.log(GROWTH_FACTOR)
    above = env[-1] > max(floor, REL_OSCILLATION * float(np.abs(e_all).max()))
    chatter = tq is not None and math.isfinite(tq["chatter"]) and tq["chatter"] >= CHATTER
    if chatter and sat > 0:  # chattering against its limits: the actuator bounds the loop
        return Verdict("chattering", cause="actuator", **common)
    if trend > limit and above and rises:
        return Verdict("growing", **common)
    if tq is not None and math.isfinite(tq["rate"]) and tq["rate"] * span > limit:
        lim = [x for x in (tq.get("limit") or []) if x]
        small = max(torque_floor, 1e-3 * max(lim) if lim else 1e-9)
        if tq["variation"][1] > small and tq["variation"][1] > tq["variation"][0]:
            return Verdict("growing", **{**common, "rate": tq["rate"],
                                         "rates": {**rates_out, "worst": "torque"}})
    if chatter:
        return Verdict("chattering", **common)
    if env.max() <= floor or env[-1] <= floor:
        return Verdict("settling", **common)
    if (abs(trend) <= limit and np.abs(swing[:, j]).max() >= 0.5 * env[-1]
            and crossings >= MIN_CROSSINGS and above):
        return Verdict("oscillating", **common)
    return Verdict("settling", **common)
