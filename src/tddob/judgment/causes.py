"""The causes of an unstable loop, from the analysis: what moves its unstable eigenvalue.

No rule list: for the run's loop (:func:`tddob.judgment.prediction.linear_loop` at the final
reference), :func:`causes` takes every parameter the loop has (the gains Kp, Kd; the
scale alpha of M̂; the sampling time T; the law's own K, D, g, accel_cutoff where it has
them; the plant's viscous friction b) and measures

* the **sensitivity** of the unstable eigenvalue to it, d ln rho / d ln p (rho the spectral
  radius per sample, so that T's own 1/T in a rate per second does not count; for a
  parameter at zero, d ln rho / dp per unit), by central differences of the exact
  discrete loop's eigenvalues;
* the **stability boundary** along it: the nearest value (scanning multiplicative factors
  10^-12 .. 10^3 a decade apart, or absolute values 1e-3 .. 1e4 for a parameter at zero)
  at which the loop is stable, refined by bisection (16 halvings); each such **remedy is
  verified**: the loop at that value (with a 10 % margin into the stable side) is
  linearised again and its growth rate is given. When no one parameter stabilises the
  loop, the most sensitive one is moved to its best value and a second parameter's
  verified boundary is sought there. The sensitivities are reported per second (d ln rho
  / d ln p divided by T: the growth's change per unit ln p).

The diagnosis names the parameters ranked by |sensitivity|, each with its boundary and
verified remedy (or "no value in range stabilises it"). For TD DOB and Ohnishi DOB it
adds, as an explanation, where the TDE condition rho(I - M(q)^-1 M̂) < 1 stands over the
configurations the run passed (:func:`tddob.model.inertia.pencil_eigenvalues`).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from tddob.model.robot import Robot

__all__ = ["sensitivities", "causes", "diagnose"]

#: multiplicative factors scanned for a boundary (log-spaced, a decade apart, and the
#: half decades next to the value)
_FACTORS = np.unique(np.concatenate([np.logspace(-12, 3, 16), [10 ** -0.5, 10 ** 0.5]]))
#: absolute values scanned for a parameter at zero
_ABSOLUTE = np.logspace(-3, 4, 15)
_ZOH: dict[tuple[int, float], tuple[Any, np.ndarray, np.ndarray]] = {}


def _growth(spec: Any, plant: Any, law: Any = None) -> float:
    """The dominant growth rate [1/s] of the exact discrete loop (the plant's ZOH map
    cached per (plant, T): a scan over controller parameters discretises once); ``law``
    the controller's law at (spec, plant) when known (:func:`_Loop.at`)."""
    from tddob.analysis.integrators import _close
    from tddob.analysis.loops import _controller_blocks, discretize

    key = (id(plant), float(spec.T))
    hit = _ZOH.get(key)
    if hit is None or hit[0] is not plant:
        if len(_ZOH) > 64:
            _ZOH.clear()
        hit = _ZOH[key] = (plant, *discretize(plant, spec.T))
    A = _close(hit[1], hit[2], _controller_blocks(spec, plant, law)[:4])
    rho = float(np.abs(np.linalg.eigvals(A)).max())
    return math.log(rho) / float(spec.T) if rho > 0 else -math.inf


def _default(spec: Any, name: str) -> float:
    """The parameter's default (the LoopSpec's), NaN when it has none."""
    from dataclasses import fields as dc_fields

    for f in dc_fields(spec):
        if f.name == name and isinstance(f.default, (int, float)):
            return float(f.default)
    return {"alpha (M̂ scale)": 1.0}.get(name, math.nan)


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
            return _replaced(spec, name, val), plant
        out.append((name, base, set_))

    field("Kp")
    field("Kd")
    if spec.Mhat is not None:
        Mh = np.asarray(spec.Mhat, dtype=float)
        out.append(("alpha (M̂ scale)", 1.0,
                    lambda x: (_replaced(spec, "Mhat", x * Mh), plant)))
    out.append(("T", float(spec.T), lambda x: (_replaced(spec, "T", x), plant)))
    for name in ("K", "D", "g", "accel_cutoff"):
        if name in own and getattr(spec, name) is not None:
            field(name)
    b = np.diag(plant.B).copy()
    bmax = float(b.max())
    out.append(("b (viscous friction)", bmax,
                lambda x: (spec, plant.with_viscous(b * (x / bmax) if bmax > 0
                                                    else np.full_like(b, x)))))
    return out


def _replaced(spec: Any, name: str, value: Any) -> Any:
    """replace(spec, name=value): a LoopSpec validates the one field alone
    (:meth:`tddob.analysis.LoopSpec.with_field`: the same spec, a fifth of the cost)."""
    from tddob.analysis.spec import LoopSpec

    if type(spec) is LoopSpec:
        return spec.with_field(name, value)
    return replace(spec, **{name: value})


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """a and b equal bit for bit (a -0.0 is not a 0.0)."""
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


class _Loop:
    """One (spec, plant) pair under changes of one parameter at a time: the growth at each
    value asked, computed once (:func:`_growth`; a value the law refuses is NaN). The
    diagnosis reads it lazily: a parameter's scan stops at its nearest stabilising value,
    a boundary is sought only for the rows the text names, and the second parameter's
    search reads the first parameter's scan again from here (each answer the one the
    whole scan would give: :func:`_growth` is a pure function of the value)."""

    def __init__(self, spec: Any, plant: Any) -> None:
        self.spec, self.plant = spec, plant
        self.g0 = _growth(spec, plant)
        self.knobs = _knobs(spec, plant)
        self._memo: dict[tuple[str, float], float] = {}
        self._law_at: Any = None

    def at(self, k: int, x: float) -> float:
        """The growth [1/s] with parameter k at x (NaN: a value the law refuses)."""
        name, _, setter = self.knobs[k]
        g = self._memo.get((name, x))
        if g is None:
            try:
                spec, plant = setter(x)
                g = _growth(spec, plant, self._law(plant) if spec is self.spec else None)
            except Exception:  # a value the law refuses (T below MIN_T, ...): no loop
                g = math.nan
            self._memo[(name, x)] = g
        return g

    def _law(self, plant: Any) -> Any:
        """The controller's law with this loop's spec at ``plant`` (a change of the plant's
        viscous friction keeps it: the law reads the plant's M and Kg only), built once;
        None where the plant's M or Kg differ from this loop's."""
        from tddob.analysis.loops import controller_law

        if not (_same(plant.M, self.plant.M) and _same(plant.Kg, self.plant.Kg)):
            return None
        if self._law_at is None:
            self._law_at = controller_law(self.spec, self.plant)
        return self._law_at

    def candidates(self, k: int) -> np.ndarray:
        """The values scanned for parameter k's boundary, in the scan's order."""
        name, value, _ = self.knobs[k]
        cands = value * _FACTORS if value > 0 else _ABSOLUTE
        if name == "T":
            cands = cands[cands <= value * 10]
        return cands

    def row(self, k: int) -> dict[str, Any]:
        """Parameter k's row with its sensitivity (d ln rho / d ln p; per unit p at zero),
        its boundary not yet sought (:meth:`bound`)."""
        name, value, _ = self.knobs[k]
        T = float(self.spec.T)

        def lnrho(x: float) -> float:  # per sample, so that T's own 1/T is not counted
            return self.at(k, x) * (x if name == "T" else T)

        d = 1e-4
        if value > 0:
            sens = (lnrho(value * math.exp(d)) - lnrho(value * math.exp(-d))) / (2 * d)
        else:
            sens = (lnrho(d) - self.g0 * T) / d
        return {"name": name, "value": value, "sensitivity": sens, "boundary": None,
                "remedy": None, "remedy_growth": None}

    def ranked(self) -> list[tuple[int, dict[str, Any]]]:
        """(k, row) of every parameter, sorted by |sensitivity| (ties: the value farthest
        from its default first)."""
        spec = self.spec

        def rank(kr: tuple[int, dict[str, Any]]) -> tuple[float, float]:
            # |sensitivity| (2 digits: equal ones tie), then how far the value is from its
            # default (K = 1e12 leads T and alpha, whose relative effect is the same)
            r = kr[1]
            sens = abs(r["sensitivity"]) if math.isfinite(r["sensitivity"]) else 0.0
            d = _default(spec, r["name"])
            far = abs(math.log(r["value"] / d)) if r["value"] > 0 and d > 0 else 0.0
            return (-float(f"{sens:.2g}"), -far)

        return sorted(((k, self.row(k)) for k in range(len(self.knobs))), key=rank)

    def bound(self, k: int, row: dict[str, Any]) -> dict[str, Any]:
        """``row`` with parameter k's boundary, remedy and remedy growth: the stabilising
        scanned value nearest the current one (in ln p; ties: the smaller; at zero: the
        smallest), bisected 16 times, the remedy 10 % into the stable side, verified."""
        name, value, _ = self.knobs[k]
        cands = self.candidates(k)
        # the scan in order of distance from the value: the first stable one is the one
        # the whole scan's nearest stable value would be
        order = (np.argsort(np.abs(np.log(cands / value)), kind="stable") if value > 0
                 else range(cands.size))
        i = next((int(j) for j in order if self.at(k, float(cands[j])) < 0), None)
        if i is None:
            return row
        lo, hi = (value if value > 0 else 0.0), float(cands[i])
        for _ in range(16):  # bisect between the unstable value and the stable one
            mid = math.sqrt(lo * hi) if lo > 0 else 0.5 * (lo + hi)
            if self.at(k, mid) < 0:
                hi = mid
            else:
                lo = mid
        bound = hi
        remedy = bound * (1.1 if bound > value else 1 / 1.1)
        if value == 0:
            remedy = bound * 1.1
        rg = self.at(k, remedy)
        if rg < 0:
            row.update(boundary=bound, remedy=remedy, remedy_growth=rg)
        return row


def sensitivities(spec: Any, plant: Any) -> list[dict[str, Any]]:
    """Per parameter: ``name``, ``value``, ``sensitivity`` (d ln rho / d ln p, rho the
    spectral radius per sample; d ln rho / dp for a parameter at zero), ``boundary``
    (the nearest stabilising value or None), ``remedy`` (the verified value, 10 % into
    the stable side) and ``remedy_growth`` [1/s]; sorted by |sensitivity| (ties: the value
    farthest from its default first)."""
    loop = _Loop(spec, plant)
    return [loop.bound(k, r) for k, r in loop.ranked()]


def _combined(loop: _Loop, ranked: list[tuple[int, dict[str, Any]]]) -> str:
    """When no one parameter stabilises the loop: move the most sensitive one to its best
    value in the scan, then look for a second parameter's verified boundary there."""
    k0, first = ranked[0]
    name = first["name"]
    best, best_g = None, math.inf
    for c in loop.candidates(k0):
        g = loop.at(k0, float(c))
        if g < best_g:
            best, best_g = float(c), g
    if best is None:
        return ""
    there = _Loop(*loop.knobs[k0][2](best))
    for k, r in there.ranked():
        if r["name"] == name or there.bound(k, r)["remedy"] is None:
            continue
        side = "<=" if r["boundary"] < r["value"] else ">="
        short, other = name.split()[0], r["name"].split()[0]
        return (f"no one parameter stabilises it; {short} = {_fmt(best)} (its best value, "
                f"growth {best_g:+.3g} 1/s) with {other} {side} {_fmt(r['boundary'])} "
                f"does: remedy {short} = {_fmt(best)}, {other} = {_fmt(r['remedy'])} "
                f"(verified: growth {r['remedy_growth']:+.3g} 1/s)")
    return ""


def _fmt(x: float) -> str:
    return f"{x:.3g}"


#: the last diagnoses by their loop's content (:func:`_loop_key`): (the registry entry
#: of the spec's controller, the text)
_CAUSES: dict[bytes, tuple[Any, str]] = {}
_CAUSES_MAX = 64


def causes(spec: Any, plant: Any, *, top: int = 3) -> str:
    """One line: the parameters that move the unstable eigenvalue most, each with its
    boundary and verified remedy ('' when the loop is stable). Remembered by the loop's
    content (a LoopSpec's fields, the plant's M, B and Kg: all the text reads) while the
    registry holds the same entry for its controller, so that repeats, seeds, sensor and
    interface settings of one loop diagnose it once."""
    from tddob.controllers import CONTROLLERS

    key = _loop_key(spec, plant, top)
    info = None if key is None else CONTROLLERS.get(spec.controller)
    hit = None if key is None else _CAUSES.get(key)
    if hit is not None and hit[0] is info:
        return hit[1]
    text = _causes(spec, plant, top)
    if key is not None:
        if len(_CAUSES) >= _CAUSES_MAX:
            try:  # the oldest (another thread may have taken it)
                _CAUSES.pop(next(iter(_CAUSES)))
            except (KeyError, RuntimeError, StopIteration):
                pass
        _CAUSES[key] = (info, text)
    return text


def _loop_key(spec: Any, plant: Any, top: int) -> bytes | None:
    """The pickle of everything :func:`_causes` reads of (spec, plant): a LoopSpec's
    fields (its params too) and a LinearPlant's M, B, Kg (not its q0 and label); equal
    only for equal content (arrays by dtype, shape and bytes). None for anything else (a
    registered law's controller object) or what pickle cannot write: not remembered."""
    import pickle
    from dataclasses import fields as dc_fields

    from tddob.analysis.loops import LinearPlant
    from tddob.analysis.spec import LoopSpec

    if type(spec) is not LoopSpec or type(plant) is not LinearPlant:
        return None
    try:
        return pickle.dumps(([getattr(spec, f.name) for f in dc_fields(spec)],
                             plant.M, plant.B, plant.Kg, top), protocol=5)
    except Exception:  # noqa: BLE001 - a value pickle cannot write: computed each time
        return None


def _causes(spec: Any, plant: Any, top: int) -> str:
    """:func:`causes`, computed. The boundaries beyond the ``top`` rows are sought only
    while none has a remedy (the nearest one is named)."""
    loop = _Loop(spec, plant)
    g0 = loop.g0
    if not (g0 >= 0):
        return ""
    ranked = loop.ranked()
    rows = [loop.bound(k, r) for k, r in ranked[:top]]
    parts = []
    for r in rows:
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
    fix = None
    if ranked and not any(r["remedy"] is not None for r in rows):
        combo = _combined(loop, ranked)
        if combo:
            parts.append(combo)
        # the first row beyond the top with a verified remedy (in rank order)
        fix = next((r for k, r in ranked[top:] if loop.bound(k, r)["remedy"] is not None),
                   None)
    lead = (f"the linearised loop grows at {g0:+.3g} 1/s; the parameters that move its "
            f"unstable eigenvalue most: ")
    text = lead + "; ".join(parts)
    if fix is not None:
        text += (f"; the nearest verified remedy: {fix['name'].split()[0]} = "
                 f"{_fmt(fix['remedy'])} (growth {fix['remedy_growth']:+.3g} 1/s)")
    return text


def _tde(robot: Robot, controller: dict[str, Any], qs: np.ndarray) -> str:
    from tddob.model.inertia import pencil_eigenvalues

    Mhat = controller.get("Mhat")
    if controller.get("name") not in ("tddob", "dob") or Mhat is None or np.ndim(Mhat) != 2:
        return ""
    lam = np.array([pencil_eigenvalues(robot.mass_matrix(robot.configuration(q)),
                                       np.asarray(Mhat, float)) for q in qs])
    lo, hi = float(lam.min()), float(lam.max())
    r = np.maximum(np.abs(1 - lam[:, 0]), np.abs(1 - lam[:, -1]))
    if float(r.max()) < 1:
        return ""
    return (f"the TDE condition rho(I - M(q)^-1 M̂) < 1 fails: up to {float(r.max()):.3g} "
            f"(>= 1 at {100 * float(np.mean(r >= 1)):.0f} % of the configurations the run "
            f"passed; eigenvalues of M^-1 M̂ in [{lo:.3g}, {hi:.3g}]; "
            f"tddob.model.inertia.tde_safe gives alpha = {(2 - 0.1) / hi:.3g})")


def diagnose(robot: Robot, controller: dict[str, Any], plant: dict[str, Any], qs: Any,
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
