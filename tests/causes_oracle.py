"""The slow readable oracle of the diagnosis (tddob.judgment.causes as it was written
before its scans were made lazy and its evaluations shared): every parameter's whole scan,
bisection and verified remedy, every row computed before the ranking is read, the second
parameter's search over every row again, each loop built anew. tests/test_causes_oracle.py
checks the fast form gives the same text and rows."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

# the text helpers the fast form did not change, shared rather than copied
from tddob.judgment.causes import _default, _fmt, _tde

#: multiplicative factors scanned for a boundary (log-spaced, a decade apart, and the
#: half decades next to the value)
_FACTORS = np.unique(np.concatenate([np.logspace(-12, 3, 16), [10 ** -0.5, 10 ** 0.5]]))
#: absolute values scanned for a parameter at zero
_ABSOLUTE = np.logspace(-3, 4, 15)
_ZOH: dict[tuple[int, float], tuple[Any, np.ndarray, np.ndarray]] = {}


def _growth(spec: Any, plant: Any) -> float:
    """The dominant growth rate [1/s] of the exact discrete loop (the plant's ZOH map
    cached per (plant, T): a scan over controller parameters discretises once)."""
    from tddob.analysis.integrators import _close
    from tddob.analysis.loops import _controller_blocks, discretize

    key = (id(plant), float(spec.T))
    hit = _ZOH.get(key)
    if hit is None or hit[0] is not plant:
        if len(_ZOH) > 64:
            _ZOH.clear()
        hit = _ZOH[key] = (plant, *discretize(plant, spec.T))
    A = _close(hit[1], hit[2], _controller_blocks(spec, plant)[:4])
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    return math.log(rho) / float(spec.T) if rho > 0 else -math.inf


def _knobs(spec: Any, plant: Any) -> list[tuple[str, float, Any]]:
    """(name, current value (max over joints), setter(value) -> (spec, plant))."""
    from tddob.controllers import CONTROLLERS

    own = set(CONTROLLERS[spec.controller].params) if spec.controller in CONTROLLERS else set()
    out: list[tuple[str, float, Any]] = []

    def field(name: str) -> None:
        cur = np.asarray(getattr(spec, name), dtype=float)
        base = float(cur.max())

        def set_(x: float, cur: np.ndarray = cur, base: float = base) -> tuple[Any, Any]:
            val = cur * (x / base) if base > 0 else np.full_like(cur, x)
            return replace(spec, **{name: val}), plant
        out.append((name, base, set_))

    field("Kp")
    field("Kd")
    if spec.Mhat is not None:
        Mh = np.asarray(spec.Mhat, dtype=float)
        out.append(("alpha (M̂ scale)", 1.0, lambda x: (replace(spec, Mhat=x * Mh), plant)))
    out.append(("T", float(spec.T), lambda x: (replace(spec, T=x), plant)))
    for name in ("K", "D", "g", "accel_cutoff"):
        if name in own and getattr(spec, name) is not None:
            field(name)
    b = np.diag(plant.B).copy()
    bmax = float(b.max())
    out.append(("b (viscous friction)", bmax,
                lambda x: (spec, plant.with_viscous(b * (x / bmax) if bmax > 0
                                                    else np.full_like(b, x)))))
    return out


def sensitivities(spec: Any, plant: Any) -> list[dict[str, Any]]:
    """Per parameter: ``name``, ``value``, ``sensitivity`` (d ln rho / d ln p, rho the
    spectral radius per sample; d ln rho / dp for a parameter at zero), ``boundary``
    (the nearest stabilising value or None), ``remedy`` (the verified value, 10 % into
    the stable side) and ``remedy_growth`` [1/s]; sorted by |sensitivity| (ties: the value
    farthest from its default first)."""
    rows = []
    g0 = _growth(spec, plant)
    for name, value, setter in _knobs(spec, plant):
        def at(x: float, setter: Any = setter) -> float:
            try:
                return _growth(*setter(x))
            except Exception:  # a value the law refuses (T below MIN_T, ...): no loop
                return math.nan

        # sensitivity of ln rho (per sample, so that T's own 1/T in the rate is not counted)
        def lnrho(x: float, at: Any = at, name: str = name) -> float:
            return at(x) * (x if name == "T" else float(spec.T))

        if value > 0:
            d = 1e-4
            sens = (lnrho(value * math.exp(d)) - lnrho(value * math.exp(-d))) / (2 * d)
            cands = value * _FACTORS
        else:
            d = 1e-4
            sens = (lnrho(d) - g0 * float(spec.T)) / d
            cands = _ABSOLUTE
        if name == "T":
            cands = cands[cands <= value * 10]
        row: dict[str, Any] = {"name": name, "value": value, "sensitivity": sens,
                               "boundary": None, "remedy": None, "remedy_growth": None}
        grow = np.array([at(float(c)) for c in cands])
        ok = np.flatnonzero(grow < 0)
        if ok.size:
            if value > 0:
                i = int(ok[np.argmin(np.abs(np.log(cands[ok] / value)))])
            else:
                i = int(ok[0])
            lo, hi = (value if value > 0 else 0.0), float(cands[i])
            for _ in range(16):  # bisect between the unstable value and the stable one
                mid = math.sqrt(lo * hi) if lo > 0 else 0.5 * (lo + hi)
                if at(mid) < 0:
                    hi = mid
                else:
                    lo = mid
            bound = hi
            remedy = bound * (1.1 if bound > value else 1 / 1.1)
            if value == 0:
                remedy = bound * 1.1
            rg = at(remedy)
            if rg < 0:
                row.update(boundary=bound, remedy=remedy, remedy_growth=rg)
        rows.append(row)
    def rank(r: dict[str, Any]) -> tuple[float, float]:
        # |sensitivity| (2 digits: equal ones tie), then how far the value is from its
        # default (K = 1e12 leads T and alpha, whose relative effect is the same)
        sens = abs(r["sensitivity"]) if math.isfinite(r["sensitivity"]) else 0.0
        d = _default(spec, r["name"])
        far = abs(math.log(r["value"] / d)) if r["value"] > 0 and d > 0 else 0.0
        return (-float(f"{sens:.2g}"), -far)

    rows.sort(key=rank)
    return rows


def _combined(spec: Any, plant: Any, rows: list[dict[str, Any]]) -> str:
    """When no one parameter stabilises the loop: move the most sensitive one to its best
    value in the scan, then look for a second parameter's verified boundary there."""
    knobs = {name: setter for name, _, setter in _knobs(spec, plant)}
    first = rows[0]
    name, value = first["name"], first["value"]
    cands = value * _FACTORS if value > 0 else _ABSOLUTE
    if name == "T":
        cands = cands[cands <= value * 10]
    best, best_g = None, math.inf
    for c in cands:
        try:
            g = _growth(*knobs[name](float(c)))
        except Exception:  # noqa: BLE001 - a value the law refuses
            continue
        if g < best_g:
            best, best_g = float(c), g
    if best is None:
        return ""
    spec2, plant2 = knobs[name](best)
    for r in sensitivities(spec2, plant2):
        if r["remedy"] is not None and r["name"] != name:
            side = "<=" if r["boundary"] < r["value"] else ">="
            short, other = name.split()[0], r["name"].split()[0]
            return (f"no one parameter stabilises it; {short} = {_fmt(best)} (its best value, "
                    f"growth {best_g:+.3g} 1/s) with {other} {side} {_fmt(r['boundary'])} "
                    f"does: remedy {short} = {_fmt(best)}, {other} = {_fmt(r['remedy'])} "
                    f"(verified: growth {r['remedy_growth']:+.3g} 1/s)")
    return ""


def causes(spec: Any, plant: Any, *, top: int = 3) -> str:
    """One line: the parameters that move the unstable eigenvalue most, each with its
    boundary and verified remedy ('' when the loop is stable)."""
    g0 = _growth(spec, plant)
    if not (g0 >= 0):
        return ""
    rows = sensitivities(spec, plant)
    parts = []
    for r in rows[:top]:
        short = r["name"].split()[0]
        per_s = r["sensitivity"] / float(spec.T)  # ln rho per sample -> 1/s
        s = (f"{r['name']} = {_fmt(r['value'])} (the growth moves {per_s:+.3g} 1/s per unit "
             f"ln {short})" if r["value"] > 0 else
             f"{r['name']} = 0 (the growth moves {per_s:+.3g} 1/s per unit {short})")
        if r["remedy"] is not None:
            side = "<=" if r["boundary"] < r["value"] else ">="
            s += (f": stable for {r['name'].split()[0]} {side} {_fmt(r['boundary'])}; remedy "
                  f"{r['name'].split()[0]} = {_fmt(r['remedy'])} (verified: growth "
                  f"{r['remedy_growth']:+.3g} 1/s)")
        else:
            s += ": no value in the scanned range stabilises the loop"
        parts.append(s)
    fixes = [r for r in rows if r["remedy"] is not None]
    if not any(r["remedy"] is not None for r in rows[:top]) and rows:
        combo = _combined(spec, plant, rows)
        if combo:
            parts.append(combo)
    lead = (f"the linearised loop grows at {g0:+.3g} 1/s; the parameters that move its "
            f"unstable eigenvalue most: ")
    text = lead + "; ".join(parts)
    if fixes and all(f is not r for f in fixes for r in rows[:top]):
        f = fixes[0]
        text += (f"; the nearest verified remedy: {f['name'].split()[0]} = "
                 f"{_fmt(f['remedy'])} (growth {f['remedy_growth']:+.3g} 1/s)")
    return text


def diagnose(robot: Any, controller: dict[str, Any], plant: dict[str, Any], qs: Any,
             predicted: dict[str, Any] | None = None, controller_object: Any = None) -> str:
    """The likely cause of a run's instability that the analysis sees, with remedies it
    verifies ('' if it sees none): :func:`causes` of the loop at the final reference
    (the last row of ``qs``, (K, nv) joint coordinates the run passed), and the TDE
    condition over ``qs`` for TD DOB / Ohnishi DOB. ``predicted``: the run's prediction
    (an integrator-only instability is named as such, never blamed on the controller)."""
    from tddob.judgment.prediction import linear_loop

    qs = np.atleast_2d(np.asarray(qs, dtype=float))
    out = []
    pred = predicted or {}
    integ = pred.get("integrated") or {}
    if integ.get("integrator_only"):
        return (f"the plant's integrator, not the controller: the loop is stable with the "
                f"exact zero-order-hold plant (growth {pred['growth']:+.3g} 1/s) and "
                f"unstable with {integ['integrator']} at h = {integ['h']:.3g} s (growth "
                f"{integ['growth']:+.3g} 1/s); remedy: substeps='auto' (the default: the "
                "step chosen from the loop's modes) or more sub-steps")
    if qs.shape[0]:
        try:
            spec, lplant = linear_loop(robot, controller, plant, qs[-1], controller_object)
            c = causes(spec, lplant)
            if c:
                out.append(c)
        except Exception as e:  # noqa: BLE001 - a diagnosis never loses a run
            out.append(f"(no sensitivity analysis: {type(e).__name__}: "
                       f"{' '.join(str(e).split())[:100]})")
        tde = _tde(robot, controller, qs)
        if tde:
            out.append(tde)
    return "; ".join(out)
